"""``bedtask import-bag``: recorded frames paired, decoded, placed and labelled into a dataset
(:func:`import_bags`).  See :mod:`bedtask.learning.bags`."""

from __future__ import annotations

import contextlib
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from ...errors import ConfigError
from ...fileio import write_json
from ...geometry import look_at
from ...types import BedGeometry, CameraIntrinsics, Observation, Pose, Side
from ..dataset import MANIFEST, META, Dataset, read_meta
from ..dataset_writer import DatasetLock, ManifestWriter, make_row, sample_id, write_images
from ..labels import LABELLER, Label, label_from_rgb
from .images import COLOUR_ENCODINGS, DEPTH_ENCODINGS, decode_image, image_encoding, intrinsics_from_info, stamp_of
from .tf import TfTree, frame_name

#: The head camera's topics of each robot: the registered colour image, the depth image registered to it and
#: the colour camera_info.  Mirrors ``camera_rgb``/``camera_depth``/``camera_info`` of ``HSR_INTERFACE`` and
#: ``FETCH_INTERFACE`` in drivers/ros/robots.py (bedtask/ does not import drivers/; tests/test_import_bag.py
#: checks that the two agree).
ROBOT_TOPICS = {
    "hsr": {"rgb": "/hsrb/head_rgbd_sensor/rgb/image_rect_color",
            "depth": "/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw",
            "info": "/hsrb/head_rgbd_sensor/rgb/camera_info"},
    "fetch": {"rgb": "/head_camera/rgb/image_raw",
              "depth": "/head_camera/depth_registered/image_raw",
              "info": "/head_camera/rgb/camera_info"},
}

#: The transform topics read for the camera's pose.
TF_TOPICS = ("/tf", "/tf_static")

#: The blanket column of imported frames.
BLANKET = "recorded"


@dataclass
class ImportConfig:
    """What to import: ``robot`` (its default topics), the topics (``None``: the robot's), the pairing
    tolerance ``max_dt`` (s), the side the robot stood at; the camera's pose from tf: the bed's pose
    ``bed_pose`` (x, y, yaw) in ``fixed_frame`` (``None``: ``map``, else ``odom``) and how far from an image's
    stamp a tf message may be (``tf_tolerance``, s); or ``camera`` (eye and look-at point in the bed frame)
    for every frame instead."""

    robot: str
    rgb_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    max_dt: float = 0.05
    side: str = "bottom"
    camera: tuple[float, ...] | None = None
    bed_pose: tuple[float, ...] | None = None
    fixed_frame: str | None = None
    tf_tolerance: float = 0.1

    def validate(self) -> None:
        if self.robot not in ROBOT_TOPICS:
            raise ConfigError(f"unknown robot {self.robot!r} for import-bag; expected one of: "
                              f"{', '.join(ROBOT_TOPICS)}")
        if not self.max_dt > 0:
            raise ConfigError(f"the pairing tolerance must be positive seconds, got {self.max_dt}")
        Side.parse(self.side)
        if self.camera is not None and (len(self.camera) != 6 or not np.all(np.isfinite(self.camera))):
            raise ConfigError(f"the camera pose takes six numbers EYE_X,EYE_Y,EYE_Z,AT_X,AT_Y,AT_Z, got "
                              f"{self.camera}")
        if self.bed_pose is not None and (len(self.bed_pose) != 3 or not np.all(np.isfinite(self.bed_pose))):
            raise ConfigError(f"the bed's pose takes three finite numbers X Y YAW (m, m, rad), got {self.bed_pose}")
        if not self.tf_tolerance > 0:
            raise ConfigError(f"the tf tolerance must be positive seconds, got {self.tf_tolerance}")

    @property
    def topics(self) -> dict[str, str]:
        d = ROBOT_TOPICS[self.robot]
        return {"rgb": self.rgb_topic or d["rgb"], "depth": self.depth_topic or d["depth"],
                "info": self.info_topic or d["info"]}

    def given_pose(self) -> Pose | None:
        """The head camera's pose in the bed frame given for every frame (``camera``), or ``None``: from tf."""
        if self.camera is None:
            return None
        try:
            return look_at(np.array(self.camera[:3], float), np.array(self.camera[3:], float))
        except ValueError as exc:
            raise ConfigError(f"the camera pose: {exc}") from None

    def bed_matrix(self) -> np.ndarray:
        """The bed frame in the fixed frame, 4x4 (``bed_pose``: the floor point under its centre, its yaw)."""
        x, y, yaw = (float(v) for v in self.bed_pose)
        m = np.eye(4)
        m[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        m[:2, 3] = (x, y)
        return m


def _rollout_name(robot: str, bag: Path) -> str:
    stem = bag.name[: -len(bag.suffix)] if bag.suffix in (".bag", ".mcap", ".db3") else bag.name
    return f"{robot}-" + (re.sub(r"[^A-Za-z0-9_.]+", "_", stem).strip("_.") or "bag")


def _open(bag: Path):
    """The :class:`rosbags.highlevel.AnyReader` of one bag, opened; one line for what is not a bag."""
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ConfigError("import-bag reads bags with rosbags, which is not installed: pip install "
                          "'bedtask[bags]'") from None

    if not bag.exists():
        raise ConfigError(f"{bag}: no such file or folder")
    reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"{bag}: not a ROS 1 bag, ROS 2 bag or MCAP file that can be read ({why})") from None
    return reader


