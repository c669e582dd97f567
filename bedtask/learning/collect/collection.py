"""``bedtask collect`` on the simulated robots: :func:`collect` takes the rollouts' rows in a fixed order and
appends those each robot still needs to the dataset's manifest, resumably.  See
:mod:`bedtask.learning.collect`."""

from __future__ import annotations

import contextlib
import sys
import time
from collections import deque
from pathlib import Path
from typing import TextIO

from ...errors import BedtaskError, ConfigError
from ...fileio import write_json
from ..dataset import MANIFEST, META, Dataset, read_meta
from ..dataset_writer import DatasetLock, ManifestWriter
from ..labels import LABELLER
from .protocol import ROBOT_DRIVERS, CollectConfig, rollout_id
from .workers import Episode, LocalRunner, RayRunner


def _existing(ds: Dataset | None, cfg: CollectConfig) -> dict[str, dict]:
    """Per robot: the sample ids already in the manifest and the rollouts that are complete."""
    out = {r: {"ids": [], "complete": []} for r in cfg.robots}
    if ds is None:
        return out
    by_rollout: dict[str, list[int]] = {}
    for s in ds:
        if s.robot in out:
            out[s.robot]["ids"].append(s.id)
            by_rollout.setdefault(s.rollout, []).append(s.pull)
    for rid, pulls in by_rollout.items():
        robot = rid.rsplit("-", 1)[0]
        # a rollout is complete if it has its last frame, or a later rollout of the robot started
        if max(pulls) >= cfg.pulls:
            out[robot]["complete"].append(rid)
    for d in out.values():
        rids = sorted({i.rsplit("_p", 1)[0] for i in d["ids"]}, key=lambda r: int(r.rsplit("-", 1)[1]))
        d["complete"] = sorted(set(d["complete"]) | set(rids[:-1]))  # all but the newest are finished
    return out


def _progress(stream: TextIO, total: int, start: int, quiet: bool):
    """A :class:`tqdm.tqdm` bar over the frames of all workers (``start``: those already collected, not counted
    in the rate and ETA) on ``stream``; nothing at all when ``quiet``."""
    from tqdm import tqdm

    tty = hasattr(stream, "isatty") and stream.isatty()
    return tqdm(total=total, initial=start, desc="collect", unit="frame", file=stream, disable=quiet,
                mininterval=0.5 if tty else 30.0, dynamic_ncols=True)


def _show(bar, counts: dict[str, int]) -> None:
    """Move ``bar`` to the frames collected so far, with the count of each robot."""
    bar.set_postfix_str(", ".join(f"{r} {n}" for r, n in counts.items()), refresh=False)
    bar.update(sum(counts.values()) - bar.n)


def collect(root: str | Path, cfg: CollectConfig, quiet: bool = False, stream: TextIO | None = None,
            command: str | None = None, engine=None) -> dict:
    """Collect (or continue collecting) the dataset at ``root``; returns a summary dict.

    ``engine`` (a :class:`~bedtask.run.parallel.Engine`, see :func:`collect_engine`) runs the rollouts as Ray
    tasks; without one they run in this process.  Either way the dataset is the same.  The folder is
    locked for the whole collection (another collector or a relabel of it is refused, one line naming its
    pid); ``meta.json`` is replaced atomically, and only when it changes.  A worker that died more often
    than Ray retries is a :class:`~bedtask.run.parallel.WorkerLost` (one line)."""
    cfg.validate()
    from ...registry import DRIVERS

    for robot in cfg.robots:  # a simulator that is not installed is one line here, not a worker's traceback
        DRIVERS.get(ROBOT_DRIVERS[robot])
    stream = stream or sys.stderr
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    with DatasetLock(root):
        return _collect(root, cfg, quiet, stream, command, engine)


def _collect(root: Path, cfg: CollectConfig, quiet: bool, stream: TextIO, command: str | None, engine) -> dict:
    meta_path = root / META
    old = read_meta(root)
    if old:
        oc = old.get("config", {})
        for key in ("pulls", "fraction", "scatter", "seed", "blanket", "threshold"):
            if key in oc and oc[key] != cfg.to_dict()[key]:
                raise ConfigError(f"{root} was collected with {key}={oc[key]!r}, not {cfg.to_dict()[key]!r}: "
                                  "continue it with the same settings, or collect into a new folder")
    with ManifestWriter(root) as writer:
        ds = Dataset.open(root)
        have = _existing(ds, cfg)
        counts = {r: len(have[r]["ids"]) for r in cfg.robots}
        meta = {"config": cfg.to_dict(), "command": command or "", "format": "bedtask-dataset/1",
                "labeller": dict(LABELLER)}
        if old:
            if old.get("labeller") != meta["labeller"]:
                was = old.get("labeller", "an earlier labeller, not recorded")
                stream.write(f"note: {root} was labelled by another labeller ({was}); new frames get "
                             f"{meta['labeller']}: run `bedtask relabel {root}` afterwards\n")
            if old.get("relabelled"):
                meta["relabelled"] = old["relabelled"]
        write_json(meta_path, meta)
        start = sum(counts.values())
        todo = [r for r in cfg.robots if counts[r] < cfg.per_robot]
        if todo and engine is not None and not quiet:
            stream.write(f"collect: rollouts on {engine.describe()}\n")
        prog = _progress(stream, cfg.per_robot * len(cfg.robots), start, quiet)
        t0 = time.perf_counter()
        runner = RayRunner(engine, cfg, root) if engine is not None and todo else LocalRunner(cfg, root)
        try:
            _run_rollouts(runner, cfg, root, have, counts, todo, writer, lambda: _show(prog, counts))
        finally:
            runner.close()
            _show(prog, counts)
            prog.close()
    wall = time.perf_counter() - t0
    made = sum(counts.values()) - start
    return {"samples": sum(counts.values()), "new": made, "per_robot": counts, "wall_s": wall,
            "rate": made / wall if wall > 0 else 0.0}


