"""`bedtask import-bag`: bags written here with rosbags' writers (ROS 1, ROS 2 sqlite3 and mcap, a lone MCAP
file) from frames made here -- a white blanket on the bed with a red mark drawn at a known pixel, its depth,
seen by a head camera that pans from frame to frame, its pose in /tf and /tf_static -- imported into a dataset
that `bedtask verify` passes, every frame accounted for, each frame's camera pose the one its tf gives."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from bedtask.cli import main  # noqa: E402
from bedtask.geometry import look_at, project  # noqa: E402
from bedtask.learning.bags import ROBOT_TOPICS  # noqa: E402
from bedtask.learning.dataset import Dataset  # noqa: E402
from bedtask.types import BedGeometry, CameraIntrinsics, Pose  # noqa: E402

W, H = 320, 240
INTR = CameraIntrinsics.from_fovy(W, H, 45.0)
BED = BedGeometry()
TOPICS = ROBOT_TOPICS["hsr"]
#: bed-frame points of the mark in the marked frames: on the HSR's (bottom) half of the bed top
MARKS = [(0.30, -0.30), (-0.20, -0.25), (0.50, -0.15)]
#: the bed's pose in the map frame (x, y, yaw), as `--bed-pose` gives it; the map -> odom offset
BED_POSE = (2.0, -0.5, 0.3)
MAP_ODOM = (0.3, 0.1, 0.05)
CAMERA_FRAME = "head_rgbd_sensor_rgb_frame"
BED_ARGS = ["--bed-pose", *(str(v) for v in BED_POSE)]


def _planar(x, y, yaw, z=0.0):
    m = np.eye(4)
    m[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    m[:3, 3] = (x, y, z)
    return m


def _matrix(pose: Pose):
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = pose.rotation, pose.position
    return m


#: the robot's base in the bed frame, at the bottom side facing the bed; its head joint 1.2 m above it
T_BED_BASE = _planar(0.0, -(BED.width / 2 + 0.6), np.pi / 2)
T_BASE_JOINT = _planar(0.0, 0.0, 0.0, 1.2)
#: the camera on the head (static): at zero pan it looks at the bed's centre line
T_HEAD_CAM = np.linalg.inv(T_BED_BASE @ T_BASE_JOINT) @ _matrix(
    look_at(np.array([0.0, -(BED.width / 2 + 0.6), 1.2]), np.array([0.0, 0.0, BED.height])))


def pan(t):
    """The head's pan (rad) at time ``t``: it turns steadily, so every frame is seen from another pose."""
    return 0.04 * (t - 101.0)


def camera_pose(t) -> Pose:
    """The head camera's true pose in the bed frame at ``t``."""
    m = T_BED_BASE @ T_BASE_JOINT @ _planar(0, 0, pan(t)) @ T_HEAD_CAM
    return Pose(m[:3, 3], m[:3, :3])


def _scene(mark_xy, t=100.0):
    """``(rgb, depth metres, mark pixel or None)``: the bed top seen by the HSR's head camera at time ``t``
    (:func:`camera_pose`), a white blanket on it, the red mark (a disc of 5 px) at the bed point ``mark_xy``."""
    pose = camera_pose(t)
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u)], -1) @ pose.rotation.T
    depth = ((BED.height - pose.position[2]) / rays[..., 2]).astype(np.float32)  # z along the optical axis
    rgb = np.full((H, W, 3), (235, 235, 228), np.uint8)
    if mark_xy is None:
        return rgb, depth, None
    (mu, mv), = project(np.array([[*mark_xy, BED.height]]), INTR, pose)[0]
    cv2.circle(rgb, (int(round(mu)), int(round(mv))), 5, (200, 25, 30), -1)
    return rgb, depth, (round(mu), round(mv))


