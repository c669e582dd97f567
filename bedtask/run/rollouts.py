"""One run's rollouts in this process: each started, ticked to its end (or a limit, or Ctrl-C), logged and
recorded (:class:`Rollouts`, over a :class:`RunContext`); the steps every rollout begins and ends with
(:func:`start_rollout`, :func:`stop_rollout`), and Ctrl-C between ticks (:class:`Interrupt`)."""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import py_trees
from py_trees.common import Status

from ..behaviours import NAMESPACE, latch_fault, latched_fault
from ..errors import BedtaskError, DriverFault
from ..fileio import OutputError
from ..media import ImageSink
from ..trees import RunSpec, TaskFile
from ..types import Side
from .options import takes_blanket, waiting_for_pick
from .output import LineFile, Prior, RunFiles
from .progress import Progress, eta_seconds
from .records import fault_reason, rollout_line, rollout_record, running_attempt, split_timing, with_timing
from .summary import Summary
from .ticklog import MemoryLines, TickLog

#: the signals that stop a run between ticks: Ctrl-C, and the polite stop of ``kill``, a service manager or a
#: cluster's scheduler (whose default would end the process at once, with a real robot's goal still running)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupt:
    """Ctrl-C (or SIGTERM) between ticks, as a context manager: either signal sets :attr:`requested` (checked
    between ticks); a second raises KeyboardInterrupt at once.  Outside the main thread it catches nothing."""

    def __init__(self) -> None:
        self.requested = False
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = {sig: signal.signal(sig, self._handler) for sig in STOP_SIGNALS}
        return self

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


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


def close_strategy(strategy) -> None:
    """Close a strategy that has a ``close()`` (e.g. the human strategy's click server), never raising."""
    close = getattr(strategy, "close", None)  # e.g. the human strategy's click server
    if callable(close):
        try:
            close()
        except Exception:  # noqa: BLE001 - closing must not hide how the run ended
            pass


@dataclass
class RunContext:
    """What one run's rollouts run with, built once per run (per worker process on Ray)."""

    #: the task file (its tree's blackboard wiring) and the resolved run options
    task: TaskFile
    spec: RunSpec
    #: the driver, the run's pick-point strategy and the tree set up with them
    driver: object
    strategy: object
    #: the run folder's files; ``None``: a worker's, whose lines are kept in memory and sent back to the run
    files: RunFiles | None = None
    #: the tree, set up with the driver and the strategy (by the runner, before the rollouts)
    tree: py_trees.trees.BehaviourTree | None = None
    #: every tick padded to ``periods[0]`` seconds, one that waits for a pick point to ``periods[1]``
    #: (:func:`~bedtask.run.options.tick_periods`)
    periods: tuple[float, float] = (0.0, 0.0)
    #: where the images go (``--images``), else ``None``
    images: ImageSink | None = None
    progress: Progress = field(default_factory=lambda: Progress(quiet=True))
    #: what the folder already holds (a resumed run's rollouts), and the rollouts done there
    prior: Prior = field(default_factory=Prior)
    done: set[int] = field(default_factory=set)
    #: called with each finished rollout's row
    on_rollout: Callable[[dict], None] | None = None
    #: keep each row and timing row in memory (else they are only in the files)
    keep_records: bool = True


class Rollouts:
    """The rollouts of one run: each started, ticked to its end (or a limit, or Ctrl-C), logged and recorded.

    The tree is ticked with :meth:`BehaviourTree.tick` and a post-tick handler (:meth:`_after_tick`: count,
    log, show progress); the loop around it checks Ctrl-C, the end and the limits, and pads the tick.
    """

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx
        self.spec, self.progress, self.driver, self.strategy = ctx.spec, ctx.progress, ctx.driver, ctx.strategy
        self.tree, self.root, self.images = ctx.tree, ctx.tree.root, ctx.images
        self.period, self.wait_period = ctx.periods
        self.files, self.done, self.prior, self.on_rollout = ctx.files, ctx.done, ctx.prior, ctx.on_rollout
        self.blanket = ctx.spec.blanket if takes_blanket(ctx.spec.driver) else None
        self.wiring_keys = list(ctx.task.wiring())
        prior, files, keep_records = ctx.prior, ctx.files, ctx.keep_records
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
        self.stop = Interrupt()
        if files is None:  # a worker's: the lines go back to the run, which writes them
            self.results, self.timings, self.ticks_out = MemoryLines(), MemoryLines(), MemoryLines()
        else:
            self.results = LineFile(files.results)
            try:
                self.timings = LineFile(files.timing)
                self.ticks_out = LineFile(files.ticks)
            except OutputError:
                self.close()
                raise
        self.log = TickLog(self.ticks_out, self.root)
        self.tree.visitors.append(self.log)

    def all(self) -> None:
        """Every rollout not done yet, until Ctrl-C; an output fault stops the run, saying what it kept."""
        try:
            with Interrupt() as self.stop:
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
            raise OutputError(f"{exc}; the run stopped, {kept} finished rollout(s) kept in {self.files.results} "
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
        record = rollout_record(r, seed, self.spec, self.driver, self.strategy, self.blanket, status, self.ticks, wall)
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
        done = len(self.done) + self.kept
        self.progress.message(rollout_line(row, done, self.spec.rollouts, timing.get("wall_time")))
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
        self._show(side, running_attempt(self.root, side), action, time.perf_counter() - self.wall0)

    def _show(self, side: str | None, attempt: int | None, action: str, elapsed: float) -> None:
        left = self.spec.rollouts - len(self.done)
        mean = self.wall_sum / self.wall_n if self.wall_n else None
        self.progress.update(self.r, self.spec.rollouts, side, attempt, action,
                             eta_seconds(mean, left, self.wall_n, elapsed), done=len(self.done) + self.kept)

    def _limit(self) -> str | None:
        if self.ticks >= self.spec.max_ticks:
            return "max_ticks"
        if self.spec.max_wall is not None and time.perf_counter() - self.wall0 >= self.spec.max_wall:
            return "max_wall"
        return None

    def _pad(self, t_tick: float) -> None:
        """Sleep out the rest of the tick period (the waiting period if the tree waits for a pick point)."""
        pad = self.wait_period if waiting_for_pick(self.tree.tip()) else self.period
        if pad > 0:
            rest = pad - (time.monotonic() - t_tick)
            if rest > 0:
                time.sleep(rest)

    def close(self) -> None:
        for fh in (getattr(self, name, None) for name in ("results", "timings", "ticks_out")):
            if fh is not None:
                fh.close()
