"""``bedtask calibrate``: fit a handful of simulation values to the paper's HSR white-blanket main result only,
and judge the fit on the figures it was not fitted to.

**Fitted**: end coverage and grasps per rollout of the oracle (the paper's human), the highest point and the
learned network on the HSR, white blanket (:data:`bedtask.reproduce.paper.COVERAGE`, ``GRASPS``).
**Held out** (:data:`HELD_OUT`): the same on the Fetch, the depth network on the Y&B and teal blankets, the RGB
network on them (with ``--rgb-model``), and the robot seconds per grasp (Table 1) of both robots.

**Distance** (:func:`distance`): the root mean square of the figures' standardised differences ``(ours −
paper) / scale``, the scale being the paper's standard deviation for a coverage and :data:`GRASP_SCALE` grasps
for grasps per rollout (the paper gives no spread of those).  Optuna's TPE sampler (seeded) minimises the fitted
distance over ``--trials`` trials, each running the fitted arms with its values on the same seeds; the study is
kept in ``OUT/study.db`` so that a second run goes on where the first stopped.

**Decision** (:func:`decide`): new defaults are recommended only when the best values bring the fitted figures,
the held-out figures and (with ``--fresh-seed``, by default) the fitted figures on seeds no trial ran closer to
the paper than the defaults do; otherwise the report says which did not and the defaults stay.  Nothing here
changes a default: it writes ``OUT/calibration.md`` and ``.json``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError
from ..reproduce import paper
from .arms import Arm, Runner, figures_of
from .factors import Factor

#: grasps per rollout are standardised by this many grasps (the paper gives no spread of them)
GRASP_SCALE = 1.0
#: at most this many values are fitted at once
MAX_PARAMS = 5
#: the held-out groups, in the order they are reported
HELD_OUT = ("fetch", "yb", "teal", "rgb", "timing")


@dataclass(frozen=True)
class Target:
    """A paper figure: the arm that measures it, which figure, the paper's value and the scale of a difference."""

    name: str
    arm: Arm
    figure: str
    paper: float
    scale: float
    where: str


def _main(robot: str, methods: Iterable[str]) -> list[Target]:
    out = []
    for m in methods:
        cov, gr = paper.COVERAGE[(robot, m)], paper.GRASPS[(robot, m)]
        arm = Arm(robot, m, "white")
        out.append(Target(f"{robot} {m} end coverage", arm, "coverage_end", cov.mean, cov.std, cov.where))
        out.append(Target(f"{robot} {m} grasps", arm, "grasps", gr.mean, GRASP_SCALE, gr.where))
    return out


def fitted_targets(methods: Iterable[str]) -> list[Target]:
    """The figures the calibration fits: the HSR white-blanket main result of ``methods``."""
    return _main("hsr", methods)


def held_out_targets(groups: Iterable[str], methods: Iterable[str], rgb_model: str | None) -> list[Target]:
    """The figures it is judged on besides (:data:`HELD_OUT`); ``rgb`` needs ``rgb_model``."""
    methods, out = tuple(methods), []
    for g in groups:
        if g == "fetch":
            out += _main("fetch", methods)
        elif g in ("yb", "teal"):
            v = paper.TRANSFER[g]
            out.append(Target(f"hsr learned on {g}", Arm("hsr", "learned", g), "coverage_end", v.mean, v.std, v.where))
        elif g == "rgb":
            if rgb_model is None:
                raise ConfigError("--held-out rgb needs the RGB network: give --rgb-model FILE (bedtask train "
                                  "--input rgb), or leave rgb out")
            for b, v in paper.RGB.items():
                out.append(Target(f"hsr RGB network on {b}", Arm("hsr", "learned", b, model=rgb_model),
                                  "coverage_end", v.mean, v.std, v.where))
        elif g == "timing":
            for robot in ("hsr", "fetch") if "fetch" in groups else ("hsr",):
                t = paper.TIMING[(robot, "grasp")]
                arm = Arm(robot, methods[0], "white")
                out.append(Target(f"{robot} robot seconds per grasp", arm, "grasp_time", t.mean, t.std, t.where))
    return out


def measure(targets: list[Target], runner: Runner, values: Mapping[str, Any], seed: int, rollouts: int
            ) -> dict[str, float | None]:
    """Each target's figure (the mean over the seeds; ``None`` if no rollout measured it) with ``values``."""
    cache: dict[str, dict] = {}
    out = {}
    for t in targets:
        arm = Arm(t.arm.robot, t.arm.method, t.arm.blanket, dict(values), t.arm.model)
        if arm.key not in cache:
            cache[arm.key] = figures_of(runner(arm, seed, rollouts))
        xs = [v for v in cache[arm.key][t.figure].values() if v is not None]
        out[t.name] = sum(xs) / len(xs) if xs else None
    return out


