"""``bedtask causes``: each simulation choice varied one at a time, on the same seeds, against the defaults.

For every robot and method the default arm runs once; every factor's every level runs as an arm that differs
from it in that one value, on the same seeds (so on the same tosses).  A level's effect on a figure is the mean
of the per-seed differences (varied − default) with a 95 % interval: Student's t on those paired differences
(:func:`paired_interval`), and the Wilcoxon signed-rank p of the project's paired test
(:func:`bedtask.reproduce.stats.wilcoxon_p`).  Seeds on which either arm faulted are left out of that pair.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

from .arms import Arm, Runner, figures_of
from .factors import Factor

CONFIDENCE = 0.95
#: how each figure is shown: its name, the scale of its differences and their unit
SHOWN = {"coverage_end": ("end coverage", 100.0, " pp"), "grasps": ("grasps / rollout", 1.0, "")}


@dataclass(frozen=True)
class Effect:
    """A paired difference (varied − default) of one figure: over ``n`` seeds, its mean, 95 % interval and
    Wilcoxon p (``None`` where there are too few pairs)."""

    n: int
    mean: float | None
    low: float | None
    high: float | None
    p: float | None

    @property
    def moves(self) -> bool:
        """Whether the interval excludes zero."""
        return self.low is not None and (self.low > 0 or self.high < 0)


def paired_interval(a: Mapping[int, float | None], b: Mapping[int, float | None], scale: float = 1.0,
                    confidence: float = CONFIDENCE) -> Effect:
    """The paired difference ``a − b`` over the seeds both measured, times ``scale``: mean, Student's t interval
    (the mean itself, twice, when every difference is the same) and the Wilcoxon p."""
    from scipy import stats

    from ..reproduce.stats import wilcoxon_p

    seeds = sorted(s for s in set(a) & set(b) if a[s] is not None and b[s] is not None)
    d = [round(scale * (float(a[s]) - float(b[s])), 9) for s in seeds]
    n = len(d)
    if n == 0:
        return Effect(0, None, None, None, None)
    mean = sum(d) / n
    if n < 2:
        return Effect(n, mean, None, None, None)
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1))
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return Effect(n, mean, mean - half, mean + half, wilcoxon_p(d))


@dataclass(frozen=True)
class Level:
    """One varied arm: a factor at a level, for a robot and a method, and its effects per figure."""

    factor: str
    path: str
    level: Any
    robot: str
    method: str
    effects: dict[str, Effect]


class Causes:
    """The one-at-a-time study: ``factors`` (each with its levels) on ``robots`` × ``methods`` and seeds
    ``seed .. seed + rollouts - 1``; ``runner`` runs an arm (:func:`~bedtask.calibrate.arms.folder_runner`)."""

    def __init__(self, factors: list[tuple[Factor, tuple]], robots: Iterable[str], methods: Iterable[str],
                 seed: int, rollouts: int, runner: Runner, blanket: str = "white",
                 say: Callable[[str], None] = lambda _: None) -> None:
        self.factors, self.robots, self.methods = factors, tuple(robots), tuple(methods)
        self.seed, self.rollouts, self.runner, self.blanket, self.say = seed, rollouts, runner, blanket, say
        self.baseline: dict[tuple[str, str], dict] = {}
        self.levels: list[Level] = []

    def arms(self) -> list[Arm]:
        """Every arm the study runs, the default ones first."""
        out = [Arm(r, m, self.blanket) for r in self.robots for m in self.methods]
        for f, levels in self.factors:
            out += [Arm(r, m, self.blanket, {f.path: lv}) for lv in levels for r in self.robots
                    for m in self.methods]
        return out

    def run(self) -> None:
        """Run every arm (resumed where done) and measure every level's effects."""
        for arm in self.arms():
            self.say(f"{arm.key}: seeds {self.seed}..{self.seed + self.rollouts - 1}")
            figs = figures_of(self.runner(arm, self.seed, self.rollouts))
            if not arm.values:
                self.baseline[(arm.robot, arm.method)] = figs
                continue
            base = self.baseline[(arm.robot, arm.method)]
            (path, level), = arm.values.items()
            name = next(f.name for f, _ in self.factors if f.path == path)
            effects = {k: paired_interval(figs[k], base[k], SHOWN[k][1]) for k in SHOWN}
            self.levels.append(Level(name, path, level, arm.robot, arm.method, effects))

    def to_json(self, command: str) -> dict:
        """The study as JSON: what ran, the default arms' means, each level's effects."""
        def mean(values: dict) -> float | None:
            xs = [v for v in values.values() if v is not None]
            return sum(xs) / len(xs) if xs else None

        return {
            "command": command, "robots": list(self.robots), "methods": list(self.methods), "blanket": self.blanket,
            "seeds": list(range(self.seed, self.seed + self.rollouts)), "confidence": CONFIDENCE,
            "interval": "Student's t on the per-seed differences (varied - default); p: Wilcoxon signed-rank",
            "factors": [{"name": f.name, "path": f.path, "default": f.default, "levels": list(levels),
                         "what": f.text} for f, levels in self.factors],
            "baseline": [{"robot": r, "method": m, **{k: mean(v) for k, v in figs.items()},
                          "n": sum(v is not None for v in figs["coverage_end"].values())}
                         for (r, m), figs in self.baseline.items()],
            "effects": [{**{k: v for k, v in asdict(lv).items() if k != "effects"},
                         **{k: asdict(e) for k, e in lv.effects.items()}} for lv in self.levels],
        }


