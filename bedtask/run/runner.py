"""The runner: :func:`run_task` builds the driver, strategy and tree, ticks rollout after rollout (each one a
:meth:`_Rollouts.rollout`), records each, and handles Ctrl-C between ticks."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import py_trees
from py_trees.common import Status

from ..behaviours import NAMESPACE, latch_fault, latched_fault
from ..errors import BedtaskError, ConfigError, DriverFault
from ..fileio import OutputError, write_atomic
from ..fileio import why as _why
from ..media import ImageSink
from ..pickpoints import make_strategy
from ..trees import RunSpec, TaskFile
from ..types import Side
from ..version import __version__
from .options import (
    _option_error,
    _waiting,
    build_driver,
    describe,
    run_config,
    source_version,
    takes_blanket,
    tick_periods,
)
from .output import LineFile, _prepare_out, _Prior, _start_out, check_folder, lock_folder, sort_outputs
from .progress import Progress, _eta
from .records import _record, _rollout_line, _running_attempt, fault_reason, split_timing, with_timing
from .summary import Summary, format_summary
from .ticklog import MemoryLines, TickLog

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


class _Interrupt:
    """SIGINT -> a flag checked between ticks; a second SIGINT raises KeyboardInterrupt at once."""

    def __init__(self) -> None:
        self.requested = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def clear_blackboard(keys: list[str] | tuple[str, ...] = ()) -> None:
    """Remove ``keys`` and every key of the task's namespace (``/bed/...``) from py_trees' global blackboard."""
    storage = py_trees.blackboard.Blackboard.storage
    for k in list(storage):
        if k in keys or k.startswith(NAMESPACE + "/"):
            del storage[k]


def start_rollout(driver, strategy, seed: int, keys: list[str] | tuple[str, ...] = ()) -> None:
    """Begin a rollout as every run does: clear the task's blackboard ``keys``, reset the driver at the
    bottom side with ``seed`` and re-seed the strategy."""
    clear_blackboard(keys)
    driver.reset(seed=seed, side=Side.BOTTOM)
    strategy.reset(seed)


def stop_rollout(root: py_trees.behaviour.Behaviour, driver) -> None:
    """End a rollout that did not end by itself (a limit, Ctrl-C): pre-empt the tree, so that running
    behaviours cancel their driver actions, and open the gripper."""
    root.stop(Status.INVALID)
    driver.release()


def _stop(root, driver) -> None:
    """:func:`stop_rollout`, as far as that still works (after a crash or a second Ctrl-C)."""
    try:
        stop_rollout(root, driver)
    except (BedtaskError, RuntimeError):
        pass


def stop_after_fault(root: py_trees.behaviour.Behaviour, driver) -> None:
    """Leave the robot safe after a fault: pre-empt the tree (running actions cancelled), then open the
    gripper; each step guarded, so that a second failure during the cleanup does not mask the first fault."""
    try:
        root.stop(Status.INVALID)
    except Exception:  # noqa: BLE001 - the fault already latched is the one reported
        pass
    try:
        driver.release()
    except Exception:  # noqa: BLE001
        pass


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
    files = {"run": out / "run.json", "results": out / "results.jsonl", "ticks": out / "ticks.jsonl",
             "timing": out / "timing.jsonl", "summary": out / "summary.md"}
    config = run_config(task, spec)
    lock = None
    own_driver = driver is None
    try:
        if out.is_dir():  # refuse (or check a resumed run) before the driver is built, holding the folder
            check_folder(out)  # nothing is made in a folder that is not a run's, not even the lock file
            lock = lock_folder(out)
            prior = _prepare_out(out, files, config, existing, progress)
        driver = driver or build_driver(spec)  # a bad driver or blanket name fails before anything is written
        progress.message(describe(spec, task.path))
        if lock is None:
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ConfigError(f"cannot create output folder {out}: {_why(exc)}") from None
            lock = lock_folder(out)
            prior = _prepare_out(out, files, config, existing, progress)  # (another run may have begun there)
        return _run(task, spec, progress, driver, out, files, config, prior, on_rollout,
                    engine if own_driver and strategy is None else None, keep_records, strategy)
    finally:
        if own_driver and driver is not None:
            driver.close()
        if lock is not None:
            lock.release()


def _run(task, spec, progress, driver, out, files, config, prior: _Prior, on_rollout, engine,
         keep_records: bool = True, given=None) -> RunResult:
    strategy = given
    if given is None:
        try:
            strategy = make_strategy(spec.strategy, spec.strategies.get(spec.strategy, {}), bed=driver.bed,
                                     robot_reach=driver.reach_beyond_centre)
        except ConfigError as exc:
            raise _option_error(spec, "strategy", str(exc)) from None
    else:  # the caller's instance, set as make_strategy sets the strategies it builds
        strategy.bed, strategy.robot_reach = driver.bed, float(driver.reach_beyond_centre)
    root = task.build()
    tree = py_trees.trees.BehaviourTree(root)
    images = ImageSink(out / "images") if spec.images else None
    tree.setup(driver=driver, strategy=strategy, images=images)
    _start_out(out, files, prior)  # the run can start: only now is anything deleted or cut
    periods = tick_periods(spec, driver, strategy)
    done = {rec["rollout"] for rec in prior.records}
    if done:
        progress.message(f"resuming: {len(done)} of {spec.rollouts} rollout(s) already in {files['results']}")
    _write_run_json(files["run"], config, driver, periods, prior)
    run = _Rollouts(task, spec, progress, driver, strategy, tree, images, periods, files, done, prior, on_rollout,
                    keep_records=keep_records)
    try:
        if engine is None:
            run.all()
        else:
            engine.run(run, task, spec)
    finally:
        run.close()
        tree.shutdown()
        if given is None:  # the caller's own instance is the caller's to close
            _close_strategy(strategy)
        progress.close(done=len(done) + run.kept)
    if not run.interrupted:
        sort_outputs(files)  # rollouts finished out of order before an interruption, resumed: in order again
    everything = sorted(prior.records + run.records, key=lambda rec: rec["rollout"]) if keep_records else []
    timing = sorted(prior.timing + run.timing, key=lambda t: t["rollout"]) if keep_records else []
    count = len(done) + run.kept
    dry = bool(getattr(driver, "dry_run", False))
    title = (f"{Path(task.path).name}: {count} rollout(s)" + (" (dry run)" if dry else "")
             + (" (interrupted)" if run.interrupted else "")
             + (f" (stopped: the robot faulted in rollout {run.fault['rollout']})" if run.fault else ""))
    summary = format_summary(run.summary.rows(), title)
    if dry:
        files["plans"] = Path(getattr(driver, "plans_folder", None) or out / "plans")
        summary += f"\n{run.summary.dry_run_line()}; each grasp's plan and picture in {files['plans']}/\n"
    write_atomic(files["summary"], summary)
    return RunResult(everything, out, run.interrupted, summary, files, resumed=len(done), timing=timing,
                     workers=engine.workers if engine is not None else 1, rollouts=count, fault=run.fault)


def _write_run_json(path: Path, config: dict, driver, periods: tuple[float, float], prior: _Prior) -> None:
    now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    write_atomic(path, json.dumps({
        **config, "robot": driver.name, "tick_periods_s": {"every": periods[0], "waiting": periods[1]},
        "bedtask_version": __version__, "py_trees_version": py_trees.version.__version__,
        "started": prior.started or now, "resumed": [*prior.resumes, now] if prior.started else [],
        "argv": sys.argv, **source_version(),
    }, indent=2) + "\n")


def _close_strategy(strategy) -> None:
    close = getattr(strategy, "close", None)  # e.g. the human strategy's click server
    if callable(close):
        try:
            close()
        except Exception:  # noqa: BLE001 - closing must not hide how the run ended
            pass


class _Rollouts:
    """The rollouts of one run: each started, ticked to its end (or a limit, or Ctrl-C), logged and recorded.

    The tree is ticked with :meth:`BehaviourTree.tick` and a post-tick handler (:meth:`_after_tick`: count,
    log, show progress); the loop around it checks Ctrl-C, the end and the limits, and pads the tick.
    """

    def __init__(self, task, spec, progress, driver, strategy, tree, images, periods, files, done, prior,
                 on_rollout, memory: bool = False, keep_records: bool = True) -> None:
        self.spec, self.progress, self.driver, self.strategy = spec, progress, driver, strategy
        self.tree, self.root, self.images = tree, tree.root, images
        self.period, self.wait_period = periods
        self.files, self.done, self.prior, self.on_rollout = files, done, prior, on_rollout
        self.blanket = spec.blanket if takes_blanket(spec.driver) else None
        self.wiring_keys = list(task.wiring())
        #: the finished rollouts' rows and timing rows (kept only with ``keep_records``), their count, their
        #: summary (of the prior rollouts too, in rollout order) and the sum of their wall times (for the ETA)
        self.records: list[dict] = []
        self.timing: list[dict] = []
        self.keep_records, self.kept = keep_records, 0
        self.summary = Summary()
        for rec in sorted(with_timing(prior.records, prior.timing), key=lambda rec: rec["rollout"]):
            self.summary.add(rec)
        self.wall_sum, self.wall_n = 0.0, 0
        self.interrupted = False
        #: the fault that stops the run (set by :meth:`keep` when a faulted row is kept; see ``on_fault``)
        self.fault: dict | None = None
        self.stop = _Interrupt()
        if memory:  # a worker's: the lines go back to the run, which writes them
            self.results, self.timings, self.ticks_out = MemoryLines(), MemoryLines(), MemoryLines()
        else:
            self.results = LineFile(files["results"])
            try:
                self.timings = LineFile(files["timing"])
                self.ticks_out = LineFile(files["ticks"])
            except OutputError:
                self.close()
                raise
        self.log = TickLog(self.ticks_out, self.root)
        tree.visitors.append(self.log)

    def all(self) -> None:
        """Every rollout not done yet, until Ctrl-C; an output fault stops the run, saying what it kept."""
        try:
            with _Interrupt() as self.stop:
                for r in range(self.spec.rollouts):
                    if r in self.done:
                        continue
                    if self.stop.requested or not self.rollout(r):
                        self.interrupted = True
                        break
                    if self.fault is not None:  # the robot faulted: its row is written, the run stops
                        break
        except KeyboardInterrupt:
            self.interrupted = True
            _stop(self.root, self.driver)
        except OutputError as exc:
            _stop(self.root, self.driver)
            kept = len(self.prior.records) + self.kept
            raise OutputError(f"{exc}; the run stopped, {kept} finished rollout(s) kept in {self.files['results']} "
                              "(continue with --resume)") from None

    def rollout(self, r: int) -> bool:
        """Run rollout ``r`` and record it; ``False`` if Ctrl-C interrupted it (then nothing is recorded).
        A :class:`~bedtask.errors.DriverFault` in the reset or the tree ends it with status ``fault``."""
        seed = self.spec.seed + r
        if self.images is not None:
            self.images.prefix = f"r{r:03d}"
        self.r, self.ticks = r, 0
        self._show(None, None, "resetting (tossing the blanket)", 0.0)
        self.wall0 = time.perf_counter()
        try:
            start_rollout(self.driver, self.strategy, seed, self.wiring_keys)
            status = None
        except DriverFault as exc:  # the reset itself faulted: recorded, and the run stops whatever on_fault says
            latch_fault(exc, None, during="reset")
            stop_after_fault(self.root, self.driver)
            status = "fault"
        self.log.start(r, seed)
        if status is None:
            status = self._tick_to_end()
        self.log.end(r, status or "interrupted", self.ticks, self.driver.robot_time, time.perf_counter() - self.wall0)
        if status is None:
            return False
        wall = time.perf_counter() - self.wall0
        record = _record(r, seed, self.spec, self.driver, self.strategy, self.blanket, status, self.ticks, wall)
        self.keep(*split_timing(record))
        return True

    def keep(self, row: dict, timing: dict, ticks: list[dict] | None = None) -> None:
        """Record a finished rollout: its tick-log lines (a worker's; here they are written as it runs), its
        row (synced to disk) and its timing row; then show it and call ``on_rollout``."""
        for line in ticks or ():
            self.ticks_out.write(line)
        if ticks:
            self.ticks_out.sync()
        self.results.write(row, sync=True)
        self.timings.write(timing)
        self.kept += 1
        if self.keep_records:
            self.records.append(row)
            self.timing.append(timing)
        self.summary.add({**row, "wall_time": timing.get("wall_time")})
        fault = row.get("fault") if row.get("status") == "fault" else None
        if fault is not None and (self.spec.on_fault != "next" or fault.get("during") == "reset"):
            self.fault = {"rollout": row["rollout"], **fault, "line": fault_reason(fault)}
        if timing.get("wall_time") is not None:
            self.wall_sum += timing["wall_time"]
            self.wall_n += 1
        self.progress.message(_rollout_line(row, self.spec.rollouts, timing.get("wall_time")))
        if self.on_rollout is not None:
            self.on_rollout(row)

    def _tick_to_end(self) -> str | None:
        """Tick until the tree ends (its status), the robot faults (``fault``: the tree is stopped at the end of
        that tick, the robot left safe), a limit stops it (``max_ticks``, ``max_wall``), or Ctrl-C (``None``)."""
        while True:
            if self.stop.requested:
                stop_rollout(self.root, self.driver)
                return None
            t_tick = time.monotonic()
            self.tree.tick(post_tick_handler=self._after_tick)
            if latched_fault() is not None:
                stop_after_fault(self.root, self.driver)
                return "fault"
            if self.root.status in (Status.SUCCESS, Status.FAILURE):
                return self.root.status.name.lower()
            limit = self._limit()
            if limit is not None:
                stop_rollout(self.root, self.driver)
                return limit
            self._pad(t_tick)

    def _after_tick(self, tree: py_trees.trees.BehaviourTree) -> None:
        """The post-tick handler: count the tick, log its transitions, show where the rollout is."""
        self.ticks += 1
        self.log.tick(self.ticks, self.driver.robot_time, time.perf_counter() - self.wall0)
        tip = tree.tip()
        side = self.driver.side.value if self.driver.side is not None else None
        action = f"{tip.name}: {tip.feedback_message}" if tip is not None else ""
        self._show(side, _running_attempt(self.root, side), action, time.perf_counter() - self.wall0)

    def _show(self, side: str | None, attempt: int | None, action: str, elapsed: float) -> None:
        left = self.spec.rollouts - len(self.done)
        mean = self.wall_sum / self.wall_n if self.wall_n else None
        self.progress.update(self.r, self.spec.rollouts, side, attempt, action, _eta(mean, left, self.wall_n, elapsed),
                             done=len(self.done) + self.kept)

    def _limit(self) -> str | None:
        if self.ticks >= self.spec.max_ticks:
            return "max_ticks"
        if self.spec.max_wall is not None and time.perf_counter() - self.wall0 >= self.spec.max_wall:
            return "max_wall"
        return None

    def _pad(self, t_tick: float) -> None:
        """Sleep out the rest of the tick period (the waiting period if the tree waits for a pick point)."""
        pad = self.wait_period if _waiting(self.tree.tip()) else self.period
        if pad > 0:
            rest = pad - (time.monotonic() - t_tick)
            if rest > 0:
                time.sleep(rest)

    def close(self) -> None:
        for fh in (getattr(self, name, None) for name in ("results", "timings", "ticks_out")):
            if fh is not None:
                fh.close()