class _Msgs:
    """The message types of one ROS version, built from its rosbags type store."""

    def __init__(self, store):
        self.ts = get_typestore(store)
        self.ros1 = store == Stores.ROS1_NOETIC
        if self.ros1:  # rosbags' noetic store has no tf2_msgs: its definition, as a ROS 1 bag embeds it
            self.ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                "tf2_msgs/msg/TFMessage"))
        self.T = self.ts.types

    def header(self, t, frame_id=CAMERA_FRAME):
        time_t, header_t = self.T["builtin_interfaces/msg/Time"], self.T["std_msgs/msg/Header"]
        stamp = time_t(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return header_t(seq=0, stamp=stamp, frame_id=frame_id) if self.ros1 else \
            header_t(stamp=stamp, frame_id=frame_id)

    def tf(self, t, links):
        """A ``tf2_msgs/TFMessage`` of ``links`` (parent, child, 4x4) stamped ``t``."""
        T = self.T  # noqa: N806 - the type store's types
        out = []
        for parent, child, m in links:
            q = Rotation.from_matrix(m[:3, :3]).as_quat()
            tr = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
            out.append(T["geometry_msgs/msg/TransformStamped"](header=self.header(t, parent), child_frame_id=child,
                                                                transform=tr))
        return T["tf2_msgs/msg/TFMessage"](transforms=out)

    def image(self, t, img, encoding):
        if encoding == "bgr8":
            data = np.ascontiguousarray(img[..., ::-1])
        elif encoding == "16UC1":
            data = np.round(img * 1000).astype("<u2")
        elif encoding == "32FC1":
            data = img.astype("<f4")
        else:
            data = np.ascontiguousarray(img)
        raw = data.reshape(H, -1).view(np.uint8)
        return self.T["sensor_msgs/msg/Image"](header=self.header(t), height=H, width=W, encoding=encoding,
                                               is_bigendian=0, step=raw.shape[1], data=raw.reshape(-1))

    def info(self, t):
        k = np.array([INTR.fx, 0, INTR.cx, 0, INTR.fy, INTR.cy, 0, 0, 1], float)
        p = np.array([INTR.fx, 0, INTR.cx, 0, 0, INTR.fy, INTR.cy, 0, 0, 0, 1, 0], float)
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        m = {"D" if self.ros1 else "d": np.zeros(5), "K" if self.ros1 else "k": k,
             "R" if self.ros1 else "r": np.eye(3).ravel(), "P" if self.ros1 else "p": p}
        return self.T["sensor_msgs/msg/CameraInfo"](header=self.header(t), height=H, width=W,
                                                    distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi,
                                                    **m)


def _tf(msgs: _Msgs, tf="map", gap=None):
    """The tf of a recording: map -> odom and odom -> base_footprint at 10 Hz (``tf="odom"``: no map frame),
    base_footprint -> head_pan_link (the turning head) at 20 Hz, stamped 13 ms off the images' stamps, except
    in ``gap`` (start, end); head_pan_link -> the camera on /tf_static (with ROS 1's leading slash)."""
    map_odom = _planar(*MAP_ODOM)
    odom_base = np.linalg.inv(map_odom) @ _planar(*BED_POSE) @ T_BED_BASE
    out = [("/tf_static", 99.0, msgs.tf(99.0, [("head_pan_link", "/" + CAMERA_FRAME, T_HEAD_CAM)]))]
    for k in range(0, 61):
        t = 99.5 + 0.1 * k
        links = [("odom", "base_footprint", odom_base)] + ([("map", "odom", map_odom)] if tf == "map" else [])
        out.append(("/tf", t, msgs.tf(t, links)))
    for k in range(0, 121):
        t = 99.513 + 0.05 * k
        if gap is None or not gap[0] < t < gap[1]:
            out.append(("/tf", t, msgs.tf(t, [("base_footprint", "head_pan_link",
                                                T_BASE_JOINT @ _planar(0, 0, pan(t)))])))
    return out


def _messages(rgb_enc, depth_enc, msgs: _Msgs, bad_encoding=None, tf="map", gap=None):
    """``(topic, msgtype, time ns, message)`` of a recording: three marked frames, one without a mark, and one
    depth frame 1.5 s from any colour frame; the depth stamps 10 ms after their colour frame's; and its tf
    (:func:`_tf`; ``tf=None``: none)."""
    out, marks = [], []
    for i, xy in enumerate([*MARKS, None, "unpaired"]):
        t = 100.0 + i
        rgb, depth, mark = _scene(None if xy == "unpaired" else xy, t)
        if xy != "unpaired":
            out.append((TOPICS["rgb"], t, msgs.image(t, rgb, bad_encoding or rgb_enc)))
            marks.append(mark)
        td = t + (0.5 if xy == "unpaired" else 0.01)
        out.append((TOPICS["depth"], td, msgs.image(td, depth, depth_enc)))
        out.append((TOPICS["info"], t, msgs.info(t)))
    if tf is not None:
        out += _tf(msgs, tf, gap)
    return out, marks


def write_ros1(path: Path, rgb_enc="rgb8", depth_enc="16UC1", **kw):
    """A ROS 1 bag of :func:`_messages` (``kw``: its options); returns the marks' pixels."""
    msgs = _Msgs(Stores.ROS1_NOETIC)
    records, marks = _messages(rgb_enc, depth_enc, msgs, **kw)
    with Writer1(path) as w:
        cons = {}
        for topic, t, m in records:
            if topic not in cons:
                cons[topic] = w.add_connection(topic, m.__msgtype__, typestore=msgs.ts)
            w.write(cons[topic], int(t * 1e9), msgs.ts.serialize_ros1(m, m.__msgtype__))
    return marks


def write_ros2(path: Path, storage, rgb_enc="bgr8", depth_enc="32FC1", **kw):
    msgs = _Msgs(Stores.ROS2_HUMBLE)
    records, marks = _messages(rgb_enc, depth_enc, msgs, **kw)
    with Writer2(path, version=9, storage_plugin=storage) as w:
        cons = {}
        for topic, t, m in records:
            if topic not in cons:
                cons[topic] = w.add_connection(topic, m.__msgtype__, typestore=msgs.ts)
            w.write(cons[topic], int(t * 1e9), msgs.ts.serialize_cdr(m, m.__msgtype__))
    return marks


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Four recordings: a ROS 1 bag (rgb8, 16UC1), ROS 2 bags in sqlite3 and mcap storage and a lone MCAP
    file (bgr8, 32FC1); and the marks' pixels of each."""
    d = tmp_path_factory.mktemp("bags")
    out = {"ros1": (d / "toss1.bag", write_ros1(d / "toss1.bag")),
           "sqlite3": (d / "toss2", write_ros2(d / "toss2", StoragePlugin.SQLITE3)),
           "mcap": (d / "toss3", write_ros2(d / "toss3", StoragePlugin.MCAP))}
    lone = d / "toss4.mcap"
    shutil.copy(next((d / "toss3").glob("*.mcap")), lone)
    out["file"] = (lone, out["mcap"][1])
    return out


@pytest.fixture(scope="module")
def imported(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "real"
    assert main(["import-bag", *(str(p) for p, _ in bags.values()), "--out", str(out), "--robot", "hsr",
                 *BED_ARGS]) == 0
    return out


def test_every_frame_is_accounted_for_and_labelled_at_the_mark(bags, imported):
    ds = Dataset.open(imported)
    meta = json.loads((imported / "meta.json").read_text())
    assert len(ds.rollouts()) == 4
    for (bag, marks), rid in zip(bags.values(), ["hsr-toss1", "hsr-toss2", "hsr-toss3", "hsr-toss4"], strict=True):
        frames = sorted(ds.filter(rollouts=[rid]), key=lambda s: s.pull)
        assert [s.pull for s in frames] == [0, 1, 2, 3], bag  # 5 depth frames: 4 paired, 1 unpaired
        assert marks[3] is None
        for s, mark in zip(frames[:3], marks[:3], strict=True):
            assert s.label is not None, (bag, s.row["label_reason"])
            assert np.hypot(s.label[0] - mark[0], s.label[1] - mark[1]) < 2.0, (bag, s.label, mark)
        assert frames[3].label is None and frames[3].row["label_reason"] == "no red mark in the image"
        rec = next(b for b in meta["bags"] if b["rollout"] == rid)
        assert (rec["frames"], rec["labelled"], rec["unpaired"]) == (4, 3, 1)
        assert rec["unlabelled"] == {"no red mark in the image": 1}
    unpaired = [u for u in meta["unpaired"]]
    assert len(unpaired) == 4 and all(abs(u["nearest_rgb_dt_s"] - 1.5) < 1e-3 for u in unpaired)
    assert meta["truth"] is False and meta["source"] == "import-bag"


def test_each_frames_camera_pose_is_its_tf_at_the_image_stamp(imported):
    ds = Dataset.open(imported)
    for rid in ("hsr-toss1", "hsr-toss2"):
        frames = sorted(ds.filter(rollouts=[rid]), key=lambda s: s.pull)
        poses = [s.camera_pose() for s in frames]
        for k, pose in enumerate(poses):
            want = camera_pose(100.0 + k)  # the colour image's stamp, between two tf messages of the head
            assert np.allclose(pose.position, want.position, atol=1e-5), (rid, k)
            assert np.allclose(pose.rotation, want.rotation, atol=1e-5), (rid, k)
        # the head turned: every frame has another pose (a pose table would give them all one)
        assert min(np.linalg.norm(a.rotation - b.rotation) for a, b in zip(poses, poses[1:], strict=False)) > 0.03


def test_an_imported_dataset_has_no_made_up_numbers(imported):
    ds = Dataset.open(imported)
    for s in ds:
        assert all(s.row[k] == "" for k in ("seed", "side_coverage", "coverage", "coverage_threshold", "covered"))
        assert s.covered is None and s.side_coverage is None
    from bedtask.learning.dataset import truth_mask

    assert not truth_mask(ds).any()


def test_without_a_map_frame_the_bed_pose_is_taken_in_odom(tmp_path, capsys):
    bag = tmp_path / "odom.bag"
    marks = write_ros1(bag, tf="odom")
    # the bed's pose in odom: map -> odom is the (unrecorded) MAP_ODOM offset
    m = np.linalg.inv(_planar(*MAP_ODOM)) @ _planar(*BED_POSE)
    in_odom = [str(m[0, 3]), str(m[1, 3]), str(np.arctan2(m[1, 0], m[0, 0]))]
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", "--bed-pose",
                 *in_odom]) == 0
    assert "poses from tf in odom (the bag has no map frame: --bed-pose is taken in odom)" in capsys.readouterr().out
    frames = sorted(Dataset.open(tmp_path / "d"), key=lambda s: s.pull)
    for s, mark in zip(frames[:3], marks[:3], strict=True):
        assert np.hypot(s.label[0] - mark[0], s.label[1] - mark[1]) < 2.0
    # a fixed frame the bag does not have is one line
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "e"), "--robot", "hsr", *BED_ARGS,
                 "--fixed-frame", "map"]) == 2
    err = capsys.readouterr().err
    assert "no map frame in its tf" in err and err.count("\n") == 1