def _read_bag(bag: Path, topics: dict[str, str], cfg: ImportConfig):
    """Pass 1 over ``bag``: the header stamps of its colour and depth images, the colour images' frame ids,
    its camera_info messages (decoded), in bag order, and how the camera's pose is found (:func:`_pose_source`,
    with the bag's :class:`TfTree` unless ``cfg`` gives the pose)."""
    reader = _open(bag)
    try:
        have = {c.topic for c in reader.connections}
        for role, topic in topics.items():
            if topic not in have:
                listed = ", ".join(sorted(have)) or "none"
                raise ConfigError(f"{bag}: no {role} topic {topic} in it (its topics: {listed}); name it with "
                                  f"--{role}-topic")
        stamps: dict[str, list[float]] = {"rgb": [], "depth": [], "rgb_frame": []}
        infos: list[tuple[float, CameraIntrinsics]] = []
        role_of = {t: r for r, t in topics.items()}
        tf = TfTree()
        if cfg.camera is None:
            role_of.update({t: t for t in TF_TOPICS})
        for con, _t, raw in reader.messages([c for c in reader.connections if c.topic in role_of]):
            role = role_of[con.topic]
            msg = reader.deserialize(raw, con.msgtype)
            if role in TF_TOPICS:
                tf.add(msg, static=role == "/tf_static")
            elif role == "info":
                infos.append((stamp_of(msg), intrinsics_from_info(msg)))
            else:
                image_encoding(msg, con.topic, COLOUR_ENCODINGS if role == "rgb" else DEPTH_ENCODINGS)
                stamps[role].append(stamp_of(msg))
                if role == "rgb":
                    stamps["rgb_frame"].append(frame_name(msg.header.frame_id))
        for role in ("rgb", "depth", "info"):
            if not (infos if role == "info" else stamps[role]):
                raise ConfigError(f"{bag}: no message on the {role} topic {topics[role]}")
        return stamps, infos, _pose_source(bag, tf, set(stamps["rgb_frame"]), cfg)
    finally:
        reader.close()


