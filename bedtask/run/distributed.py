"""A run's rollouts on an :class:`~bedtask.run.parallel.Engine`: each rollout a Ray task (:func:`rollout_task`)
that a worker runs with the driver, strategy and tree it built at its first rollout of the run
(:class:`WorkerRun`), and the run's side (:func:`run_on_engine`), which records every finished rollout itself, in
rollout order, so that ``results.jsonl`` holds the same bytes whatever the number of workers and whatever order
they finish in."""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass, replace
from pathlib import Path

import py_trees

from ..fileio import OutputError
from ..media import ImageSink
from ..pickpoints import make_strategy
from ..trees import RunSpec, TaskFile
from .options import build_driver, tick_periods
from .parallel import Engine, worker_state
from .progress import Progress
from .rollouts import Interrupt, Rollouts, RunContext, close_strategy


@dataclass(frozen=True)
class RolloutJob:
    """What every rollout task of one run shares (sent to Ray once): the run's id (a worker keeps one run's
    driver, strategy and tree), its task file and options, and the working folder its paths are relative to."""

    run: str
    task: TaskFile
    spec: RunSpec
    cwd: str


def run_on_engine(engine: Engine, run: Rollouts) -> None:
    """The rollouts of ``run`` not done yet, as tasks on ``engine``; each finished one recorded in order.  Ctrl-C
    cancels the rest and keeps every finished one."""
    spec = replace(run.spec, out=str(Path(run.spec.out).resolve()))
    todo = (r for r in range(spec.rollouts) if r not in run.done)  # read as the window moves on
    left = spec.rollouts - sum(1 for r in run.done if 0 <= r < spec.rollouts)
    job = RolloutJob(uuid.uuid4().hex, run.ctx.task, spec, os.getcwd())
    tasks = engine.ordered(rollout_task, job, todo)
    run.progress.message(f"{left} rollout(s) on {engine.describe()}")
    show = _Show(run.progress, spec.rollouts, len(run.done), time.perf_counter())
    show(0, left)
    output_failed = False
    try:
        with Interrupt() as stop:
            for _r, (row, timing, ticks) in tasks.results(lambda: stop.requested):
                run.keep(row, timing, ticks)
                show(run.kept, left - run.kept)
                if run.fault is not None:  # the robot faulted: that row is written, the run stops
                    break
            if stop.requested:
                run.interrupted = True
    except KeyboardInterrupt:
        run.interrupted = True
    except OutputError as exc:
        output_failed = True
        kept = len(run.prior.records) + run.kept
        raise OutputError(f"{exc}; the run stopped, {kept} finished rollout(s) kept in {run.files.results} "
                          "(continue with --resume)") from None
    finally:
        tasks.cancel()
        if not output_failed and run.fault is None:  # finished after a gap (Ctrl-C, a failed rollout): kept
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
        self.progress.update(None, self.total, None, None,
                             f"{running} rollout(s) to go", eta, done=self.before + done)


def rollout_task(job: RolloutJob, r: int) -> tuple[dict, dict, list[dict]]:
    """A worker's task: rollout ``r`` of the run ``job`` describes -> its row, timing row and tick-log lines.  The
    driver, strategy and tree are built at the worker's first rollout of the run, then kept."""
    def build():
        if job.cwd and os.path.isdir(job.cwd):
            os.chdir(job.cwd)
        return WorkerRun(job.task, job.spec)

    row, timing, ticks = worker_state(job.run, build).rollout(r)
    timing["worker"] = worker_id()
    return row, timing, ticks


def worker_id() -> dict:
    """Which worker ran a task: its Ray node (the first 12 hex digits of its id) and process."""
    import ray

    return {"node": ray.get_runtime_context().get_node_id()[:12], "pid": os.getpid()}


class WorkerRun:
    """One run's driver, strategy and tree in a worker process, and its rollouts (lines kept in memory)."""

    def __init__(self, task: TaskFile, spec: RunSpec) -> None:
        driver = build_driver(spec)
        strategy = make_strategy(spec.strategy, spec.strategies.get(spec.strategy, {}), bed=driver.bed,
                                 robot_reach=driver.reach_beyond_centre)
        tree = py_trees.trees.BehaviourTree(task.build())
        images = ImageSink(Path(spec.out) / "images") if spec.images else None
        tree.setup(driver=driver, strategy=strategy, images=images)
        self.driver, self.strategy, self.tree = driver, strategy, tree
        self.run = Rollouts(RunContext(task, spec, driver, strategy, None, tree, tick_periods(spec, driver, strategy),
                                       images, Progress(quiet=True)))

    def rollout(self, r: int) -> tuple[dict, dict, list[dict]]:
        """Rollout ``r``: its row, timing row and tick-log lines."""
        self.run.rollout(r)
        self.run.results.take()
        self.run.timings.take()
        return self.run.records.pop(), self.run.timing.pop(), self.run.ticks_out.take()

    def close(self) -> None:
        self.tree.shutdown()
        close_strategy(self.strategy)
        self.driver.close()