def distance(targets: list[Target], figures: Mapping[str, float | None]) -> float | None:
    """The root mean square of ``(ours − paper) / scale`` over the targets measured (``None`` if none was)."""
    z = [(figures[t.name] - t.paper) / t.scale for t in targets if figures.get(t.name) is not None]
    return math.sqrt(sum(x * x for x in z) / len(z)) if z else None


@dataclass(frozen=True)
class Decision:
    """Whether the fit is recommended as the new defaults, and why, in one sentence."""

    recommend: bool
    text: str


def decide(fitted: tuple[float | None, float | None], held: tuple[float | None, float | None],
           fresh: tuple[float | None, float | None] | None = None) -> Decision:
    """The decision rule: recommend the fitted values only when the fitted distance, the held-out distance and
    (where measured) the fitted figures' distance on fresh seeds, each ``(before, after)``, all get smaller; else
    keep the defaults."""
    (fb, fa), (hb, ha) = fitted, held
    if fb is None or fa is None:
        return Decision(False, "the fitted figures were not measured: the defaults stay")
    if hb is None or ha is None:
        return Decision(False, "no held-out figure was measured, so the fit cannot be judged: the defaults stay")
    if fa >= fb:
        return Decision(False, f"the fit did not bring the fitted figures closer ({fb:.3f} -> {fa:.3f}): the "
                               "defaults stay")
    if ha >= hb:
        return Decision(False, f"the fitted figures got closer ({fb:.3f} -> {fa:.3f}) but the held-out ones did not "
                               f"({hb:.3f} -> {ha:.3f}): the fit is to the fitted figures only, the defaults stay")
    if fresh is not None and None not in fresh and fresh[1] >= fresh[0]:
        return Decision(False, f"the fitted figures got closer on the fit's own seeds ({fb:.3f} -> {fa:.3f}) but not "
                               f"on fresh seeds ({fresh[0]:.3f} -> {fresh[1]:.3f}): the fit is to those seeds' "
                               "tosses, the defaults stay")
    return Decision(True, f"the fitted figures ({fb:.3f} -> {fa:.3f}) and the held-out ones ({hb:.3f} -> {ha:.3f}) "
                          "both got closer" + ("" if fresh is None or None in fresh else
                                               f", and so did the fitted ones on fresh seeds ({fresh[0]:.3f} -> "
                                               f"{fresh[1]:.3f})")
                          + ": the fitted values are recommended as new defaults (a change of the simulation's "
                            "defaults is a separate, reviewed step)")


def suggest(trial, f: Factor, levels: tuple) -> Any:
    """The trial's value of factor ``f``: a float in its range (log-uniform where it says so), or one of its
    default and ``levels`` for a factor without a range."""
    if f.numeric:
        return trial.suggest_float(f.name, f.low, f.high, log=f.log)
    choices = ([f.default] if f.default is not None else []) + [lv for lv in levels if lv != f.default]
    return trial.suggest_categorical(f.name, choices)


def check_params(params: list[tuple[Factor, tuple]]) -> None:
    """Refuse (one line) no parameter, more than :data:`MAX_PARAMS`, or one that has neither a range nor levels."""
    if not params:
        raise ConfigError("give the values to fit: --param NAME (e.g. --param stop_force --param sheet_friction)")
    if len(params) > MAX_PARAMS:
        raise ConfigError(f"--param: at most {MAX_PARAMS} values are fitted at once, got {len(params)}")
    for f, levels in params:
        if not f.numeric and not levels:
            raise ConfigError(f"--param {f.name} has no range: give one as {f.name}=LOW:HIGH or levels A,B")


def optimise(study, params: list[tuple[Factor, tuple]], objective: Callable[[dict], float | None], trials: int,
             say: Callable[[str], None] = lambda _: None) -> None:
    """Run trials of ``study`` until it holds ``trials`` finished ones; a trial's values are ``{path: value}``."""
    import optuna

    done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    for _ in range(max(0, trials - done)):
        trial = study.ask()
        values = {f.path: suggest(trial, f, levels) for f, levels in params}
        d = objective(values)
        if d is None:
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            say(f"trial {trial.number}: nothing measured")
            continue
        study.tell(trial, d)
        say(f"trial {trial.number}: distance {d:.3f} with {values}")