def test_a_frame_without_tf_near_its_stamp_is_kept_unlabelled(tmp_path, capsys):
    bag = tmp_path / "gap.bag"
    marks = write_ros1(bag, gap=(101.6, 102.6))  # the head's tf stops around the third frame (stamp 102)
    out = tmp_path / "d"
    assert main(["import-bag", str(bag), "--out", str(out), "--robot", "hsr", *BED_ARGS]) == 0
    frames = sorted(Dataset.open(out), key=lambda s: s.pull)
    assert [s.label is not None for s in frames] == [True, True, False, False]
    assert np.hypot(frames[1].label[0] - marks[1][0], frames[1].label[1] - marks[1][1]) < 2.0
    gap = frames[2]
    assert gap.row["label_reason"].startswith("no camera pose: no tf base_footprint -> head_pan_link within 0.1 s "
                                              "of its stamp (the nearest is 0.4")
    assert gap.camera_pose() is None and gap.row["cam_x"] == ""
    assert main(["verify", str(out), "--deep"]) == 0
    assert main(["relabel", str(out)]) == 0
    assert "0 labels changed" in capsys.readouterr().out
    assert Dataset.open(out).samples[2].row["label_reason"] == gap.row["label_reason"]
    # a wider tolerance takes the nearest message's pose
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "e"), "--robot", "hsr", *BED_ARGS,
                 "--tf-tolerance", "0.6"]) == 0
    assert sorted(Dataset.open(tmp_path / "e"), key=lambda s: s.pull)[2].camera_pose() is not None


