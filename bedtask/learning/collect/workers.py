"""The collection's rollouts as tasks: each a :class:`Episode`, run by a process's robots (each
built at its first rollout, then kept), in this process (:class:`LocalRunner`) or as Ray tasks
(:class:`RayRunner`, :func:`collect_task`) on the :class:`~bedtask.run.parallel.Engine` of
:func:`collect_engine`.  See :mod:`bedtask.learning.collect`."""

from __future__ import annotations

import contextlib
import importlib.util
import math
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from ..dataset import MANIFEST, Dataset
from .protocol import ROBOT_DRIVERS, CollectConfig, rollout_id, run_rollout


def _make_robot(robot: str, blanket: str):
    from ...registry import DRIVERS

    return DRIVERS.create(ROBOT_DRIVERS[robot], blanket=blanket)


@dataclass(frozen=True, repr=False)
class Episode:
    """One collection task: ``robot``'s rollout ``seed``, making at most ``limit`` new samples; ``skip``: the
    ids of its samples already in the manifest (a rollout cut short by an earlier collection)."""

    robot: str
    seed: int
    limit: int
    skip: tuple[str, ...] = ()

    @property
    def rollout(self) -> str:
        return rollout_id(self.robot, self.seed)

    def __repr__(self) -> str:
        return f"rollout {self.rollout}"


class _Robots:
    """One collection's simulated robots in a process: each built (``make(robot, blanket)``) at its first
    rollout, then kept."""

    def __init__(self, cfg: CollectConfig, root: str | Path, make=None) -> None:
        self.cfg, self.root, self.make = cfg, Path(root), make or _make_robot
        self.drivers: dict = {}

    def rollout(self, ep: Episode) -> list[dict]:
        """Run ``ep``; its new samples' rows, in order (their images are written)."""
        driver = self.drivers.get(ep.robot)
        if driver is None:
            driver = self.drivers[ep.robot] = self.make(ep.robot, self.cfg.blanket)
        rows: list[dict] = []
        try:
            run_rollout(driver, ep.robot, ep.seed, self.cfg, set(ep.skip), self.root, rows.append, limit=ep.limit)
        except BaseException:
            del self.drivers[ep.robot]  # cut short (an error, a cancel) mid-pull: the next rollout builds it again
            with contextlib.suppress(Exception):
                driver.close()
            raise
        return rows

    def close(self) -> None:
        for driver in self.drivers.values():
            with contextlib.suppress(Exception):
                driver.close()
        self.drivers.clear()


def collect_task(shared: dict, ep: Episode) -> list[dict]:
    """A Ray worker's task: run ``ep`` for the collection ``shared`` describes (``key``, ``cfg``, ``root``, and
    ``make``, the parent's robot factory), writing its images; returns the rows.  The worker keeps the
    collection's robots for its next rollouts."""
    from ...run.parallel import worker_state

    return worker_state(shared["key"], lambda: _Robots(shared["cfg"], shared["root"], shared["make"])).rollout(ep)


class LocalRunner:
    """Rollouts in this process, each run when its rows are taken (one worker: nothing runs ahead)."""

    ahead = 0
    retries = 0

    def __init__(self, cfg: CollectConfig, root: Path) -> None:
        self.robots = _Robots(cfg, root)

    def submit(self, ep: Episode) -> Episode:
        return ep

    def take(self, ep: Episode) -> list[dict]:
        return self.robots.rollout(ep)

    def cancel(self, handle) -> None:
        pass

    def close(self) -> None:
        self.robots.close()


class RayRunner:
    """Rollouts as tasks on ``engine``, each its own :class:`~bedtask.run.parallel.Ordered` (taken in the
    parent's order); up to twice the workers run ahead per robot."""

    def __init__(self, engine, cfg: CollectConfig, root: Path) -> None:
        self.engine = engine
        self.shared = {"key": uuid.uuid4().hex, "cfg": cfg, "root": str(root.resolve()), "make": _make_robot}
        self.job = engine.job(collect_task, self.shared)  # the function and the shared part sent once
        self.ahead = engine.ahead * engine.size
        self.retries = engine.max_retries

    def submit(self, ep: Episode):
        return self.job.ordered([ep], window=1)

    def take(self, handle) -> list[dict]:
        for _ep, rows in handle.results():
            return rows
        raise RuntimeError("a rollout task gave no result")  # not reached: results() stops only when done

    def cancel(self, handle) -> None:
        handle.cancel()

    def close(self) -> None:
        pass


def useful_workers(root: str | Path, cfg: CollectConfig) -> int:
    """The most rollouts of the collection at ``root`` that can usefully run at once: those that are
    certainly still needed (each gives at most ``pulls + 1`` samples), 0 when nothing is left to collect."""
    root = Path(root)
    have = {r: 0 for r in cfg.robots}
    if (root / MANIFEST).is_file():
        for s in Dataset.open(root):
            if s.robot in have:
                have[s.robot] += 1
    return sum(math.ceil(max(cfg.per_robot - n, 0) / (cfg.pulls + 1)) for n in have.values())


def collect_engine(root: str | Path, cfg: CollectConfig, workers: int | None = None, address: str | None = None,
                   stream: TextIO | None = None):
    """The :class:`~bedtask.run.parallel.Engine` ``bedtask collect`` runs on, or ``None`` (in this process):
    the Ray cluster at ``address``; else ``workers`` local workers (default: one per core, at most
    :func:`useful_workers`; without Ray installed, this process, with a note on ``stream``)."""
    from ...run.parallel import Engine, cores, local_workers

    cfg.validate()
    workers = local_workers(workers, lambda line: (stream or sys.stderr).write(line + "\n"))
    if address is not None:
        return Engine(address=address)
    if workers is None:
        workers = max(1, min(cores(), useful_workers(root, cfg)))
        if workers > 1 and importlib.util.find_spec("ray") is None:
            (stream or sys.stderr).write("note: Ray is not installed, so the rollouts run in this process "
                                         "(pip install 'bedtask[dist]' for one worker per core)\n")
            return None
    return Engine(workers=workers) if workers > 1 else None