def _cell(e: Effect, digits: int) -> str:
    if e.mean is None:
        return "not measured"
    if e.low is None:
        return f"{e.mean:+.{digits}f} (n = {e.n}, no interval)"
    star = " *" if e.moves else ""
    return f"{e.mean:+.{digits}f} [{e.low:+.{digits}f}, {e.high:+.{digits}f}]{star}"


def markdown(study: Causes, command: str) -> str:
    """The study's report: the command, the default arms, and a table of every level's effects."""
    seeds = f"{study.seed}..{study.seed + study.rollouts - 1}"
    lines = ["# Measured causes: simulation choices varied one at a time", "",
             f"Command: `{command}`", "",
             f"Seeds {seeds} ({study.rollouts} per arm), the same for every arm; blanket {study.blanket}. "
             "Each effect is the mean per-seed difference *varied − default* with its 95 % interval (Student's t "
             "on the paired differences); `*`: the interval excludes 0. End coverage in percentage points.", ""]
    if study.factors:
        lines += ["| factor | what | default | levels |", "|---|---|---|---|"]
        lines += [f"| `{f.name}` (`{f.path}`) | {f.text or '—'} | "
                  f"{'the robot’s or preset’s own' if f.default is None else f.default} | "
                  f"{', '.join(map(str, levels))} |" for f, levels in study.factors]
        lines.append("")
    lines += ["Default arms:", "", *defaults_table(study), "", *effects_table(study)]
    return "\n".join(lines) + "\n"


def defaults_table(study: Causes) -> list[str]:
    """The default arms' end coverage and grasps, a Markdown table's lines."""
    lines = ["| robot | method | n | end coverage | grasps / rollout |", "|---|---|---|---|---|"]
    for (robot, method), figs in study.baseline.items():
        cov = [v for v in figs["coverage_end"].values() if v is not None]
        gr = [v for v in figs["grasps"].values() if v is not None]
        lines.append(f"| {robot} | {method} | {len(cov)} | " + (f"{100 * sum(cov) / len(cov):.1f} %" if cov else "—")
                     + " | " + (f"{sum(gr) / len(gr):.2f}" if gr else "—") + " |")
    return lines


def effects_table(study: Causes) -> list[str]:
    """Every level's paired effects on end coverage and grasps, a Markdown table's lines."""
    lines = ["| robot | method | factor | level | n | Δ end coverage (pp) | Δ grasps / rollout | p (coverage) |",
             "|---|---|---|---|---|---|---|---|"]
    for lv in study.levels:
        cov, gr = lv.effects["coverage_end"], lv.effects["grasps"]
        p = "—" if cov.p is None else f"{cov.p:.3g}"
        lines.append(f"| {lv.robot} | {lv.method} | `{lv.factor}` | {lv.level} | {cov.n} | {_cell(cov, 1)} | "
                     f"{_cell(gr, 2)} | {p} |")
    return lines