def test_a_bag_without_tf_is_one_line_unless_the_pose_is_given(tmp_path, capsys):
    bag = tmp_path / "notf.bag"
    marks = write_ros1(bag, tf=None)
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", *BED_ARGS]) == 2
    err = capsys.readouterr().err
    assert "no /tf or /tf_static in it, so the head camera's pose is unknown" in err and "--camera-pose" in err
    assert err.count("\n") == 1 and not (tmp_path / "d").exists()
    pose = camera_pose(100.0)  # the first frame's: the later ones, seen from elsewhere, get other labels
    at = pose.position + pose.rotation[:, 2]
    given = ",".join(f"{v:.9f}" for v in (*pose.position, *at))
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", "--camera-pose",
                 given]) == 0
    assert "the camera pose given (--camera-pose)" in capsys.readouterr().out
    first = next(s for s in Dataset.open(tmp_path / "d") if s.pull == 0)
    assert np.hypot(first.label[0] - marks[0][0], first.label[1] - marks[0][1]) < 2.0
    # with tf but no bed pose: one line
    write_ros1(tmp_path / "tf.bag")
    assert main(["import-bag", str(tmp_path / "tf.bag"), "--out", str(tmp_path / "e"), "--robot", "hsr"]) == 2
    err = capsys.readouterr().err
    assert "--bed-pose X Y YAW" in err and err.count("\n") == 1