class _Queues:
    """Each robot's rollouts submitted to ``runner`` and not yet taken, ``(episode, handle)`` in seed order: the
    robots' next seeds (those complete in the manifest left out) and the ids already collected, which a
    rollout cut short by an earlier collection does not write again."""

    def __init__(self, runner, cfg: CollectConfig, have: dict, counts: dict[str, int], todo: list[str]) -> None:
        self.runner, self.cfg, self.counts = runner, cfg, counts
        self.queued: dict[str, deque] = {r: deque() for r in todo}
        self.next_seed = {r: cfg.seed for r in todo}
        self.complete = {r: set(have[r]["complete"]) for r in todo}
        self.done_ids = {r: set(have[r]["ids"]) for r in todo}

    def submit(self, robot: str) -> None:
        """Submit ``robot``'s next rollout, limited to the samples it still needs."""
        seed = self.next_seed[robot]
        while rollout_id(robot, seed) in self.complete[robot]:
            seed += 1
        self.next_seed[robot] = seed + 1
        prefix = rollout_id(robot, seed) + "_"
        ep = Episode(robot, seed, self.cfg.per_robot - self.counts[robot],
                     tuple(sorted(s for s in self.done_ids[robot] if s.startswith(prefix))))
        self.queued[robot].append((ep, self.runner.submit(ep)))

    def fill(self, active: list[str]) -> None:
        """Submit, round-robin over the ``active`` robots (so the workers take their rollouts in turn), up to
        ``runner.ahead`` rollouts per robot, never more than could still be needed (each gives at most
        ``pulls + 1`` samples)."""
        most, more = self.cfg.pulls + 1, True
        while more:
            more = False
            for r in active:
                q = self.queued[r]
                if len(q) < self.runner.ahead and len(q) * most < self.cfg.per_robot - self.counts[r]:
                    self.submit(r)
                    more = True

    def cancel_all(self) -> None:
        """Cancel every rollout still queued (none are when every robot is done; after an error, the rest)."""
        for q in self.queued.values():
            for _ep, handle in q:
                self.runner.cancel(handle)


def _run_rollouts(runner, cfg: CollectConfig, root: Path, have: dict, counts: dict[str, int], todo: list[str],
                  writer: ManifestWriter, shown) -> None:
    """Collect until every robot of ``todo`` has ``per_robot`` samples: each robot's rollouts in seed order
    (those complete in the manifest left out), taken round-robin over the robots still short, each taken
    rollout's rows appended while its robot needs them.  ``runner`` (:class:`~.workers.LocalRunner` or
    :class:`~.workers.RayRunner`) runs them; up to ``runner.ahead`` per robot are submitted ahead, but never
    more than could still be needed.  The order of the rows depends on the rollouts' results only, not on the
    runner."""
    queues = _Queues(runner, cfg, have, counts, todo)
    active = list(todo)
    try:
        while active:
            for robot in list(active):
                if not queues.queued[robot]:
                    queues.submit(robot)
                queues.fill(active)
                ep, handle = queues.queued[robot][0]  # left queued while it is waited for: a Ctrl-C cancels it too
                rows = _take(runner, ep, handle, root, counts)
                queues.queued[robot].popleft()
                need = cfg.per_robot - counts[robot]
                for row in rows[:need]:
                    writer.append(row)
                    counts[robot] += 1
                _remove_images(root, rows[need:])
                shown()
                if counts[robot] >= cfg.per_robot:
                    active.remove(robot)
    finally:
        queues.cancel_all()


def _take(runner, ep: Episode, handle, root: Path, counts: dict[str, int]) -> list[dict]:
    """The rows of the rollout ``ep`` (submitted as ``handle``), once it is done; a worker lost more often than
    Ray retries, or a failure that is not a :class:`~bedtask.errors.BedtaskError`, as one line."""
    from ...run.parallel import WorkerLost

    try:
        return runner.take(handle)
    except WorkerLost:
        raise WorkerLost(f"the worker running {ep} died {1 + runner.retries} time(s); "
                         f"{root / MANIFEST} holds {sum(counts.values())} whole samples: "
                         "run the same command again to continue") from None
    except BedtaskError:
        raise
    except Exception as exc:  # noqa: BLE001 - a bug or a simulator failure: one line, the cause kept
        raise RuntimeError(f"{ep} failed: {type(exc).__name__}: {exc}") from exc


def _remove_images(root: Path, rows: list[dict]) -> None:
    """Remove the images of rows not kept (the last rollout of a robot, past the samples it needed)."""
    for row in rows:
        for key in ("rgb", "depth"):
            with contextlib.suppress(FileNotFoundError):
                (root / row[key]).unlink()
