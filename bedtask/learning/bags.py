"""``bedtask import-bag``: a pick-point dataset from a real robot's camera recordings.

Reads ROS 1 bags (``rosbag record``), ROS 2 bags (``ros2 bag record``, sqlite3 or mcap storage: the bag's
folder) and MCAP files with :mod:`rosbags` (its ``AnyReader`` and type stores: no ROS installation needed).
From the head camera's three topics (:data:`ROBOT_TOPICS`, or the ones given):

1. every **depth** frame is paired with the **RGB** frame nearest to it in header stamp, if that is within
   ``max_dt`` seconds (the robot drivers pair frames the same way); a depth frame without one is *unpaired*:
   it is reported (in the summary and ``meta.json``), not written;
2. the images are converted as the robot drivers read them: ``rgb8``/``bgr8`` to RGB, ``16UC1`` (mm) and
   ``32FC1`` (m) to metres; any other encoding is one error line naming the topic and the encoding;
3. the intrinsics come from the ``camera_info`` message nearest in stamp;
4. the frame is labelled from the red mark by the labeller ``bedtask collect`` and ``bedtask relabel`` use
   (:func:`bedtask.learning.labels.label_from_rgb`); a frame where the mark is not found, or only specks or
   marks off the robot's half are, is kept unlabelled with the reason.

The labeller places the mark on the bed, so it needs the head camera's pose in the bed frame, which comes
from the recording as a real robot's does (:class:`TfTree`): the bag's ``/tf`` and ``/tf_static`` make the
transform tree, and the pose of the colour image's ``header.frame_id`` in the fixed frame (``map``, or
``odom`` when the bag has no map frame; ``fixed_frame`` to choose) at the image's stamp, interpolated between
tf messages, is taken relative to the bed, whose pose in the fixed frame is ``bed_pose`` (``[x, y, yaw]``:
the floor point under the bed's centre and the yaw of its long axis, as the ROS drivers' ``bed_pose``).  A
frame with no tf within ``tf_tolerance`` seconds of its stamp on some link of the chain is kept unlabelled,
without a pose, with the reason.  ``camera`` (eye and look-at point in the bed frame, ``--camera-pose``)
overrides the tf for every frame; a bag with neither is refused in one line.

Each bag is one **rollout** (record one bag per toss and its pulls, as the paper's protocol does), so that
training holds out and cross-validates whole recordings; its frames are its pulls, in stamp order.  The
dataset is written as ``bedtask collect`` writes one (:mod:`bedtask.learning.dataset`: images renamed into
place before their manifest row, the folder locked, ``meta.json`` and ``labels.json`` replaced atomically),
so ``bedtask verify``, ``train``, ``finetune``, ``evaluate`` and ``relabel`` take it.  The frames have no
simulator truth: the ``true_*``, seed and coverage columns (``side_coverage``, ``coverage``,
``coverage_threshold``, ``covered``) are empty and ``meta.json`` says ``"truth": false`` -- the success
network does not train on such frames.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import ConfigError
from ..fileio import write_json
from ..geometry import look_at
from ..types import BedGeometry, CameraIntrinsics, Observation, Pose, Side
from .dataset import MANIFEST, META, Dataset, read_meta
from .dataset_writer import DatasetLock, ManifestWriter, make_row, sample_id, write_images
from .labels import LABELLER, Label, label_from_rgb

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

#: Image encodings each topic may have (the robot drivers read these).
_COLOUR = ("rgb8", "bgr8")
_DEPTH = ("16uc1", "mono16", "32fc1")
#: every encoding :func:`decode_image` reads
IMAGE_ENCODINGS = _COLOUR + _DEPTH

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


def _frame(name: str) -> str:
    return str(name).lstrip("/")  # ROS 1's tf allowed a leading slash


class TfTree:
    """The transform tree of one recording's ``/tf`` and ``/tf_static`` (``tf2_msgs/TFMessage``): per child
    frame its parent and its transforms in stamp order (a static one holds at every time).  :meth:`lookup`
    gives a frame's pose in another at a time, as tf2's buffer does: each link of the chain interpolated
    between the two messages around the time (rotations by :class:`scipy.spatial.transform.Slerp`), or the
    nearest message where only one is within the tolerance; a link with none that near is no pose."""

    def __init__(self) -> None:
        self.parent: dict[str, str] = {}
        self.static: dict[str, np.ndarray] = {}
        self._samples: dict[str, list[tuple[float, tuple, tuple]]] = {}
        self._sorted: dict[str, tuple] = {}

    def __len__(self) -> int:
        return len(self.parent)

    def add(self, msg, static: bool) -> None:
        """Add the transforms of one ``TFMessage``."""
        for tr in msg.transforms:
            child, parent = _frame(tr.child_frame_id), _frame(tr.header.frame_id)
            self.parent[child] = parent
            t, q = tr.transform.translation, tr.transform.rotation
            trans, quat = (t.x, t.y, t.z), (q.x, q.y, q.z, q.w)
            if static:
                self.static[child] = _matrix(np.array(trans), np.array(quat))
            else:
                self._samples.setdefault(child, []).append((_stamp(tr), trans, quat))
                self._sorted.pop(child, None)

    @property
    def frames(self) -> set[str]:
        return set(self.parent) | set(self.parent.values())

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the tree's root."""
        out = [frame]
        while out[-1] in self.parent and self.parent[out[-1]] not in out:
            out.append(self.parent[out[-1]])
        return out

    def connected(self, target: str, source: str) -> bool:
        return bool(set(self.chain(target)) & set(self.chain(source)))

    def lookup(self, target: str, source: str, t: float, tol: float) -> tuple[np.ndarray | None, str]:
        """``(T, "")``: the 4x4 pose of frame ``source`` in frame ``target`` at time ``t``; or ``(None, why)``
        when some link has no transform within ``tol`` seconds of ``t``."""
        up_s, up_t = self.chain(source), self.chain(target)
        common = next(f for f in up_s if f in up_t)  # callers check :meth:`connected` first
        to_common = []
        for chain in (up_s, up_t):
            m = np.eye(4)
            for child in chain[: chain.index(common)]:
                link, why = self._link(child, t, tol)
                if link is None:
                    return None, why
                m = link @ m
            to_common.append(m)
        return np.linalg.inv(to_common[1]) @ to_common[0], ""

    def _link(self, child: str, t: float, tol: float) -> tuple[np.ndarray | None, str]:
        """The transform of ``child`` in its parent at ``t`` (see :meth:`lookup`)."""
        if child in self.static:
            return self.static[child], ""
        if child not in self._sorted:
            samples = sorted(self._samples[child], key=lambda x: x[0])
            self._sorted[child] = (np.array([x[0] for x in samples]), np.array([x[1] for x in samples], float),
                                   np.array([x[2] for x in samples], float))
        ts, trans, quats = self._sorted[child]
        j = int(np.searchsorted(ts, t))
        before, after = j - 1 if j > 0 else None, j if j < len(ts) else None
        near = [k for k in (before, after) if k is not None and abs(ts[k] - t) <= tol]
        if not near:
            gap = min(abs(ts[k] - t) for k in (before, after) if k is not None)
            return None, (f"no tf {self.parent[child]} -> {child} within {tol:g} s of its stamp (the nearest is "
                          f"{gap:.3f} s away)")
        if len(near) == 1 or ts[after] == ts[before]:
            k = near[0]
            return _matrix(trans[k], quats[k]), ""
        from scipy.spatial.transform import Rotation, Slerp

        a = (t - ts[before]) / (ts[after] - ts[before])
        rot = Slerp(ts[[before, after]], Rotation.from_quat(quats[[before, after]]))([t])[0]
        m = np.eye(4)
        m[:3, :3] = rot.as_matrix()
        m[:3, 3] = (1 - a) * trans[before] + a * trans[after]
        return m, ""


