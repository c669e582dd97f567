"""The Python API of a run: :func:`run_tree` runs a tree for N rollouts and returns the records as objects.

``bedtask run`` is this call with the command line's options::

    import bedtask

    report = bedtask.run_tree("trees/bed_making.yaml", driver="stub", strategy=MyStrategy(), rollouts=2)
    for r in report.rollouts:
        print(r.rollout, r.status, r.coverage_end, [a.outcome for a in r.attempts])

The tree is a task file's path, YAML text, a mapping (a task file's contents) or a loaded
:class:`~bedtask.trees.TaskFile`; the driver and the strategy are registered names (``package.module:Name``
too) or instances.  Every option of ``bedtask run`` is a keyword argument; ``None`` keeps the task file's
``run:`` value.  ``out=None`` runs into a temporary folder that is removed afterwards (the report keeps the
records and the summary).
"""

from __future__ import annotations

import contextlib
import importlib.util
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..manipulator import Manipulator
from ..pickpoints import STRATEGIES, PickPointStrategy
from ..registry import DRIVERS
from ..trees import TaskFile, load
from .options import Overrides, resolve, takes_blanket
from .progress import Progress
from .runner import RunResult, run_task


@dataclass(frozen=True)
class Attempt:
    """One grasp attempt of a rollout (the main fields of its ``results.jsonl`` entry; ``row``: all of it)."""

    side: str
    attempt: int
    status: str
    outcome: str | None = None
    failure_reason: str | None = None
    pick_px: tuple[float, float] | None = None
    strategy: str | None = None
    covered: bool | None = None
    coverage_before: float | None = None
    coverage_after: float | None = None
    row: dict = field(default_factory=dict, repr=False, compare=False)


@dataclass(frozen=True)
class Rollout:
    """One rollout's record, as ``results.jsonl`` holds it (``row``), with its main fields as attributes.
    ``rollout`` is numbered from 0, as on the console and in ``bedtask replay``; ``status`` is the tree's, and
    ``bed_made``/``sides_covered`` say whether the bed was made (:func:`~bedtask.run.records.bed_verdict`;
    ``None`` in rows of runs made before they were recorded)."""

    rollout: int
    seed: int
    robot: str
    driver: str
    strategy: str
    status: str
    bed_made: bool | None = None
    sides_covered: int | None = None
    blanket: str | None = None
    coverage_start: float | None = None
    coverage_end: float | None = None
    coverage_gain: float | None = None
    grasps: int = 0
    attempts: tuple[Attempt, ...] = ()
    robot_time: float | None = None
    ticks: int = 0
    failure: dict | None = None
    fault: dict | None = None
    wall_time: float | None = None
    row: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_row(cls, row: dict, timing: dict | None = None) -> Rollout:
        """The record of a ``results.jsonl`` row (and its ``timing.jsonl`` row, for ``wall_time``)."""
        names = {f.name for f in fields(cls)} - {"attempts", "row", "wall_time"}
        attempts = tuple(_attempt(a) for a in row.get("attempts") or ())
        wall = (timing or {}).get("wall_time")
        return cls(**{k: row[k] for k in names if k in row}, attempts=attempts, wall_time=wall, row=dict(row))


def _attempt(a: dict) -> Attempt:
    names = {f.name for f in fields(Attempt)} - {"row", "pick_px"}
    pick = a.get("pick_px")
    return Attempt(**{k: a[k] for k in names if k in a}, pick_px=tuple(pick) if pick else None, row=dict(a))


