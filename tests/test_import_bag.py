"""`bedtask import-bag`: bags written here with rosbags' writers (ROS 1, ROS 2 sqlite3 and mcap, a lone MCAP
file) from frames made here -- a white blanket on the bed with a red mark drawn at a known pixel, its depth --
imported into a dataset that `bedtask verify` passes, every frame accounted for."""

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
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from bedtask.cli import main  # noqa: E402
from bedtask.geometry import project  # noqa: E402
from bedtask.learning.bags import ROBOT_TOPICS, STANDING_CAMERA, ImportConfig  # noqa: E402
from bedtask.learning.dataset import Dataset  # noqa: E402
from bedtask.types import BedGeometry, CameraIntrinsics  # noqa: E402

W, H = 320, 240
INTR = CameraIntrinsics.from_fovy(W, H, 45.0)
BED = BedGeometry()
TOPICS = ROBOT_TOPICS["hsr"]
#: bed-frame points of the mark in the marked frames: on the HSR's (bottom) half of the bed top
MARKS = [(0.30, -0.30), (-0.20, -0.25), (0.50, -0.15)]


def _scene(mark_xy):
    """``(rgb, depth metres, mark pixel or None)``: the bed top seen by the HSR's head camera standing at the
    bottom side, a white blanket on it, the red mark (a disc of 5 px) at the bed point ``mark_xy``."""
    pose = ImportConfig(robot="hsr").camera_pose(BED)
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
    """The three message types of one ROS version, built from its rosbags type store."""

    def __init__(self, store):
        self.ts = get_typestore(store)
        self.ros1 = store == Stores.ROS1_NOETIC
        self.T = self.ts.types

    def header(self, t):
        time_t, header_t = self.T["builtin_interfaces/msg/Time"], self.T["std_msgs/msg/Header"]
        stamp = time_t(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return header_t(seq=0, stamp=stamp, frame_id="head_rgbd_sensor") if self.ros1 else \
            header_t(stamp=stamp, frame_id="head_rgbd_sensor")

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


def _messages(rgb_enc, depth_enc, msgs: _Msgs, bad_encoding=None):
    """``(topic, msgtype, time ns, message)`` of a recording: three marked frames, one without a mark, and one
    depth frame 1.5 s from any colour frame; the depth stamps 10 ms after their colour frame's."""
    out, marks = [], []
    for i, xy in enumerate([*MARKS, None, "unpaired"]):
        t = 100.0 + i
        rgb, depth, mark = _scene(None if xy == "unpaired" else xy)
        if xy != "unpaired":
            out.append((TOPICS["rgb"], t, msgs.image(t, rgb, bad_encoding or rgb_enc)))
            marks.append(mark)
        td = t + (0.5 if xy == "unpaired" else 0.01)
        out.append((TOPICS["depth"], td, msgs.image(td, depth, depth_enc)))
        out.append((TOPICS["info"], t, msgs.info(t)))
    return out, marks


def write_ros1(path: Path, rgb_enc="rgb8", depth_enc="16UC1", **kw):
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
    assert main(["import-bag", *(str(p) for p, _ in bags.values()), "--out", str(out), "--robot", "hsr"]) == 0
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
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr"]) == 0
    cap = capsys.readouterr()
    assert "4 frames written" in cap.out and "3 labelled, 1 unlabelled (1 no red mark in the image)" in cap.out
    assert "1 depth frames unpaired" in cap.out
    assert "depth frame 4 (stamp 104.500) is unpaired" in cap.err
    # importing the same bag again is refused; another bag is added
    assert main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr"]) == 2
    assert "already holds rollout hsr-toss1" in capsys.readouterr().err
    assert main(["import-bag", str(bags["sqlite3"][0]), "--out", str(tmp_path / "d"), "--robot", "hsr"]) == 0
    assert len(Dataset.open(tmp_path / "d")) == 8


def test_topics_can_be_overridden(bags, tmp_path, capsys):
    bag, _ = bags["ros1"]
    args = ["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "fetch"]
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
    code = main(["import-bag", str(bag), "--out", str(tmp_path / "d"), "--robot", "hsr", *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "d").exists()  # every bag is read through before anything is written


def test_default_topics_and_camera_mirror_the_drivers():
    from drivers.ros.robots import INTERFACES
    from drivers.sim.robots import FETCH, HSR

    for robot, iface in INTERFACES.items():
        assert ROBOT_TOPICS[robot] == {"rgb": iface.camera_rgb, "depth": iface.camera_depth,
                                       "info": iface.camera_info}
    for spec in (HSR, FETCH):
        assert STANDING_CAMERA[spec.name] == (spec.camera_height, spec.camera_standoff, spec.look_at_y)
