"""Rollouts (and collection episodes) in worker processes, on Ray.

:class:`Engine` is a local Ray on this machine (``workers`` processes; ``bedtask run --workers N``) or a
Ray cluster it joins (``address``; ``--ray-address``).  Each rollout is a task: a worker builds the driver,
the strategy and the tree once per run, and keeps them for the next rollout it is given.  The run writes
every finished rollout itself, in rollout order, so ``results.jsonl`` holds the same bytes whatever the
number of workers and whatever order they finish in (the rows hold no wall time: ``timing.jsonl`` does).

A worker that dies (killed, out of memory, its node lost) takes only its task with it: Ray runs the task
again on another worker, up to ``max_retries`` times, and since the run writes a rollout only when it has
its whole result, nothing is lost or written twice.  A rollout that fails with an error (a bad model
file, a driver fault outside an action) is not retried: it fails the run as it would without workers.

The workers need bedtask, and the files a run names (models, task files), at the same paths; they run in
the command's working directory where it exists on their node.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import BedtaskError, ConfigError
from ..fileio import OutputError

#: What to install when Ray is missing.
RAY_MISSING = "Ray is not installed: pip install 'bedtask[dist]' (or bash scripts/setup.sh)"


class WorkerLost(BedtaskError):
    """A task's worker died more often than the engine retries (one line: which task, how often)."""


def _ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_MISSING) from None
    return ray


def cores() -> int:
    """The CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@dataclass
class Engine:
    """Where tasks run: a local Ray of ``workers`` processes (default: one per core), or the Ray cluster at
    ``address`` (``"auto"``: the one this machine belongs to).  A context manager: Ray starts on entry (or
    at the first task) and a local Ray stops on exit; a cluster is left running."""

    workers: int | None = None
    address: str | None = None
    #: how often a task whose worker died is run again
    max_retries: int = 3
    #: a local Ray's session folder (default: Ray's, under /tmp/ray)
    temp_dir: str | None = None
    _started: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        if self.workers is not None and (not isinstance(self.workers, int) or self.workers < 1):
            raise ConfigError(f"--workers must be a whole number of at least 1, got {self.workers!r}")
        if self.workers is not None and self.address is not None:
            raise ConfigError("--workers starts a local Ray; with --ray-address the cluster's workers are used "
                              "(give one of them)")

    def __enter__(self) -> Engine:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start a local Ray, or connect to the cluster."""
        ray = _ray()
        if ray.is_initialized():
            return
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        os.environ.setdefault("MUJOCO_GL", "egl")  # the workers inherit it (headless rendering)
        quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
        try:
            if self.address is not None:
                ray.init(address=self.address, **quiet)
            else:
                ray.init(address="local", num_cpus=self.workers or cores(), _temp_dir=self.temp_dir,
                         object_store_memory=256 * 1024 * 1024, **quiet)
        except ConnectionError as exc:
            raise ConfigError(f"cannot join the Ray cluster at {self.address}: {str(exc).splitlines()[0]} (a cluster "
                              "with token authentication needs RAY_AUTH_MODE=token and its token in RAY_AUTH_TOKEN "
                              "or RAY_AUTH_TOKEN_PATH)") from None
        self._started = True

    def close(self) -> None:
        if self._started:
            _ray().shutdown()
            self._started = False

    @property
    def size(self) -> int:
        """The CPU slots tasks run on (a local Ray's workers, or the cluster's CPUs)."""
        if self.address is None:
            return self.workers or cores()
        self.start()
        return int(_ray().cluster_resources().get("CPU", 1))

    def describe(self) -> str:
        where = f"the Ray cluster at {self.address}" if self.address else "a local Ray"
        return f"{self.size} worker(s) on {where}"

    # -- tasks -------------------------------------------------------------
    def ordered(self, fn: Callable, shared: Any, items: Iterable) -> Ordered:
        """Run ``fn(shared, item)`` for every item as a task (``shared`` is sent once); an :class:`Ordered`
        that yields ``(item, result)`` in the items' order."""
        self.start()
        ray = _ray()
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(fn)
        ref = ray.put(shared)
        items = list(items)
        return Ordered(items, {remote.remote(ref, item): k for k, item in enumerate(items)}, self.max_retries)

    def run(self, run, task, spec) -> None:
        """The rollouts of ``run`` (a :class:`~bedtask.run.runner._Rollouts`) not done yet, as tasks; each
        finished one recorded in order.  Ctrl-C cancels the rest and keeps every finished one."""
        from .runner import _Interrupt

        spec = replace(spec, out=str(Path(spec.out).resolve()))
        todo = [r for r in range(spec.rollouts) if r not in run.done]
        shared = {"run": uuid.uuid4().hex, "task": task, "spec": spec, "cwd": os.getcwd()}
        t0, total, before = time.perf_counter(), spec.rollouts, len(run.done)
        tasks = self.ordered(rollout_task, shared, todo)
        run.progress.message(f"{len(todo)} rollout(s) on {self.describe()}")
        show = _Show(run.progress, total, before, t0)
        show(0, len(tasks.refs))
        output_failed = False
        try:
            with _Interrupt() as stop:
                for _r, (row, timing, ticks) in tasks.results(lambda: stop.requested):
                    run.keep(row, timing, ticks)
                    show(len(run.records), len(tasks.refs))
                if stop.requested:
                    run.interrupted = True
        except KeyboardInterrupt:
            run.interrupted = True
        except OutputError as exc:
            output_failed = True
            kept = len(run.prior.records) + len(run.records)
            raise OutputError(f"{exc}; the run stopped, {kept} finished rollout(s) kept in {run.files['results']} "
                              "(continue with --resume)") from None
        finally:
            tasks.cancel()
            if not output_failed:  # finished after a gap (Ctrl-C, a failed rollout): kept, not lost
                for _r, (row, timing, ticks) in tasks.leftovers():
                    run.keep(row, timing, ticks)