def _pose_source(bag: Path, tf: TfTree, cameras: set[str], cfg: ImportConfig) -> dict:
    """How the camera's pose of ``bag``'s frames is found: ``{"given": Pose}`` (``cfg.camera``), or ``{"tf":
    tree, "fixed": frame, "note": ...}``; one line for a bag whose frames cannot get a pose (no tf, no bed pose,
    no fixed frame, a camera frame not in the tree)."""
    given = cfg.given_pose()
    if given is not None:
        return {"given": given, "note": "the camera pose given (--camera-pose)"}
    if not len(tf):
        raise ConfigError(f"{bag}: no /tf or /tf_static in it, so the head camera's pose is unknown: record them "
                          "with the images, or give the pose with --camera-pose")
    if cfg.bed_pose is None:
        raise ConfigError(f"{bag}: the bed's pose is needed to place the camera relative to it: --bed-pose X Y YAW "
                          f"(in the {cfg.fixed_frame or 'map'} frame, as the ROS drivers' bed_pose)")
    frames = tf.frames
    fixed, note = cfg.fixed_frame, ""
    if fixed is None:
        fixed = "map" if "map" in frames else "odom"
        if fixed == "odom":
            note = " (the bag has no map frame: --bed-pose is taken in odom)"
    if fixed not in frames:
        listed = ", ".join(sorted(frames))
        raise ConfigError(f"{bag}: no {fixed} frame in its tf (its frames: {listed}); name the frame --bed-pose is "
                          "given in with --fixed-frame")
    for cam in sorted(cameras):
        if not tf.connected(fixed, cam):
            raise ConfigError(f"{bag}: the camera frame {cam!r} (the colour images' frame_id) is not connected to "
                              f"{fixed} in the bag's tf (its chain: {' -> '.join(tf.chain(cam))})")
    return {"tf": tf, "fixed": fixed, "note": f"poses from tf in {fixed}{note}"}


def _pair(rgb: list[float], depth: list[float], max_dt: float) -> tuple[dict[int, int], list[dict]]:
    """``{depth index: rgb index}`` of each depth frame whose nearest colour frame in stamp is within
    ``max_dt``, and the unpaired depth frames (index, stamp, distance to the nearest colour frame)."""
    order = np.argsort(rgb, kind="stable")
    rs = np.asarray(rgb, float)[order]
    pairs, unpaired = {}, []
    for i, t in enumerate(depth):
        j = int(np.searchsorted(rs, t))
        near = [k for k in (j - 1, j) if 0 <= k < len(rs)]
        k = min(near, key=lambda k: abs(rs[k] - t))
        dt = abs(rs[k] - t)
        if dt <= max_dt:
            pairs[i] = int(order[k])
        else:
            unpaired.append({"depth_index": i, "stamp": t, "nearest_rgb_dt_s": round(float(dt), 6)})
    return pairs, unpaired


def import_bags(bags, out: str | Path, cfg: ImportConfig, command: str = "", stream: TextIO | None = None) -> dict:
    """Import the bags ``bags`` (paths) into the dataset folder ``out`` (new, or one made by an earlier import
    of other bags of the same robot); returns the summary: frames written, labelled, unlabelled (with
    reasons), unpaired depth frames and colour frames left over, per bag."""
    from ..collect import label_report, robot_reach

    cfg.validate()
    stream = stream or sys.stderr
    bags = [Path(b) for b in bags]
    if not bags:
        raise ConfigError("import-bag needs at least one bag")
    topics = cfg.topics
    out = Path(out)
    rollouts = [_rollout_name(cfg.robot, b) for b in bags]
    _refuse_clashes(out, rollouts, cfg)
    read = [(b, *_read_bag(b, topics, cfg)) for b in bags]  # every bag checked before anything is written
    bed = BedGeometry()
    side = Side.parse(cfg.side)
    reach = robot_reach(cfg.robot)
    per_bag, all_unpaired = [], []
    out.mkdir(parents=True, exist_ok=True)
    with DatasetLock(out), ManifestWriter(out) as writer:
        meta_path = out / META
        meta = _import_meta(cfg, topics, side, command, read_meta(out))
        write_json(meta_path, meta)  # first, so that an import cut short is still known as one
        for (bag, stamps, infos, poses), rid in zip(read, rollouts, strict=True):
            pairs, unpaired = _pair(stamps["rgb"], stamps["depth"], cfg.max_dt)
            for u in unpaired:
                u["bag"] = str(bag)
            all_unpaired += unpaired
            rec = _write_bag(bag, rid, topics, pairs, stamps, infos, poses, side, bed, reach, cfg, out, writer)
            rec.update(unpaired=len(unpaired), rgb_unused=len(stamps["rgb"]) - len(set(pairs.values())),
                       camera_pose=poses["note"], fixed_frame=poses.get("fixed"))
            per_bag.append(rec)
            for u in unpaired:
                stream.write(f"{bag}: depth frame {u['depth_index']} (stamp {u['stamp']:.3f}) is unpaired: the "
                             f"nearest colour frame is {u['nearest_rgb_dt_s']:.3f} s away (over {cfg.max_dt:g} s)\n")
        meta.update(bags=meta["bags"] + per_bag, unpaired=meta["unpaired"] + all_unpaired)
        write_json(meta_path, meta)
        write_json(out / "labels.json", label_report(Dataset.open(out)))
    return _summary(per_bag, all_unpaired, out)


