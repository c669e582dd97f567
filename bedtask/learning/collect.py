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

One worker process per robot runs the simulation; the parent process owns
the manifest, writes each row after the worker has renamed the sample's
images into place, and shows the rate and ETA.  Collection is resumable:
run the same command again and it continues where it stopped — rollouts are
deterministic in their seed, so a rollout cut short is replayed and only its
missing samples are written.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import ConfigError, DriverError, DriverFault, GraspMissed, GraspSlipped
from ..fileio import write_json
from ..types import Side
from .dataset import (
    META,
    Dataset,
    DatasetLock,
    ManifestWriter,
    Sample,
    make_row,
    read_meta,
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
            f = sup.uniform(*cfg.fraction)
            goal = corner + f * (target - corner)
            goal[:2] += sup.normal(0.0, cfg.scatter, 2)
            goal[2] = target[2]
            try:
                lo, hi = driver.workspace().bounds()
                goal = np.clip(goal, lo + 1e-3, hi - 1e-3)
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


class _ParentGone(Exception):
    pass


def _worker(robot: str, cfg_dict: dict, root: str, have: dict, out_q, parent: int) -> None:
    """Worker process: collect ``robot``'s samples until it has ``per_robot``; rows go to ``out_q``.
    Stops by itself when the parent process ``parent`` is gone (killed), before writing more."""
    os.environ.setdefault("MUJOCO_GL", "egl")

    def check_parent():
        if os.getppid() != parent:
            raise _ParentGone

    try:
        cfg = CollectConfig(**{**cfg_dict, "robots": tuple(cfg_dict["robots"]),
                               "fraction": tuple(cfg_dict["fraction"])})
        driver = _make_robot(robot, cfg.blanket)
        done_ids: set[str] = set(have["ids"])
        count = len(done_ids)
        complete = set(have["complete"])
        seed = cfg.seed
        while count < cfg.per_robot:
            rid = rollout_id(robot, seed)
            if rid not in complete:
                skip = {s for s in done_ids if s.startswith(rid + "_")}

                def emit(row):
                    check_parent()
                    out_q.put(("row", robot, row))

                check_parent()
                count += run_rollout(driver, robot, seed, cfg, skip, Path(root), emit, limit=cfg.per_robot - count)
            seed += 1
        out_q.put(("done", robot, None))
    except _ParentGone:
        return
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which stops cleanly
        out_q.put(("error", robot, f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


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
            command: str | None = None) -> dict:
    """Collect (or continue collecting) the dataset at ``root``; returns a summary dict.

    The folder is locked for the whole collection (another collector or a relabel of it is refused, one
    line naming its pid); ``meta.json`` is replaced atomically, and only when it changes."""
    cfg.validate()
    from ..registry import DRIVERS

    for robot in cfg.robots:  # a simulator that is not installed is one line here, not a worker's traceback
        DRIVERS.get(ROBOT_DRIVERS[robot])
    stream = stream or sys.stderr
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    with DatasetLock(root):
        return _collect(root, cfg, quiet, stream, command)


def _collect(root: Path, cfg: CollectConfig, quiet: bool, stream: TextIO, command: str | None) -> dict:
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
        prog = _progress(stream, cfg.per_robot * len(cfg.robots), start, quiet)
        todo = [r for r in cfg.robots if counts[r] < cfg.per_robot]
        t0 = time.perf_counter()
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        me = os.getpid()
        procs = {r: ctx.Process(target=_worker, args=(r, cfg.to_dict(), str(root), have[r], q, me), daemon=True)
                 for r in todo}
        for p in procs.values():
            p.start()
        running = set(todo)
        error = None
        def handle(kind, robot, payload):
            nonlocal error
            if kind == "row":
                if counts[robot] < cfg.per_robot:
                    writer.append(payload)
                    counts[robot] += 1
                _show(prog, counts)
            elif kind == "done":
                running.discard(robot)
            else:
                error = f"the {robot} worker failed: {payload}"
                running.discard(robot)

        try:
            while running:
                try:
                    handle(*q.get(timeout=1.0))
                except queue.Empty:
                    dead = [r for r in running if not procs[r].is_alive()]
                    if dead:  # what a worker sent before it ended may still be in the queue
                        try:
                            while True:
                                handle(*q.get(timeout=0.5))
                        except queue.Empty:
                            pass
                    for r in dead:
                        if r in running:
                            error = error or f"the {r} worker died (exit code {procs[r].exitcode})"
                            running.discard(r)
                    _show(prog, counts)
        finally:
            for p in procs.values():
                if p.is_alive():
                    p.terminate()
                p.join(timeout=5)
            _show(prog, counts)
            prog.close()
    wall = time.perf_counter() - t0
    if error:
        raise RuntimeError(error)
    made = sum(counts.values()) - start
    return {"samples": sum(counts.values()), "new": made, "per_robot": counts, "wall_s": wall,
            "rate": made / wall if wall > 0 else 0.0}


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
