"""One calibration into a folder: the Optuna study (kept in ``OUT/study.db``), the defaults and the best values
measured on the fitted and the held-out figures, the decision, and the report (``calibration.md``, ``.json``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..fileio import write_atomic
from .arms import Runner
from .factors import Factor
from .fit import Target, decide, distance, measure, optimise

STUDY_NAME = "calibrate"
#: the paper's rollouts per method on the HSR; a calibration on fewer says so in its report
PAPER_ROLLOUTS = 24


class Calibration:
    """Fit ``params`` (factors with their ranges or levels) on ``fitted`` targets over seeds ``seed .. seed +
    rollouts - 1`` with ``trials`` trials of a TPE sampler seeded with ``sampler_seed``; judge on ``held_out`` and,
    with ``fresh_seed``, on the fitted figures over seeds ``fresh_seed ..`` that no trial ran."""

    def __init__(self, out: Path, params: list[tuple[Factor, tuple]], fitted: list[Target], held_out: list[Target],
                 runner: Runner, seed: int, rollouts: int, trials: int, sampler_seed: int = 0,
                 command: str = "", say: Callable[[str], None] = lambda _: None, fresh_seed: int | None = None
                 ) -> None:
        self.out, self.params, self.fitted, self.held_out = Path(out), params, fitted, held_out
        self.runner, self.seed, self.rollouts, self.trials = runner, seed, rollouts, trials
        self.sampler_seed, self.command, self.say, self.fresh_seed = sampler_seed, command, say, fresh_seed

    def config(self) -> dict:
        """What a resumed calibration must match."""
        return {"params": {f.path: [f.low, f.high, f.log, list(lv)] for f, lv in self.params},
                "fitted": [t.name for t in self.fitted], "seed": self.seed, "rollouts": self.rollouts,
                "sampler_seed": self.sampler_seed}

    def study(self):
        """The Optuna study in ``OUT/study.db``, new or resumed (refused if made with another configuration)."""
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.out.mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{(self.out / 'study.db').resolve()}"
        study = optuna.create_study(storage=storage, study_name=STUDY_NAME, load_if_exists=True, direction="minimize",
                                    sampler=optuna.samplers.TPESampler(seed=self.sampler_seed))
        old = study.user_attrs.get("config")
        if old is None:
            study.set_user_attr("config", json.loads(json.dumps(self.config())))
        elif old != json.loads(json.dumps(self.config())):
            diff = next(k for k in self.config() if old.get(k) != json.loads(json.dumps(self.config()))[k])
            raise ConfigError(f"{self.out} holds a calibration made with another {diff} ({json.dumps(old.get(diff))}): "
                              "rerun it with its options, or give another --out")
        return study

    def groups(self) -> dict[str, tuple[list[Target], int]]:
        """The figures measured before and after, by group: the fitted ones on the fit's seeds and, with
        ``fresh_seed``, on as many seeds from there (seeds the fit never ran), and the held-out ones."""
        out = {"fitted": (self.fitted, self.seed)}
        if self.fresh_seed is not None:
            out["fresh"] = (self.fitted, self.fresh_seed)
        out["held_out"] = (self.held_out, self.seed)
        return out

    def run(self) -> dict:
        """Fit, measure before and after, decide, and write the report; the report's JSON."""
        study = self.study()

        def objective(values: dict) -> float | None:
            return distance(self.fitted, measure(self.fitted, self.runner, values, self.seed, self.rollouts))

        optimise(study, self.params, objective, self.trials, self.say)
        best = study.best_trial
        values = {f.path: best.params[f.name] for f, _ in self.params}
        groups = self.groups()
        rows: dict[str, dict] = {}
        for when, vals in (("before", {}), ("after", values)):
            self.say(f"measuring the {'defaults' if when == 'before' else 'best values'} on every figure")
            rows[when] = {g: measure(ts, self.runner, vals, seed, self.rollouts) for g, (ts, seed) in groups.items()}
        d = {w: {g: distance(groups[g][0], rows[w][g]) for g in groups} for w in rows}
        pairs = {g: (d["before"][g], d["after"][g]) for g in groups}
        decision = decide(pairs["fitted"], pairs["held_out"], pairs.get("fresh"))
        report = {"command": self.command, **self.config(), "fresh_seed": self.fresh_seed,
                  "trials": len(study.trials), "best_trial": best.number, "best_values": values, "distance": d,
                  "figures": {g: [self._row(t, rows, g) for t in ts] for g, (ts, _) in groups.items()},
                  "recommend": decision.recommend, "decision": decision.text}
        write_atomic(self.out / "calibration.json", json.dumps(report, indent=2) + "\n")
        write_atomic(self.out / "calibration.md", markdown(report))
        return report

    @staticmethod
    def _row(t: Target, rows: dict, group: str) -> dict:
        before, after = rows["before"][group][t.name], rows["after"][group][t.name]
        change = None
        if before is not None and after is not None:
            gap_before, gap_after = abs(before - t.paper), abs(after - t.paper)
            change = "closer" if gap_after < gap_before else "further" if gap_after > gap_before else "same"
        return {"figure": t.name, "paper": t.paper, "scale": t.scale, "where": t.where, "before": before,
                "after": after, "change": change}