def _refuse_clashes(out: Path, rollouts: list[str], cfg: ImportConfig) -> None:
    """One line for an import that cannot go into ``out``: two bags of one rollout name, ``out`` not a folder,
    a dataset there not imported from ``cfg.robot``'s bags, or one that holds one of ``rollouts`` already."""
    dup = sorted({r for r in rollouts if rollouts.count(r) > 1})
    if dup:
        raise ConfigError(f"two bags would be the same rollout {dup[0]} (bags are named by their file name): "
                          "rename one")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: not a folder")
    if (out / MANIFEST).is_file() or (out / META).is_file():
        old = read_meta(out)
        if old.get("source") != "import-bag" or old.get("robot") != cfg.robot:
            raise ConfigError(f"{out} is a dataset not imported from {cfg.robot} bags: import into a new folder")
        again = sorted(set(rollouts) & set(Dataset.open(out).rollouts() if (out / MANIFEST).is_file() else ()))
        if again:
            raise ConfigError(f"{out} already holds rollout {again[0]} (imported before)")


def _import_meta(cfg: ImportConfig, topics: dict[str, str], side: Side, command: str, old: dict) -> dict:
    """The imported dataset's ``meta.json``: the import's settings, and the bags (and unpaired frames) of the
    earlier imports into it (``old``: its ``meta.json`` so far)."""
    return {"format": "bedtask-dataset/1", "source": "import-bag", "robot": cfg.robot, "command": command,
            "labeller": dict(LABELLER), "truth": False,
            "truth_note": "recorded frames: no simulator truth (the true_*, seed and coverage columns are "
                          "empty)",
            "config": {"robots": [cfg.robot], "blanket": BLANKET, "max_dt": cfg.max_dt, "topics": topics,
                       "side": side.value,
                       "camera_pose": "given (--camera-pose)" if cfg.camera is not None else
                       "tf: the colour image frame's pose in the fixed frame at its stamp, relative to the bed",
                       "given_camera_pose": None if cfg.camera is None else cfg.given_pose().to_dict(),
                       "bed_pose": None if cfg.bed_pose is None else [float(v) for v in cfg.bed_pose],
                       "tf_tolerance": cfg.tf_tolerance},
            "bags": old.get("bags", []), "unpaired": old.get("unpaired", [])}


def _summary(per_bag: list[dict], unpaired: list[dict], out: Path) -> dict:
    """What :func:`import_bags` returns: the bags' counts added up, the unlabelled frames by reason, per bag."""
    keys = ("frames", "labelled", "unpaired", "rgb_unused")
    total = {k: sum(r[k] for r in per_bag) for k in keys}
    reasons: dict[str, int] = {}
    for r in per_bag:
        for why, n in r["unlabelled"].items():
            reasons[why] = reasons.get(why, 0) + n
    return {**total, "unlabelled": reasons, "bags": per_bag, "unpaired_frames": unpaired, "out": str(out)}


def _camera_pose(poses: dict, frame: str, t: float, cfg: ImportConfig) -> tuple[Pose | None, str]:
    """The camera's pose in the bed frame of a colour image of ``frame`` stamped ``t``, or ``(None, why)``."""
    if "given" in poses:
        return poses["given"], ""
    fixed_cam, why = poses["tf"].lookup(poses["fixed"], frame, t, cfg.tf_tolerance)
    if fixed_cam is None:
        return None, why
    bed_cam = np.linalg.inv(cfg.bed_matrix()) @ fixed_cam
    return Pose(bed_cam[:3, 3].copy(), bed_cam[:3, :3].copy()), ""


