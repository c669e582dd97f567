"""One arm of a study: a method on a robot and blanket with some simulation values, for some seeds, run by
``bedtask run``'s machinery (:func:`bedtask.run.run_task`) into a folder of its own, resumable.

An arm's rows are the run folder's ``results.jsonl`` rows; :func:`figures_of` reads the figures a study compares
(end coverage, grasps per rollout, robot seconds per grasp) from them, per seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .factors import driver_params, label, set_tree_params

#: the check a study's tree makes, and its task file (the paper's: the success network; or the image check)
CHECK_TREES = {"net": "bed_making_learned.yaml", "image": "bed_making.yaml"}
#: a study's methods: the paper's three (the oracle stands in for its human supervisor)
METHODS = ("oracle", "analytic", "learned")
ROBOTS = ("hsr", "fetch")


@dataclass(frozen=True)
class Arm:
    """A method on a robot and a blanket with simulation ``values`` (``{path: value}``; none: the defaults),
    with a strategy ``model`` where it is not the shipped network."""

    robot: str
    method: str
    blanket: str = "white"
    values: Mapping[str, Any] = field(default_factory=dict)
    model: str | None = None

    @property
    def key(self) -> str:
        """The arm's folder below a study's runs: ``hsr/oracle/white/default``."""
        model = "" if self.model is None else "-" + "".join(c if c.isalnum() else "_" for c in Path(self.model).stem)
        return f"{self.robot}/{self.method}{model}/{self.blanket}/{label(self.values)}"


def default_tree(check: str) -> Path:
    """The paper's task file for coverage check ``check`` (``net`` or ``image``)."""
    from ..testing import PAPER_TREE

    if check not in CHECK_TREES:
        raise ConfigError(f"--check must be one of {', '.join(CHECK_TREES)}, got {check!r}")
    return Path(PAPER_TREE).parent / CHECK_TREES[check]


def parse_list(option: str, text: str, valid: tuple[str, ...]) -> tuple[str, ...]:
    """A comma-separated list of some of ``valid``, each once (a ConfigError of one line otherwise)."""
    names = [n.strip() for n in text.split(",")]
    bad = next((n for n in names if n not in valid), None)
    if bad is not None or not names:
        raise ConfigError(f"{option}: unknown {bad!r}; give some of {', '.join(valid)}, comma-separated")
    if len(set(names)) != len(names):
        raise ConfigError(f"{option} names one twice: {text}")
    return tuple(names)


def run_arm(arm: Arm, tree: Path, out: Path, seed: int, rollouts: int, engine=None) -> list[dict]:
    """Run ``arm`` on seeds ``seed .. seed + rollouts - 1`` into ``out`` (resumed if it holds some of them, refused
    if it holds another configuration), and its rows, in seed order.  A rollout the robot faulted in is kept and
    the run goes on (its figures are missing).  Ctrl-C stops the study, not just this arm: the rollouts finished
    are kept and the same command resumes from them."""
    from ..run import Overrides, Progress, read_run, resolve, results_path, run_task
    from ..trees import load

    task = load(tree)
    set_tree_params(task, arm.values)
    params = {"model": arm.model} if arm.model else None
    spec = resolve(task, Overrides(driver=f"sim-{arm.robot}", strategy=arm.method, blanket=arm.blanket,
                                   rollouts=rollouts, seed=seed, out=str(out), params=params, on_fault="next"))
    spec.drivers = {**spec.drivers, spec.driver: driver_params(arm.values, spec.drivers.get(spec.driver))}
    done = read_run(out, warn=lambda _: None) if results_path(out).is_file() else []
    if len(done) < rollouts:
        result = run_task(task, spec, Progress(quiet=True), engine=engine,
                          existing="resume" if out.is_dir() else "refuse", keep_records=False)
        if result.interrupted:  # run_task took the Ctrl-C to end its run in order; the study ends with it
            raise KeyboardInterrupt
    return sorted(read_run(out, warn=lambda _: None), key=lambda r: r["seed"])


#: what a study compares, per rollout: end coverage (0-1), grasps, robot seconds per grasp started
FIGURES = ("coverage_end", "grasps", "grasp_time")


def figures_of(rows: list[dict]) -> dict[str, dict[int, float | None]]:
    """Per figure of :data:`FIGURES`, ``{seed: value}``: ``None`` for a rollout the robot faulted in."""
    out: dict[str, dict[int, float | None]] = {k: {} for k in FIGURES}
    for r in rows:
        seed, ok = int(r["seed"]), r.get("status") != "fault"
        out["coverage_end"][seed] = _number(r.get("coverage_end")) if ok else None
        out["grasps"][seed] = _number(r.get("grasps")) if ok else None
        times = [a.get("robot_time") for a in r.get("attempts") or []
                 if isinstance(a, dict) and a.get("grasp_started") and a.get("status") != "cancelled"]
        times = [t for t in map(_number, times) if t is not None]
        out["grasp_time"][seed] = sum(times) / len(times) if ok and times else None
    return out


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        return None
    return float(v)


#: what runs an arm: ``(arm, seed, rollouts) -> rows`` (a study's own, or a test's stand-in)
Runner = Callable[[Arm, int, int], list[dict]]


def folder_runner(runs: Path, tree: Path, engine=None) -> Runner:
    """The runner of a study whose arms go into folders below ``runs`` (:attr:`Arm.key`), with the task file
    ``tree``, on ``engine`` (``None``: here, one rollout after another)."""
    def run(arm: Arm, seed: int, rollouts: int) -> list[dict]:
        return run_arm(arm, tree, runs / arm.key, seed, rollouts, engine)

    return run