def _fmt(figure: str, v: Any) -> str:
    if v is None:
        return "not measured"
    return f"{100 * v:.1f} %" if "coverage" in figure or " on " in figure else f"{v:.2f}"


def markdown(report: dict) -> str:
    """The calibration report: the command, what was fitted, the figures before and after, the decision."""
    d = report["distance"]
    lines = ["# Calibration of the simulation to the paper's HSR white-blanket main result", "",
             f"Command: `{report['command']}`", "",
             f"Fitted: {', '.join(f'`{p}`' for p in report['params'])}; {report['trials']} trials (TPE sampler, seed "
             f"{report['sampler_seed']}), each on seeds {report['seed']}..{report['seed'] + report['rollouts'] - 1}. "
             f"Best trial {report['best_trial']}: "
             + ", ".join(f"`{k}` = {v:.4g}" if isinstance(v, float) else f"`{k}` = {v}"
                         for k, v in report["best_values"].items()) + ".", "",
             "Distance: the root mean square of (ours − paper) / scale over a group's figures; the scale is the "
             "paper's standard deviation for a coverage (or a time) and 1 grasp for grasps per rollout.", ""]
    titles = {"fitted": "Fitted figures",
              "fresh": f"Fitted figures on fresh seeds ({report.get('fresh_seed')}.."
                       f"{(report.get('fresh_seed') or 0) + report['rollouts'] - 1}, never run by a trial)",
              "held_out": "Held-out figures (not fitted to)"}
    for group in report["figures"]:
        title = titles[group]
        lines += [f"## {title}", "", "| figure | paper | defaults | fitted values | to the paper |",
                  "|---|---|---|---|---|"]
        for r in report["figures"][group]:
            lines.append(f"| {r['figure']} | {_fmt(r['figure'], r['paper'])} | {_fmt(r['figure'], r['before'])} | "
                         f"{_fmt(r['figure'], r['after'])} | {r['change'] or '—'} |")
        b, a = d["before"][group], d["after"][group]
        lines += ["", f"Distance: {'—' if b is None else f'{b:.3f}'} with the defaults, "
                      f"{'—' if a is None else f'{a:.3f}'} with the fitted values.", ""]
    lines += ["## Decision", "", ("**Recommended as new defaults** — " if report["recommend"] else
                                  "**Defaults kept** — ") + report["decision"] + ".", ""]
    if report["rollouts"] < PAPER_ROLLOUTS:
        lines += [f"Each figure here is a mean over {report['rollouts']} rollout(s), fewer than the paper's "
                  f"{PAPER_ROLLOUTS}: its sampling error can exceed the differences above, so this decision is a "
                  "trial of the command, not a finding.", ""]
    return "\n".join(lines)