class _Show:
    """The progress display over all workers: rollouts done, running, rate and ETA."""

    def __init__(self, progress, total: int, before: int, t0: float) -> None:
        self.progress, self.total, self.before, self.t0 = progress, total, before, t0

    def __call__(self, done: int, running: int) -> None:
        elapsed = time.perf_counter() - self.t0
        left = self.total - self.before - done
        eta = elapsed / done * left if done else None
        self.progress.update(min(self.before + done, self.total - 1), self.total, None, None,
                             f"{running} rollout(s) to go", eta, done=self.before + done)


class Ordered:
    """Tasks whose results are taken in the items' order (:meth:`results`), whatever order they finish in."""

    def __init__(self, items: list, refs: dict, retries: int = 0) -> None:
        self.items, self.refs, self.retries = items, refs, retries
        self.finished: dict[int, Any] = {}
        self.next = 0

    def __len__(self) -> int:
        return len(self.items)

    def results(self, stop: Callable[[], bool] = lambda: False, poll: float = 0.2) -> Iterator[tuple[Any, Any]]:
        """``(item, result)`` in order as the tasks finish, until all are done or ``stop()``.  A task that
        failed raises its error (a dead worker, after the retries: :class:`WorkerLost`)."""
        ray = _ray()
        while self.next < len(self.items):
            while self.next in self.finished:
                k = self.next
                self.next += 1
                yield self.items[k], self.finished.pop(k)
            if self.next >= len(self.items) or stop():
                return
            ready, _ = ray.wait(list(self.refs), num_returns=1, timeout=poll)
            for ref in ready:
                k = self.refs.pop(ref)
                self.finished[k] = self._get(ref, self.items[k])

    def _get(self, ref, item):
        ray = _ray()
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else None
            if cause is not None:
                raise cause from None
            raise RuntimeError(str(exc).splitlines()[0]) from None
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.ObjectLostError) as exc:
            raise WorkerLost(f"task {item!r}: its worker died {1 + self.retries} time(s) "
                             f"({type(exc).__name__}); nothing of it was written") from None

    def cancel(self) -> None:
        """Cancel the tasks not finished (their workers are stopped)."""
        ray = _ray()
        for ref in list(self.refs):
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone
                pass
        self.refs.clear()

    def leftovers(self) -> Iterator[tuple[Any, Any]]:
        """The results that finished but were not taken (after a gap left by a stop), in order."""
        for k in sorted(self.finished):
            yield self.items[k], self.finished.pop(k)


