"""``bedtask collect``: the paper's data-collection protocol on the simulated HSR and Fetch.

For each rollout (seed ``S``, rollout id ``ROBOT-SSSSS``):

1. the robot is put at a long side (chosen from the seed) and the blanket is
   tossed, re-tossed until the nearest free corner is visible and within
   reach (the simulated driver's ``reset``, the authors' rule);
2. the head RGB-D frame is recorded (pull 0);
3. a scripted supervisor makes ``pulls`` short pulls: it grasps the true
   nearest free corner and pulls it a random fraction (``fraction``) of the
   way to just past the foot corner of its side, with a little sideways
   scatter; after each pull the head frame is recorded again.  A missed or
   slipped grasp is still followed by a frame (the blanket may have moved);
   an unreachable corner ends the rollout.

Each frame is labelled from its **RGB** image by the red mark
(:func:`bedtask.learning.labels.label_from_rgb`); the simulator's true
nearest corner is stored beside the label to measure the labeller, and the
near side's true coverage gives the success network's label.  Samples go to
a :mod:`bedtask.learning.dataset` folder, append-only.

Each rollout (one robot, one seed) is a task (:func:`collect_task`) on the project's Ray engine
(:class:`bedtask.run.parallel.Engine`: ``--workers N`` local worker processes, or a cluster with
``--ray-address``), or, with one worker, in this process.  A worker builds each robot's simulated driver at
its first rollout of the collection and keeps it; a task runs the rollout, writes its samples' images into
the dataset folder (durably, each renamed into place: the folder is all the nodes share) and returns the
rows.  The parent process alone owns the manifest: it takes the rollouts' rows in a fixed order, robot by
robot and each robot's seeds in order (round-robin over the robots still short of ``per_robot``, whatever
order the tasks finish in), appends those a robot still needs and shows the rate and ETA.  So the dataset
-- rows, their order and the image bytes -- is the same with any number of workers.  Tasks are submitted
a bounded window ahead (at most twice the workers per robot, and never more rollouts than could still be
needed: each gives at most ``pulls + 1`` samples), so every rollout started is one its robot needs; the
last one may make more samples than its robot still needs: their rows are dropped and their images
removed.  A worker that dies takes only its rollout with it: Ray runs it again (it writes the same
images again, byte for byte), and when the retries run out the collection stops with one line, the
manifest holding only whole samples.

Collection is resumable: run the same command again and it continues where it stopped -- rollouts are
deterministic in their seed, so a rollout cut short is replayed and only its missing samples are written.
A collection stopped or killed half-way can leave images without a row (a rollout being run): they are
harmless (:meth:`~bedtask.learning.dataset.Dataset.open` reads only the manifest's samples) and rewritten
with the same bytes when the collection continues.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import sys
import time
import uuid
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import BedtaskError, ConfigError, DriverError, DriverFault, GraspMissed, GraspSlipped
from ..fileio import write_json
from ..types import Side
from .dataset import MANIFEST, META, Dataset, Sample, read_meta
from .dataset_writer import (
    DatasetLock,
    ManifestWriter,
    make_row,
    rewrite_manifest,
    sample_id,
    with_label,
    write_images,
)
from .labels import LABELLER, label_from_rgb

#: Simulated robots collection knows, by the name used in sample rows.
ROBOT_DRIVERS = {"hsr": "sim-hsr", "fetch": "sim-fetch"}


@dataclass
class CollectConfig:
    """What to collect.  ``per_robot`` samples for each of ``robots``; ``pulls`` short pulls per
    rollout (so ``pulls + 1`` frames); pull fractions uniform in ``fraction``; rollout seeds
    ``seed, seed + 1, ...`` (the same seeds for every robot); ``threshold`` makes the success label."""

    robots: tuple[str, ...] = ("hsr", "fetch")
    per_robot: int = 1000
    pulls: int = 5
    fraction: tuple[float, float] = (0.3, 1.0)
    scatter: float = 0.03
    seed: int = 0
    blanket: str = "white"
    threshold: float = 0.9
    extra: dict = field(default_factory=dict)

    def validate(self) -> None:
        for r in self.robots:
            if r not in ROBOT_DRIVERS:
                raise ConfigError(f"unknown robot {r!r} for collection; expected one of: {', '.join(ROBOT_DRIVERS)}")
        if len(set(self.robots)) != len(self.robots) or not self.robots:
            raise ConfigError("robots must be a non-empty list without repeats")
        if self.per_robot < 1:
            raise ConfigError(f"per_robot must be at least 1, got {self.per_robot}")
        if self.pulls < 0:
            raise ConfigError(f"pulls must be >= 0, got {self.pulls}")
        lo, hi = self.fraction
        if not 0.0 < lo <= hi <= 1.5:
            raise ConfigError(f"fraction must be 0 < low <= high <= 1.5, got {self.fraction}")
        if not 0.0 <= self.threshold <= 1.0:
            raise ConfigError(f"threshold must be in [0, 1], got {self.threshold}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["robots"], d["fraction"] = list(self.robots), list(self.fraction)
        return d


def rollout_id(robot: str, seed: int) -> str:
    return f"{robot}-{int(seed):05d}"


def rollout_side(seed: int) -> Side:
    """The side the robot starts at in rollout ``seed`` (half the rollouts each)."""
    return Side.BOTTOM if np.random.default_rng([int(seed), 40503]).random() < 0.5 else Side.TOP


def _make_robot(robot: str, blanket: str):
    from ..registry import DRIVERS

    return DRIVERS.create(ROBOT_DRIVERS[robot], blanket=blanket)


def short_pull_goal(corner, target, rng: np.random.Generator, cfg: CollectConfig, workspace) -> np.ndarray:
    """Where the supervisor's short pull of ``corner`` ends: a random fraction (``cfg.fraction``, drawn from
    ``rng``) of the way to ``target`` (the ideal pull's), scattered sideways by ``cfg.scatter`` (m), at the
    target's height, inside ``workspace`` (a :class:`~bedtask.geometry.Workspace`).  Simulated collection's
    supervisor and ``bedtask ros-sim``'s operator pulls both draw their pulls with it."""
    corner, target = np.asarray(corner, float), np.asarray(target, float)
    f = rng.uniform(*cfg.fraction)
    goal = corner + f * (target - corner)
    goal[:2] += rng.normal(0.0, cfg.scatter, 2)
    goal[2] = target[2]
    lo, hi = workspace.bounds()
    return np.clip(goal, lo + 1e-3, hi - 1e-3)


def run_rollout(driver, robot: str, seed: int, cfg: CollectConfig, skip: set[str], root: Path, emit,
                limit: int | None = None) -> int:
    """One rollout of the protocol on ``driver``; ``emit(row)`` for every new sample (images already
    written under ``root``); samples whose id is in ``skip`` are not written again, and the rollout
    stops after ``limit`` new samples (the last one a robot needs).  Returns the number of new samples."""
    from ..manipulator import wait

    side = rollout_side(seed)
    rid = rollout_id(robot, seed)
    try:
        driver.reset(seed=seed, side=side)
    except DriverFault:
        return 0  # no acceptable toss for this seed (the corner stayed hidden): the seed gives no frames
    sup = np.random.default_rng([int(seed), 1000003])
    new = 0
    for pull in range(cfg.pulls + 1):
        if limit is not None and new >= limit:
            break
        if pull > 0:
            corner, target = driver.ideal_pull()
            try:
                goal = short_pull_goal(corner, target, sup, cfg, driver.workspace())
                wait(driver.start_grasp_pull(corner, goal))
            except (GraspMissed, GraspSlipped):
                pass  # the frame after a failed grasp is still a frame
            except DriverError:
                break  # the corner went out of reach: this rollout is over
        sid = sample_id(rid, pull)
        obs = driver.observe()  # also for a skipped sample: the sensor noise follows the observation count
        if sid in skip:
            continue
        truth = obs.info["truth"]
        k = truth["nearest"]
        label = label_from_rgb(obs, side, driver.bed, reach_beyond_centre=driver.reach_beyond_centre)
        row = make_row(robot=robot, blanket=cfg.blanket, seed=seed, rollout=rid, pull=pull, obs=obs, label=label,
                       truth_uv=truth["uv"][k], truth_visible=truth["visible"][k],
                       side_coverage=truth["side_coverage"], coverage=truth["coverage"], threshold=cfg.threshold)
        write_images(root, row, obs.rgb, obs.depth)
        emit(row)
        new += 1
    return new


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


#: The worker's robots, by collection (only the latest collection's are kept).


def collect_task(shared: dict, ep: Episode) -> list[dict]:
    """A Ray worker's task: run ``ep`` for the collection ``shared`` describes (``key``, ``cfg``, ``root``, and
    ``make``, the parent's robot factory), writing its images; returns the rows.  The worker keeps the
    collection's robots for its next rollouts."""
    from ..run.parallel import worker_state

    return worker_state(shared["key"], lambda: _Robots(shared["cfg"], shared["root"], shared["make"])).rollout(ep)


class _Here:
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


class _OnRay:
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
    from ..run.parallel import Engine, cores, local_workers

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
    from ..registry import DRIVERS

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
        runner = _OnRay(engine, cfg, root) if engine is not None and todo else _Here(cfg, root)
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


def _run_rollouts(runner, cfg: CollectConfig, root: Path, have: dict, counts: dict[str, int], todo: list[str],
                  writer: ManifestWriter, shown) -> None:
    """Collect until every robot of ``todo`` has ``per_robot`` samples: each robot's rollouts in seed order
    (those complete in the manifest left out), taken round-robin over the robots still short, each taken
    rollout's rows appended while its robot needs them.  ``runner`` (:class:`_Here` or :class:`_OnRay`)
    runs them; up to ``runner.ahead`` per robot are submitted ahead, but never more than could still be
    needed.  The order of the rows depends on the rollouts' results only, not on the runner."""
    from ..run.parallel import WorkerLost

    per_robot, most = cfg.per_robot, cfg.pulls + 1
    queued: dict[str, deque] = {r: deque() for r in todo}
    next_seed = {r: cfg.seed for r in todo}
    complete = {r: set(have[r]["complete"]) for r in todo}
    done_ids = {r: set(have[r]["ids"]) for r in todo}

    def submit(robot: str) -> None:
        seed = next_seed[robot]
        while rollout_id(robot, seed) in complete[robot]:
            seed += 1
        next_seed[robot] = seed + 1
        prefix = rollout_id(robot, seed) + "_"
        ep = Episode(robot, seed, per_robot - counts[robot], tuple(sorted(s for s in done_ids[robot]
                                                                          if s.startswith(prefix))))
        queued[robot].append((ep, runner.submit(ep)))

    def fill(active: list[str]) -> None:  # round-robin, so the workers take the robots' rollouts in turn
        more = True
        while more:
            more = False
            for r in active:
                if len(queued[r]) < runner.ahead and len(queued[r]) * most < per_robot - counts[r]:
                    submit(r)
                    more = True

    active = list(todo)
    try:
        while active:
            for robot in list(active):
                if not queued[robot]:
                    submit(robot)
                fill(active)
                ep, handle = queued[robot][0]  # left queued while it is waited for: a Ctrl-C cancels it too
                try:
                    rows = runner.take(handle)
                    queued[robot].popleft()
                except WorkerLost:
                    raise WorkerLost(f"the worker running {ep} died {1 + runner.retries} time(s); "
                                     f"{root / MANIFEST} holds {sum(counts.values())} whole samples: "
                                     "run the same command again to continue") from None
                except BedtaskError:
                    raise
                except Exception as exc:  # noqa: BLE001 - a bug or a simulator failure: one line, the cause kept
                    raise RuntimeError(f"{ep} failed: {type(exc).__name__}: {exc}") from exc
                need = per_robot - counts[robot]
                for row in rows[:need]:
                    writer.append(row)
                    counts[robot] += 1
                _remove_images(root, rows[need:])
                shown()
                if counts[robot] >= per_robot:
                    active.remove(robot)
    finally:
        for q in queued.values():  # none are left when every robot is done; after an error, the rest stop
            for _ep, handle in q:
                runner.cancel(handle)


def _remove_images(root: Path, rows: list[dict]) -> None:
    """Remove the images of rows not kept (the last rollout of a robot, past the samples it needed)."""
    for row in rows:
        for key in ("rgb", "depth"):
            with contextlib.suppress(FileNotFoundError):
                (root / row[key]).unlink()


def label_report(ds: Dataset) -> dict:
    """The labeller's own error against the simulator's truth, per robot and overall."""
    out = {}
    for robot in sorted({s.robot for s in ds}) + ["all"]:
        ss = [s for s in ds if robot == "all" or s.robot == robot]
        vis = [s for s in ss if s.row["true_visible"] == "1"]
        found = [s for s in ss if s.label is not None]
        errs = np.array([float(s.row["label_error_px"]) for s in found if s.row["label_error_px"]])
        out[robot] = {
            "samples": len(ss), "labelled": len(found), "corner_visible": len(vis),
            "missed_visible": sum(1 for s in vis if s.label is None),
            "error_px_mean": float(errs.mean()) if errs.size else None,
            "error_px_std": float(errs.std()) if errs.size else None,
            "error_px_median": float(np.median(errs)) if errs.size else None,
            "error_px_p95": float(np.percentile(errs, 95)) if errs.size else None,
            "over_20px": int((errs > 20).sum()),
            "covered": sum(1 for s in ss if s.covered),
        }
    return out


def robot_reach(robot: str) -> float:
    """How far past the bed's centre line the simulated ``robot`` reaches (m): the labeller's half
    (the ``reach_beyond_centre`` its driver class declares, found through the driver registry)."""
    from ..registry import DRIVERS

    if robot not in ROBOT_DRIVERS:
        raise ConfigError(f"unknown robot {robot!r} in the dataset; expected one of: {', '.join(ROBOT_DRIVERS)}")
    return DRIVERS.get(ROBOT_DRIVERS[robot]).reach_beyond_centre


def _label_moved(a: dict, b: dict, tol_px: float = 0.5) -> bool:
    """Whether two manifest rows' labels differ: found in one only, or more than ``tol_px`` apart."""
    if a["label_found"] != b["label_found"]:
        return True
    if a["label_found"] != "1":
        return False
    du = float(a["label_u"]) - float(b["label_u"])
    dv = float(a["label_v"]) - float(b["label_v"])
    return float(np.hypot(du, dv)) > tol_px


def relabel(root: str | Path, dry_run: bool = False, stream: TextIO | None = None) -> dict:
    """Label every frame of the dataset at ``root`` again, from its RGB and depth images, with the current
    labeller (:data:`~bedtask.learning.labels.LABELLER`), e.g. after the labeller changed.

    The truth columns, images and every other column are kept.  The manifest is
    rewritten whole: the old one is first copied to ``manifest-before-relabel-TIME.csv``
    beside it, the new one written to a temporary file and renamed into place,
    so a kill at any moment leaves one complete manifest.  ``meta.json`` records
    the run and ``labels.json`` is recomputed.  Do not run it while ``bedtask
    collect`` writes to the same folder: the folder is locked while relabelling (a
    collector at work is refused, and refuses to start).  ``dry_run`` only counts.  Returns a
    summary: frames, labels changed, found / more than 20 px from the truth before and after.
    """
    root = Path(root)
    if dry_run:
        return _relabel(root, dry_run, stream or sys.stderr)
    Dataset.open(root)  # a folder that is no dataset is refused before a lock file is made in it
    with DatasetLock(root):
        return _relabel(root, dry_run, stream or sys.stderr)


def _relabel(root: Path, dry_run: bool, stream: TextIO) -> dict:
    ds = Dataset.open(root)
    t0 = time.perf_counter()
    rows, changed = [], 0
    for i, s in enumerate(ds):
        if s.camera_pose() is None:  # a recorded frame without tf near its stamp: nothing to place a mark with
            rows.append(s.row)
            continue
        label = label_from_rgb(s.observation(), s.side, reach_beyond_centre=robot_reach(s.robot))
        new = with_label(s.row, label)
        changed += _label_moved(s.row, new)
        rows.append(new)
        if (i + 1) % 500 == 0:
            el = time.perf_counter() - t0
            stream.write(f"relabel: {i + 1}/{len(ds)} frames, {changed} changed ({el:.0f} s, "
                         f"ETA {el / (i + 1) * (len(ds) - i - 1):.0f} s)\n")
            stream.flush()
    report = label_report(Dataset(root, [Sample(root, r) for r in rows], ds.meta))
    before = label_report(ds)["all"]
    summary = {"frames": len(ds), "changed": changed,
               "before": {"found": before["labelled"], "over_20px": before["over_20px"]},
               "after": {"found": report["all"]["labelled"], "over_20px": report["all"]["over_20px"]},
               "labeller": dict(LABELLER), "wall_s": round(time.perf_counter() - t0, 1)}
    if dry_run:
        return summary
    backup = rewrite_manifest(root, rows, "manifest-before-relabel")
    meta = read_meta(root)
    meta.setdefault("relabelled", []).append({"time": time.strftime("%Y%m%d-%H%M%S"),
                                             "labeller_before": meta.get("labeller"), "changed": changed,
                                             "backup": backup.name})
    meta["labeller"] = dict(LABELLER)
    write_json(root / META, meta)
    write_json(root / "labels.json", report)
    summary["backup"] = str(backup)
    return summary
