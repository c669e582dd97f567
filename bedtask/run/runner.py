"""The runner: :func:`run_task` makes the run folder ready, builds the driver, strategy and tree, runs the rollouts
(:class:`~bedtask.run.rollouts.Rollouts`, here or on an engine's workers) and writes the summary."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import py_trees

from ..errors import ConfigError
from ..fileio import why as _why
from ..fileio import write_atomic
from ..media import ImageSink
from ..pickpoints import make_strategy
from ..trees import RunSpec, TaskFile
from ..version import __version__
from .distributed import run_on_engine
from .options import build_driver, describe, option_error, run_config, source_version, tick_periods
from .output import Prior, RunFiles, check_folder, lock_folder, prepare_out, sort_outputs, start_out
from .progress import Progress
from .rollouts import Rollouts, RunContext, close_strategy
from .summary import format_summary

if TYPE_CHECKING:
    from .parallel import Engine


@dataclass
class RunResult:
    """What :func:`run_task` did: the rollouts' records (with ``--resume``, those found too) as
    ``results.jsonl`` holds them, their ``timing.jsonl`` rows (wall times), the output folder, whether it was
    interrupted, and how many rollouts a resumed run found already done.  ``rollouts`` counts the finished
    rollouts; a run with ``keep_records=False`` returns no records or timing rows (they are in the files).
    ``fault`` is the fault that stopped the run (the faulted row's ``fault`` with its ``rollout`` and, as
    ``line``, :func:`~bedtask.run.records.fault_reason`), ``None`` if none did."""

    records: list[dict]
    out: Path
    interrupted: bool = False
    summary: str = ""
    files: dict[str, Path] = field(default_factory=dict)
    resumed: int = 0
    timing: list[dict] = field(default_factory=list)
    workers: int = 1
    rollouts: int = 0
    fault: dict | None = None


def run_task(task: TaskFile, spec: RunSpec, progress: Progress | None = None, driver=None,
             on_rollout: Callable[[dict], None] | None = None, existing: str = "refuse",
             engine: Engine | None = None, keep_records: bool = True, strategy=None) -> RunResult:
    """Run ``spec.rollouts`` rollouts of ``task``'s tree; see :mod:`bedtask.run` (and :func:`bedtask.run_tree`,
    the documented call around this one).

    ``engine`` runs the rollouts in worker processes (:class:`~bedtask.run.parallel.Engine`: a local Ray,
    or a Ray cluster); without one they run here, one after the other.  The rows are the same either way,
    written in rollout order.  ``driver`` may be given (already built) instead of being built from ``spec``
    (then the rollouts run here), and ``strategy`` (a :class:`~bedtask.pickpoints.PickPointStrategy` instance,
    set to the driver's bed and reach, run here and not closed) instead of ``spec.strategy``'s.  ``existing`` says what
    to do with an output folder that holds results: ``refuse`` (a ConfigError), ``resume`` (keep the
    rollouts recorded there, refusing another configuration, and run the rest), ``overwrite`` (delete them).
    A folder that holds anything but a run's own files (a dataset, a reproduction, files of the user's) is
    refused whatever ``existing`` says.  The run locks its folder before it changes anything there and holds
    the lock to its end: another writer of it, here or in another process, is refused in one line.
    ``keep_records=False`` keeps no rollout's record in memory (the summary is computed as they come), so
    that a run's memory does not grow with its rollouts: :attr:`RunResult.records` is then empty.
    Raises :class:`~bedtask.errors.ConfigError` for bad options, :class:`OutputError` when an output file
    cannot be written, and :class:`~bedtask.errors.DriverError` if the driver fails outside an action
    (other than a :class:`~bedtask.errors.DriverFault` in the reset, which is recorded as a faulted rollout);
    finished rollouts are on disk either way.  A rollout the robot faulted in is recorded with status
    ``fault``; then the run stops (:attr:`RunResult.fault`) unless ``spec.on_fault`` is ``next`` (a fault in
    the reset stops it anyway).
    """
    progress = progress or Progress(quiet=True)
    out = Path(spec.out)
    files = RunFiles(out)
    config = run_config(task, spec)
    lock = None
    own_driver = driver is None
    try:
        if out.is_dir():  # refuse (or check a resumed run) before the driver is built, holding the folder
            check_folder(out)  # nothing is made in a folder that is not a run's, not even the lock file
            lock = lock_folder(out)
            prior = prepare_out(files, config, existing, progress)
        driver = driver or build_driver(spec)  # a bad driver or blanket name fails before anything is written
        progress.message(describe(spec, task.path))
        if lock is None:
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ConfigError(f"cannot create output folder {out}: {_why(exc)}") from None
            lock = lock_folder(out)
            prior = prepare_out(files, config, existing, progress)  # (another run may have begun there)
        ctx = RunContext(task, spec, driver, strategy, files, progress=progress, prior=prior, on_rollout=on_rollout,
                         keep_records=keep_records)
        return _run(ctx, config, engine if own_driver and strategy is None else None, given=strategy is not None)
    finally:
        if own_driver and driver is not None:
            driver.close()
        if lock is not None:
            lock.release()


def _run(ctx: RunContext, config: dict, engine: Engine | None, given: bool) -> RunResult:
    """Set up the strategy (the caller's, ``given``, or the run's) and the tree, start the folder, run the rollouts
    (on ``engine``'s workers, or here) and write the summary."""
    spec, driver, files, prior = ctx.spec, ctx.driver, ctx.files, ctx.prior
    ctx.strategy = _strategy(spec, driver, ctx.strategy)
    ctx.tree = py_trees.trees.BehaviourTree(ctx.task.build())
    ctx.images = ImageSink(files.out / "images") if spec.images else None
    ctx.tree.setup(driver=driver, strategy=ctx.strategy, images=ctx.images)
    start_out(files, prior)  # the run can start: only now is anything deleted or cut
    ctx.periods = tick_periods(spec, driver, ctx.strategy)
    ctx.done = {rec["rollout"] for rec in prior.records}
    if ctx.done:
        ctx.progress.message(f"resuming: {len(ctx.done)} of {spec.rollouts} rollout(s) already in {files.results}")
    _write_run_json(files.run, config, driver, ctx.periods, prior)
    run = Rollouts(ctx)
    try:
        if engine is None:
            run.all()
        else:
            run_on_engine(engine, run)
    finally:
        run.close()
        ctx.tree.shutdown()
        if not given:  # the caller's own instance is the caller's to close
            close_strategy(ctx.strategy)
        ctx.progress.close(done=len(ctx.done) + run.kept)
    if not run.interrupted:
        sort_outputs(files)  # rollouts finished out of order before an interruption, resumed: in order again
    return _result(ctx, run, engine)


def _strategy(spec: RunSpec, driver, given):
    """The run's strategy, built for the driver's bed and reach; or the caller's instance ``given``, set to them as
    :func:`~bedtask.pickpoints.make_strategy` sets the strategies it builds."""
    if given is not None:
        given.bed, given.robot_reach = driver.bed, float(driver.reach_beyond_centre)
        return given
    try:
        return make_strategy(spec.strategy, spec.strategies.get(spec.strategy, {}), bed=driver.bed,
                             robot_reach=driver.reach_beyond_centre)
    except ConfigError as exc:
        raise option_error(spec, "strategy", str(exc)) from None


def _result(ctx: RunContext, run: Rollouts, engine: Engine | None) -> RunResult:
    """Write the summary table of the finished run; what it did."""
    prior, files, driver = ctx.prior, ctx.files, ctx.driver
    keep = ctx.keep_records
    everything = sorted(prior.records + run.records, key=lambda rec: rec["rollout"]) if keep else []
    timing = sorted(prior.timing + run.timing, key=lambda t: t["rollout"]) if keep else []
    count = len(ctx.done) + run.kept
    dry = bool(getattr(driver, "dry_run", False))
    title = (f"{Path(ctx.task.path).name}: {count} rollout(s)" + (" (dry run)" if dry else "")
             + (" (interrupted)" if run.interrupted else "")
             + (f" (stopped: the robot faulted in rollout {run.fault['rollout']})" if run.fault else ""))
    summary = format_summary(run.summary.rows(), title)
    paths = files.as_dict()
    if dry:
        paths["plans"] = Path(getattr(driver, "plans_folder", None) or files.out / "plans")
        summary += f"\n{run.summary.dry_run_line()}; each grasp's plan and picture in {paths['plans']}/\n"
    write_atomic(files.summary, summary)
    return RunResult(everything, files.out, run.interrupted, summary, paths, resumed=len(ctx.done), timing=timing,
                     workers=engine.workers if engine is not None else 1, rollouts=count, fault=run.fault)


def _write_run_json(path: Path, config: dict, driver, periods: tuple[float, float], prior: Prior) -> None:
    now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    write_atomic(path, json.dumps({
        **config, "robot": driver.name, "tick_periods_s": {"every": periods[0], "waiting": periods[1]},
        "bedtask_version": __version__, "py_trees_version": py_trees.version.__version__,
        "started": prior.started or now, "resumed": [*prior.resumes, now] if prior.started else [],
        "argv": sys.argv, **source_version(),
    }, indent=2) + "\n")