@dataclass(frozen=True)
class RunReport:
    """What :func:`run_tree` did: the rollouts (in rollout order; none with ``keep_records=False``), the
    summary table, the output folder (``None`` for ``out=None``) and its files, whether Ctrl-C interrupted it,
    the fault that stopped it (``None`` if none did), how many rollouts a resumed run found done, the workers,
    and how many rollouts finished."""

    rollouts: list[Rollout]
    summary: str
    out: Path | None
    files: dict[str, Path]
    interrupted: bool = False
    fault: dict | None = None
    resumed: int = 0
    workers: int = 1
    count: int = 0

    def written(self) -> list[Path]:
        """What the run wrote into its folder: ``run.json``, ``results.jsonl``, ``timing.jsonl``, ``ticks.jsonl``,
        ``summary.md``, and the ``images/`` and ``plans/`` folders where it made them (none for ``out=None``)."""
        paths = [self.files[k] for k in ("run", "results", "timing", "ticks", "summary") if k in self.files]
        if self.out is not None and (self.out / "images").is_dir():
            paths.append(self.out / "images")
        if "plans" in self.files:
            paths.append(self.files["plans"])
        return paths

    def wrote_line(self) -> str:
        """The closing line of ``bedtask run``: ``wrote RUN/run.json, RUN/results.jsonl, ..., RUN/images/``."""
        files = {self.files.get(k) for k in ("run", "results", "timing", "ticks", "summary")}
        return "wrote " + ", ".join(str(p) if p in files else f"{p}/" for p in self.written())


def run_tree(tree: str | Path | Mapping | TaskFile, *, driver: str | Manipulator | None = None,
             strategy: str | PickPointStrategy | None = None, rollouts: int | None = None,
             seed: int | None = None, out: str | Path | None = None, workers: int | None = None,
             ray_address: str | None = None, on_fault: str | None = None, blanket: str | None = None,
             params: dict | None = None, images: bool | None = None, max_ticks: int | None = None,
             max_wall: float | None = None, tick_period: float | None = None, existing: str = "refuse",
             progress: Progress | bool = False, keep_records: bool = True,
             note: Callable[[str], None] | None = None, dry_run: bool = False) -> RunReport:
    """Run ``tree`` for ``rollouts`` rollouts with ``driver`` and ``strategy``; see :mod:`bedtask.run.api`.

    ``driver``/``strategy``: a name or an instance (an instance runs here, in this process: ``workers`` more
    than 1 is refused for a strategy instance; a driver instance is not closed).  ``params``: the strategy's
    parameters (by name only), over the file's.  ``workers``/``ray_address``: as ``--workers`` /
    ``--ray-address`` (default: one per core for a simulated robot, else 1).  ``existing``: ``refuse``,
    ``resume`` or ``overwrite`` an output folder that holds a run.  ``progress``: ``True`` for the progress
    display on stderr (or a :class:`~bedtask.run.Progress`).  ``dry_run``: as ``--dry-run`` (plan, send nothing).
    Raises :class:`~bedtask.errors.ConfigError` for
    bad input (a task file's at its file:line) and :class:`~bedtask.errors.DriverError` for a robot that failed
    outside an action; a fault inside one is a rollout with status ``fault`` (:attr:`RunReport.fault`).
    """
    task = _task(tree)
    if isinstance(strategy, PickPointStrategy) and params:
        raise ConfigError("params go with a strategy name; build the strategy instance with them instead")
    if not isinstance(progress, Progress):
        progress = Progress(quiet=not progress)
    spec = resolve(task, Overrides(
        driver=_name_or_none(driver, Manipulator, "driver"), strategy=_name_or_none(strategy, PickPointStrategy,
                                                                                    "strategy"),
        blanket=blanket, rollouts=rollouts, seed=seed, out=None if out is None else str(out), images=images,
        max_ticks=max_ticks, tick_period=tick_period, max_wall=max_wall, on_fault=on_fault, params=params))
    if isinstance(driver, Manipulator):
        if dry_run:
            raise ConfigError("dry_run goes with a driver name; build the driver instance with dry_run=True instead")
        spec.driver = DRIVERS.name_of(type(driver))
    if dry_run:  # a driver parameter, as the file's run: drivers: NAME: {dry_run: true}
        spec.drivers = {**spec.drivers, spec.driver: {**spec.drivers.get(spec.driver, {}), "dry_run": True}}
    if isinstance(strategy, PickPointStrategy):
        spec.strategy = STRATEGIES.name_of(type(strategy))
    if blanket is not None and not takes_blanket(spec.driver):
        progress.message(f"note: --blanket applies to simulated drivers only; {spec.driver} ignores it")
    own = driver if isinstance(driver, Manipulator) else None
    instance = strategy if isinstance(strategy, PickPointStrategy) else None
    engine = None if own is not None else engine_for(spec.driver, spec.strategy, spec.rollouts, workers,
                                                     ray_address, note, instance is not None)
    with contextlib.ExitStack() as stack:
        if out is None:
            spec.out = stack.enter_context(tempfile.TemporaryDirectory(prefix="bedtask-run-"))
        if engine is not None:
            stack.enter_context(engine)
        result = run_task(task, spec, progress, driver=own, engine=engine, existing=existing,
                          keep_records=keep_records, strategy=instance)
    return _report(result, kept=out is not None)