# -- the worker's side -----------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def worker_state(key: str, build: Callable[[], Any]) -> Any:
    """What this worker process keeps for the job ``key`` (a run, a collection): built by ``build()`` at the
    job's first task here, then reused; the state of an earlier job is closed first (its ``close()``)."""
    state = _WORKER.get(key)
    if state is None:
        for old in _WORKER.values():
            old.close()
        _WORKER.clear()
        os.environ.setdefault("MUJOCO_GL", "egl")
        state = _WORKER[key] = build()
    return state


def rollout_task(shared: dict, r: int) -> tuple[dict, dict, list[dict]]:
    """A worker's task: rollout ``r`` of the run ``shared`` describes -> its row, timing row and tick-log
    lines.  The driver, strategy and tree are built at the worker's first rollout of the run, then kept."""
    def build():
        if shared.get("cwd") and os.path.isdir(shared["cwd"]):
            os.chdir(shared["cwd"])
        return _WorkerRun(shared["task"], shared["spec"])

    row, timing, ticks = worker_state(shared["run"], build).rollout(r)
    timing["worker"] = worker_id()
    return row, timing, ticks


def worker_id() -> dict:
    """Which worker ran a task: its Ray node (the first 12 hex digits of its id) and process."""
    import ray

    return {"node": ray.get_runtime_context().get_node_id()[:12], "pid": os.getpid()}


class _WorkerRun:
    """One run's driver, strategy and tree in a worker process."""

    def __init__(self, task, spec) -> None:
        import py_trees

        from ..media import ImageSink
        from ..pickpoints import make_strategy
        from .options import build_driver, tick_periods
        from .output import _Prior
        from .progress import Progress
        from .runner import _Rollouts

        self.driver = build_driver(spec)
        self.strategy = make_strategy(spec.strategy, spec.strategies.get(spec.strategy, {}), bed=self.driver.bed,
                                      robot_reach=self.driver.reach_beyond_centre)
        self.tree = py_trees.trees.BehaviourTree(task.build())
        images = ImageSink(Path(spec.out) / "images") if spec.images else None
        self.tree.setup(driver=self.driver, strategy=self.strategy, images=images)
        periods = tick_periods(spec, self.driver, self.strategy)
        self.run = _Rollouts(task, spec, Progress(quiet=True), self.driver, self.strategy, self.tree, images,
                             periods, {}, set(), _Prior(), None, memory=True)

    def rollout(self, r: int) -> tuple[dict, dict, list[dict]]:
        self.run.rollout(r)
        self.run.results.take()
        self.run.timings.take()
        return self.run.records.pop(), self.run.timing.pop(), self.run.ticks_out.take()

    def close(self) -> None:
        from .runner import _close_strategy

        self.tree.shutdown()
        _close_strategy(self.strategy)
        self.driver.close()


def default_workers(driver_cls, strategy_cls) -> int:
    """The workers a run uses when none are asked for: 1 unless the driver and the strategy allow parallel
    rollouts, then the driver's ``default_workers`` (``"cores"``: one per core)."""
    if not getattr(driver_cls, "parallel_rollouts", False) or not getattr(strategy_cls, "parallel_rollouts", True):
        return 1
    n = getattr(driver_cls, "default_workers", 1)
    return cores() if n == "cores" else int(n)


def check_parallel(driver_name: str, driver_cls, strategy_name: str, strategy_cls, workers: int) -> None:
    """A ConfigError if ``workers`` > 1 for a driver of one robot or a strategy of one person."""
    if workers <= 1:
        return
    if not getattr(driver_cls, "parallel_rollouts", False):
        raise ConfigError(f"driver {driver_name!r} drives one robot: its rollouts run one after the other "
                          f"(--workers 1, not {workers})")
    if not getattr(strategy_cls, "parallel_rollouts", True):
        raise ConfigError(f"strategy {strategy_name!r} cannot run rollouts in parallel (--workers 1, not {workers})")


__all__ = ["RAY_MISSING", "Engine", "Ordered", "WorkerLost", "check_parallel", "cores", "default_workers",
           "rollout_task"]