def _write_bag(bag: Path, rid: str, topics: dict, pairs: dict[int, int], stamps: dict, infos, poses: dict,
               side: Side, bed: BedGeometry, reach: float, cfg: ImportConfig, out: Path,
               writer: ManifestWriter) -> dict:
    """Pass 2 over ``bag``: label and write each paired frame as soon as both its images are read (its pull: its
    rank in depth stamp).  The camera's pose is the colour image's (its frame at its stamp, as the robot drivers
    take it)."""
    depth_stamps = stamps["depth"]
    # the pulls are numbered in depth-stamp order (ties: bag order), whatever order the bag holds them in
    pull_of = {d: k for k, d in enumerate(sorted(pairs, key=lambda d: (depth_stamps[d], d)))}
    info_t = np.array([t for t, _ in infos])
    unlabelled: dict[str, int] = {}
    labelled = 0
    with contextlib.closing(_paired_frames(bag, topics, pairs)) as frames:
        for d, t, rgb, depth in frames:
            intr = infos[int(np.argmin(np.abs(info_t - t)))][1]
            if rgb.shape[:2] != depth.shape or depth.shape != (intr.height, intr.width):
                raise ConfigError(f"{bag}: colour {rgb.shape[1]}x{rgb.shape[0]}, depth {depth.shape[1]}x"
                                  f"{depth.shape[0]} and {topics['info']} ({intr.width}x{intr.height}) do not "
                                  "match (record the depth image registered to the colour camera)")
            r = pairs[d]
            pose, why = _camera_pose(poses, stamps["rgb_frame"][r], stamps["rgb"][r], cfg)
            obs = Observation(rgb=rgb, depth=depth, intrinsics=intr, camera_pose=pose, robot=cfg.robot,
                              side=side, timestamp=t, info={})
            label = label_from_rgb(obs, side, bed, reach_beyond_centre=reach) if pose is not None else \
                Label(found=False, reason=f"no camera pose: {why}")
            row = make_row(robot=cfg.robot, blanket=BLANKET, seed=None, rollout=rid, pull=pull_of[d], obs=obs,
                           label=label, truth_uv=None, truth_visible=False, side_coverage=None, coverage=None,
                           threshold=None)
            write_images(out, row, rgb, depth)
            writer.append(row)
            if label.found:
                labelled += 1
            else:
                unlabelled[label.reason] = unlabelled.get(label.reason, 0) + 1
    return {"bag": str(bag), "rollout": rid, "frames": len(pull_of), "labelled": labelled, "unlabelled": unlabelled,
            "first_sample": sample_id(rid, 0) if pull_of else None}


def _paired_frames(bag: Path, topics: dict, pairs: dict[int, int]):
    """Each paired frame of ``bag`` (``pairs``: depth index -> colour index) as ``(depth index, depth stamp, rgb,
    depth)``, decoded, as soon as both its images are read.  A colour image is kept only until the depth frames
    paired with it are given."""
    need_rgb: dict[int, list[int]] = {}
    for d, r in pairs.items():
        need_rgb.setdefault(r, []).append(d)
    rgb_imgs: dict[int, np.ndarray] = {}
    pending: dict[int, tuple[float, np.ndarray]] = {}
    counts = {"rgb": 0, "depth": 0}
    reader = _open(bag)
    role_of = {topics["rgb"]: "rgb", topics["depth"]: "depth"}
    try:
        for con, _t, raw in reader.messages([c for c in reader.connections if c.topic in role_of]):
            role = role_of[con.topic]
            i = counts[role]
            counts[role] += 1
            if role == "rgb":
                if i not in need_rgb:
                    continue
                rgb_imgs[i] = decode_image(reader.deserialize(raw, con.msgtype), con.topic, COLOUR_ENCODINGS)
            else:
                if i not in pairs:
                    continue
                msg = reader.deserialize(raw, con.msgtype)
                pending[i] = (stamp_of(msg), decode_image(msg, con.topic, DEPTH_ENCODINGS))
            for d in [d for d in pending if pairs[d] in rgb_imgs]:
                t, depth = pending.pop(d)
                rgb = rgb_imgs[pairs[d]]
                need_rgb[pairs[d]].remove(d)
                if not need_rgb[pairs[d]]:  # no other depth frame needs this colour frame
                    del rgb_imgs[pairs[d]]
                yield d, t, rgb, depth
    finally:
        reader.close()