@pytest.mark.slow
def test_the_grasp_network_trains_on_an_imported_dataset(imported, tmp_path, capsys):
    import torch

    from bedtask.learning.extractor import ExtractorSpec, build_extractor, save_extractor

    torch.manual_seed(0)
    ext = save_extractor(build_extractor(ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1),
                                                       stem_width=8)), tmp_path / "ext.pt")
    args = ["train", "--data", str(imported), "--robots", "hsr", "--folds", "2", "--lrs", "1e-3", "--regs", "0",
            "--cv-steps", "2", "--steps", "2", "--batch", "2", "--no-augment", "--threads", "1", "--extractor",
            str(ext), "--holdout", "0.25", "--out", str(tmp_path / "t")]
    assert main(args + ["--kinds", "grasp", "--members", "1"]) == 0
    assert (tmp_path / "t" / "grasp.pt").is_file()
    capsys.readouterr()
    assert main(args + ["--kinds", "success"]) == 2
    assert "no coverage truth" in capsys.readouterr().err


def test_images_intrinsics_and_depth_are_converted(bags, imported):
    ds = Dataset.open(imported)
    rgb, depth, _ = _scene(MARKS[0])
    for rid in ("hsr-toss1", "hsr-toss2"):  # rgb8 + 16UC1 mm; bgr8 + 32FC1 m
        s = next(s for s in ds.filter(rollouts=[rid]) if s.pull == 0)
        i = s.intrinsics()
        assert (i.width, i.height) == (W, H)
        assert np.allclose([i.fx, i.fy, i.cx, i.cy], [INTR.fx, INTR.fy, INTR.cx, INTR.cy], atol=1e-4)
        assert np.array_equal(s.rgb(), rgb)
        assert np.abs(s.depth() - depth).max() <= 0.0006  # millimetre PNG
        assert s.truth is None and s.row["true_visible"] == "0"


def test_verify_passes_and_relabel_keeps_the_labels(imported, capsys):
    assert main(["verify", str(imported), "--deep"]) == 0
    assert "ok (16 samples" in capsys.readouterr().out
    assert main(["relabel", str(imported), "--dry-run"]) == 0
    assert "0 labels would change" in capsys.readouterr().out


def test_the_summary_reports_unpaired_and_unlabelled_frames(bags, tmp_path, capsys):
    bag, _ = bags["ros1"]
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", *BED_ARGS]) == 0
    cap = capsys.readouterr()
    assert "4 frames written" in cap.out and "3 labelled, 1 unlabelled (1 no red mark in the image)" in cap.out
    assert "1 depth frames unpaired" in cap.out
    assert "depth frame 4 (stamp 104.500) is unpaired" in cap.err
    # importing the same bag again is refused; another bag is added
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", *BED_ARGS]) == 2
    assert "already holds rollout hsr-toss1" in capsys.readouterr().err
    assert main(["import-bag", str(bags["sqlite3"][0]), "--out", str(tmp_path / "d"), "--robot", "hsr",
                 *BED_ARGS]) == 0
    assert len(Dataset.open(tmp_path / "d")) == 8


def test_topics_can_be_overridden(bags, tmp_path, capsys):
    bag, _ = bags["ros1"]
    args = ["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "fetch", *BED_ARGS]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "no rgb topic /head_camera/rgb/image_raw" in err and err.count("\n") == 1
    over = [f"--{role}-topic={TOPICS[role]}" for role in ("rgb", "depth", "info")]
    assert main(args + over) == 0
    assert len(Dataset.open(tmp_path / "d")) == 4


@pytest.mark.parametrize("case, message", [
    ("missing", "no info topic /nowhere in it"),
    ("encoding", f"{TOPICS['rgb']}: unsupported image encoding 'yuv422' (expected rgb8 or bgr8)"),
    ("depth-encoding", f"{TOPICS['depth']}: unsupported image encoding '8UC1'"),
    ("not-a-bag", "not a ROS 1 bag, ROS 2 bag or MCAP file that can be read"),
    ("no-file", "no such file or folder"),
])
def test_bad_input_is_one_line(case, message, tmp_path, capsys):
    bag = tmp_path / "b.bag"
    extra = []
    if case == "missing":
        write_ros1(bag)
        extra = ["--info-topic", "/nowhere"]
    elif case == "encoding":
        write_ros1(bag, bad_encoding="yuv422")
    elif case == "depth-encoding":
        write_ros1(bag, depth_enc="8UC1")
    elif case == "not-a-bag":
        bag.write_text("not a bag\n")
    code = main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", *BED_ARGS, *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "d").exists()  # every bag is read through before anything is written


def test_default_topics_mirror_the_drivers():
    from bedtask_drivers.ros.robots import INTERFACES

    for robot, iface in INTERFACES.items():
        assert ROBOT_TOPICS[robot] == {"rgb": iface.camera_rgb, "depth": iface.camera_depth,
                                       "info": iface.camera_info}