def _report(result: RunResult, kept: bool) -> RunReport:
    timing = {t["rollout"]: t for t in result.timing}
    return RunReport([Rollout.from_row(r, timing.get(r["rollout"])) for r in result.records], result.summary,
                     result.out if kept else None, dict(result.files) if kept else {}, result.interrupted,
                     result.fault, result.resumed, result.workers, result.rollouts)


def _task(tree: Any) -> TaskFile:
    """The validated task file of ``tree``: a path, YAML text, a mapping of a task file's contents, a TaskFile."""
    if isinstance(tree, TaskFile):
        if tree.tree is None:
            raise ConfigError(f"{tree.path}: has no 'tree:' to run (only sub-trees)")
        return tree
    if isinstance(tree, Mapping):
        import yaml

        tree = yaml.safe_dump(dict(tree), sort_keys=False)
    if isinstance(tree, str) and "\n" in tree:
        task = load(Path.cwd() / "tree.yaml", text=tree)  # includes start at the working folder
    elif isinstance(tree, str | Path):
        if not Path(tree).is_file():
            raise ConfigError(f"task file {str(tree)!r} not found")
        task = load(tree)
    else:
        raise ConfigError(f"tree must be a task file's path, YAML text, a mapping or a TaskFile, got "
                          f"{type(tree).__name__}")
    return _task(task)


def _name_or_none(value: Any, cls: type, what: str) -> str | None:
    """``value`` if it is a name, ``None`` for an instance of ``cls`` or nothing; else one line."""
    if value is None or isinstance(value, cls):
        return None
    if isinstance(value, str):
        return value
    hint = f" ({value.__name__}())" if isinstance(value, type) else ""
    raise ConfigError(f"{what} must be a name or a {cls.__name__} instance{hint}, got {type(value).__name__}")


def engine_for(driver: str, strategy: str, rollouts: int, workers: int | None = None,
               ray_address: str | None = None, note: Callable[[str], None] | None = None,
               instance: bool = False):
    """The :class:`~bedtask.run.parallel.Engine` for ``rollouts`` rollouts on ``driver`` with ``strategy``, or
    ``None`` (they run in this process).  ``workers`` is checked as every command checks it
    (:func:`~bedtask.run.parallel.local_workers`: capped at the cores, with a note to ``note``).  A strategy
    given as an instance runs here (``workers`` more than 1 refused)."""
    from .parallel import Engine, check_parallel, default_workers, local_workers

    local_workers(workers)  # a whole number of at least 1, or one line
    if instance:
        if ray_address is not None or (workers or 1) > 1:
            raise ConfigError("a strategy instance runs in this process: give its name (or package.module:Name) "
                              "to run rollouts in workers")
        return None
    driver_cls, strategy_cls = DRIVERS.get(driver), STRATEGIES.get(strategy)
    if ray_address is not None:
        check_parallel(driver, driver_cls, strategy, strategy_cls, 2)
        return Engine(address=ray_address)
    n = workers if workers is not None else min(default_workers(driver_cls, strategy_cls), rollouts)
    check_parallel(driver, driver_cls, strategy, strategy_cls, n)
    if n > 1 and workers is None and importlib.util.find_spec("ray") is None:
        return None  # Ray is not installed (pip install 'bedtask[dist]'): one after the other, here
    n = local_workers(n, note)  # at most the cores, with a note
    return Engine(workers=n) if n > 1 else None