def _matrix(trans: np.ndarray, quat: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(quat).as_matrix()
    m[:3, 3] = trans
    return m


def _encoding(msg, topic: str, allowed: tuple[str, ...]) -> str:
    """The image's encoding, lower case; :class:`ConfigError` naming ``topic`` when it is not ``allowed``."""
    enc = str(msg.encoding).lower()
    if enc not in allowed:
        want = {_COLOUR: "rgb8 or bgr8", _DEPTH: "16UC1 (mm) or 32FC1 (m)"}.get(allowed, "rgb8, bgr8, 16UC1, 32FC1")
        raise ConfigError(f"{topic}: unsupported image encoding {msg.encoding!r} (expected {want})")
    return enc


def decode_image(msg, topic: str, allowed: tuple[str, ...]) -> np.ndarray:
    """A ``sensor_msgs/Image`` (as :mod:`rosbags` reads it) as an array, as the robot drivers decode one:
    ``rgb8``/``bgr8`` -> H×W×3 uint8 RGB; ``16UC1``/``mono16`` (mm) and ``32FC1`` (m) -> H×W float32 metres,
    0 for no return.  An encoding not in ``allowed`` is a :class:`ConfigError` naming ``topic``."""
    enc = _encoding(msg, topic, allowed)
    dtype, ch = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "16uc1": (np.uint16, 1), "mono16": (np.uint16, 1),
                 "32fc1": (np.float32, 1)}[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = msg.data  # bytes from rospy, a uint8 array from rosbags
    data = (np.frombuffer(raw, np.uint8) if isinstance(raw, (bytes, bytearray, memoryview))
            else np.asarray(raw, np.uint8))
    item = np.dtype(dtype).itemsize
    if step < w * ch * item or data.size < h * step:
        raise ConfigError(f"{topic}: malformed image ({w}x{h}, step {step}, {data.size} bytes)")
    rows = data[: h * step].reshape(h, step)[:, : w * ch * item]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    img = np.ascontiguousarray(rows).view(dt).reshape((h, w, ch) if ch > 1 else (h, w))
    if enc == "bgr8":
        return np.ascontiguousarray(img[..., ::-1])
    if ch == 3:
        return np.ascontiguousarray(img)
    if enc in ("16uc1", "mono16"):
        return img.astype(np.float32) / np.float32(1000.0)
    depth = img.astype(np.float32)
    depth[~np.isfinite(depth)] = 0.0
    return depth


def intrinsics_from_info(info) -> CameraIntrinsics:
    """Pinhole intrinsics from a ``sensor_msgs/CameraInfo`` (``K`` in ROS 1, ``k`` in ROS 2)."""
    k = np.asarray(info.k if hasattr(info, "k") else info.K, float)
    return CameraIntrinsics(width=int(info.width), height=int(info.height), fx=float(k[0]), fy=float(k[4]),
                            cx=float(k[2]), cy=float(k[5]))


def _stamp(msg) -> float:
    s = msg.header.stamp
    return float(s.sec) + 1e-9 * float(s.nanosec)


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
                infos.append((_stamp(msg), intrinsics_from_info(msg)))
            else:
                _encoding(msg, con.topic, _COLOUR if role == "rgb" else _DEPTH)
                stamps[role].append(_stamp(msg))
                if role == "rgb":
                    stamps["rgb_frame"].append(_frame(msg.header.frame_id))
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
    from .collect import label_report, robot_reach

    cfg.validate()
    stream = stream or sys.stderr
    bags = [Path(b) for b in bags]
    if not bags:
        raise ConfigError("import-bag needs at least one bag")
    topics = cfg.topics
    out = Path(out)
    rollouts = [_rollout_name(cfg.robot, b) for b in bags]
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
    read = [(b, *_read_bag(b, topics, cfg)) for b in bags]  # every bag checked before anything is written
    bed = BedGeometry()
    side = Side.parse(cfg.side)
    reach = robot_reach(cfg.robot)
    per_bag, all_unpaired = [], []
    out.mkdir(parents=True, exist_ok=True)
    with DatasetLock(out), ManifestWriter(out) as writer:
        meta_path = out / META
        old = read_meta(out)
        meta = {"format": "bedtask-dataset/1", "source": "import-bag", "robot": cfg.robot, "command": command,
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
    keys = ("frames", "labelled", "unpaired", "rgb_unused")
    total = {k: sum(r[k] for r in per_bag) for k in keys}
    reasons: dict[str, int] = {}
    for r in per_bag:
        for why, n in r["unlabelled"].items():
            reasons[why] = reasons.get(why, 0) + n
    return {**total, "unlabelled": reasons, "bags": per_bag, "unpaired_frames": all_unpaired, "out": str(out)}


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
    """Pass 2 over ``bag``: decode, label and write each paired frame as soon as both its images are read (its
    pull: its rank in depth stamp).  A colour image is kept only until the depth frames paired with it are
    written.  The camera's pose is the colour image's (its frame at its stamp, as the robot drivers take it)."""
    depth_stamps = stamps["depth"]
    need_rgb: dict[int, list[int]] = {}
    for d, r in pairs.items():
        need_rgb.setdefault(r, []).append(d)
    # the pulls are numbered in depth-stamp order (ties: bag order), whatever order the bag holds them in
    pull_of = {d: k for k, d in enumerate(sorted(pairs, key=lambda d: (depth_stamps[d], d)))}
    info_t = np.array([t for t, _ in infos])
    rgb_imgs: dict[int, np.ndarray] = {}
    pending: dict[int, tuple[float, np.ndarray]] = {}
    counts = {"rgb": 0, "depth": 0}
    unlabelled: dict[str, int] = {}
    labelled = 0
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
                rgb_imgs[i] = decode_image(reader.deserialize(raw, con.msgtype), con.topic, _COLOUR)
            else:
                if i not in pairs:
                    continue
                msg = reader.deserialize(raw, con.msgtype)
                pending[i] = (_stamp(msg), decode_image(msg, con.topic, _DEPTH))
            for d in [d for d in pending if pairs[d] in rgb_imgs]:
                t, depth = pending.pop(d)
                rgb = rgb_imgs[pairs[d]]
                need_rgb[pairs[d]].remove(d)
                if not need_rgb[pairs[d]]:  # no other depth frame needs this colour frame
                    del rgb_imgs[pairs[d]]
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
    finally:
        reader.close()
    return {"bag": str(bag), "rollout": rid, "frames": len(pull_of), "labelled": labelled, "unlabelled": unlabelled,
            "first_sample": sample_id(rid, 0) if pull_of else None}
