"""The red-mark labeller, the dataset format and `bedtask collect` (resumable, kill-safe, deterministic)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from learning_data import INTR, POSE, frame, make_dataset

from bedtask.errors import ConfigError
from bedtask.learning.collect import CollectConfig, collect, label_report, rollout_side
from bedtask.learning.dataset import COLUMNS, MANIFEST, Dataset
from bedtask.learning.dataset_writer import ManifestWriter
from bedtask.learning.labels import label_from_rgb, red_mask
from bedtask.types import BedGeometry, Observation, Side


def _obs(rgb, depth, side=Side.BOTTOM):
    return Observation(rgb=rgb, depth=depth, intrinsics=INTR, camera_pose=POSE, robot="hsr", side=side, timestamp=0)


# ----------------------------------------------------------------------------- labeller


def test_red_mask_finds_red_not_white_or_blue():
    img = np.zeros((10, 30, 3), np.uint8)
    img[:, :10] = (200, 25, 30)      # the mark
    img[:, 10:20] = (236, 236, 230)  # the blanket
    img[:, 20:] = (30, 40, 140)      # the sheet
    m = red_mask(img)
    assert m[:, :10].all() and not m[:, 10:].any()
    with pytest.raises(ValueError, match="uint8"):
        red_mask(img.astype(np.float32))


def test_label_is_the_centroid_of_the_mark():
    rgb, depth = frame(400.0, 300.0, 0.7, np.random.default_rng(0))
    lab = label_from_rgb(_obs(rgb, depth), Side.BOTTOM, BedGeometry(), reach_beyond_centre=1.0, margin=1.0)
    assert lab.found
    assert abs(lab.u - 400) < 1.0 and abs(lab.v - 300) < 1.0


def test_label_picks_the_mark_nearest_the_robot_and_reports_none_without_one():
    rgb, depth = frame(400.0, 300.0, 0.7, np.random.default_rng(0))
    cv2.circle(rgb, (300, 120), 7, (200, 25, 30), -1)  # a second mark, farther up the image = farther away
    lab = label_from_rgb(_obs(rgb, depth), Side.BOTTOM, BedGeometry(), reach_beyond_centre=1.0, margin=1.0)
    assert lab.found and abs(lab.v - 300) < 1.0 and len(lab.candidates) == 2
    plain = np.full_like(rgb, 236)
    none = label_from_rgb(_obs(plain, depth), Side.BOTTOM)
    assert not none.found and "no red mark" in none.reason


def test_two_marks_as_near_as_each_other_are_ambiguous_and_left_unlabelled():
    def label(second_u):  # on flat depth, a second mark on the same row: 7 mm (18 px) or 18 mm (40 px) farther
        rgb, depth = frame(400.0, 300.0, 0.7, np.random.default_rng(0), blank_depth=True)
        cv2.circle(rgb, (second_u, 300), 7, (200, 25, 30), -1)
        return label_from_rgb(_obs(rgb, depth), Side.BOTTOM, BedGeometry(), reach_beyond_centre=1.0, margin=1.0)

    near = label(418)
    assert not near.found and near.reason.startswith("ambiguous: two red marks") and len(near.candidates) == 2
    far = label(440)
    assert far.found and abs(far.u - 400) < 1.0


def test_label_ignores_marks_off_the_robots_half():
    rgb, depth = frame(400.0, 300.0, 0.7, np.random.default_rng(0))
    # from the top side, every point of this scene (y < 0) is on the far half
    lab = label_from_rgb(_obs(rgb, depth, Side.TOP), Side.TOP, BedGeometry(), reach_beyond_centre=0.0)
    assert not lab.found and "half" in lab.reason


@pytest.mark.slow
def test_label_of_a_simulated_frame_is_near_the_true_corner():
    from bedtask_drivers.sim.robots import SimHSR

    errors = []
    with SimHSR() as robot:
        for seed in range(5):
            robot.reset(seed=seed, side=Side.BOTTOM)
            obs = robot.observe()
            truth = obs.info["truth"]
            lab = label_from_rgb(obs, Side.BOTTOM, robot.bed, reach_beyond_centre=robot.reach_beyond_centre)
            tu, tv = truth["uv"][truth["nearest"]]
            errors.append(float(np.hypot(lab.u - tu, lab.v - tv)) if lab.found else np.inf)
    # the mark's centroid sits ~1.3 cm inside the corner; a corner right on the reach limit (seed 0: 4.5 cm
    # past the centre line, the mark just beyond 5 cm) may go unlabelled
    assert sum(e < 20 for e in errors) >= 4, errors


# ----------------------------------------------------------------------------- dataset format


def test_dataset_round_trip(tmp_path):
    make_dataset(tmp_path, rollouts=3, frames=2, robots=("hsr",))
    ds = Dataset.open(tmp_path)
    assert len(ds) == 6 and ds.rollouts() == ["hsr-00000", "hsr-00001", "hsr-00002"]
    s = ds.samples[0]
    assert s.label is not None and s.truth is not None and s.size == (640, 480)
    d = s.depth()
    assert d.dtype == np.float32 and d.shape == (480, 640) and abs(float(d.max()) - 1.35) < 0.01
    obs = s.observation()
    obs.validate()
    assert np.allclose(obs.camera_pose.rotation, POSE.rotation, atol=1e-5)
    assert np.allclose(ds.groups(), [0, 0, 1, 1, 2, 2])
    assert len(ds.filter(labelled=True)) == 5  # the last frame of rollout 0 has no label


def test_manifest_writer_repairs_a_torn_row_and_refuses_a_foreign_file(tmp_path):
    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    path = tmp_path / MANIFEST
    with open(path, "a") as f:
        f.write("hsr-00009_p00,hsr,wh")  # a write killed half-way
    assert len(Dataset.open(tmp_path)) == 4  # a reader skips it
    ManifestWriter(tmp_path).close()  # a writer cuts it off
    assert path.read_text().endswith("\n") and len(Dataset.open(tmp_path)) == 4
    other = tmp_path / "other"
    other.mkdir()
    (other / MANIFEST).write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ConfigError, match="not a bedtask manifest"):
        ManifestWriter(other)
    with pytest.raises(ConfigError, match="not a bedtask manifest"):
        Dataset.open(other)
    with pytest.raises(ConfigError, match="no manifest.csv"):
        Dataset.open(tmp_path / "missing")


def test_manifest_columns_are_documented():
    import bedtask.learning.dataset as mod

    for col in ("sample", "robot", "blanket", "seed", "rollout", "pull", "label_u", "true_u", "covered"):
        assert col in COLUMNS and col in mod.__doc__ + "".join(COLUMNS)


# ----------------------------------------------------------------------------- collection


def test_collect_config_is_validated():
    with pytest.raises(ConfigError, match="unknown robot"):
        CollectConfig(robots=("pr2",)).validate()
    with pytest.raises(ConfigError, match="per_robot"):
        CollectConfig(per_robot=0).validate()
    with pytest.raises(ConfigError, match="fraction"):
        CollectConfig(fraction=(0.8, 0.2)).validate()


def test_rollout_sides_are_balanced_and_fixed_by_seed():
    sides = [rollout_side(s) for s in range(200)]
    assert 70 < sum(s is Side.BOTTOM for s in sides) < 130
    assert sides == [rollout_side(s) for s in range(200)]


def _rows(root: Path) -> list[str]:
    return (root / MANIFEST).read_text().splitlines()[1:]


@pytest.mark.slow
def test_collect_resumes_to_the_same_samples_as_one_run(tmp_path):
    cfg = dict(robots=("hsr",), pulls=2, seed=3)
    one = tmp_path / "one"
    collect(one, CollectConfig(per_robot=5, **cfg), quiet=True)
    two = tmp_path / "two"
    collect(two, CollectConfig(per_robot=2, **cfg), quiet=True)  # stops inside the first rollout
    out = collect(two, CollectConfig(per_robot=5, **cfg), quiet=True)
    assert out["new"] == 3 and out["samples"] == 5
    assert _rows(one) == _rows(two)  # the same rows, image paths, labels and truth
    ds = Dataset.open(two)
    assert [s.id for s in ds] == ["hsr-00003_p00", "hsr-00003_p01", "hsr-00003_p02", "hsr-00004_p00",
                                  "hsr-00004_p01"]
    for a, b in zip(Dataset.open(one), ds, strict=True):
        assert np.array_equal(a.depth(), b.depth()) and np.array_equal(a.rgb(), b.rgb())
    rep = label_report(ds)
    assert rep["all"]["samples"] == 5 and rep["all"]["labelled"] >= 3
    assert rep["all"]["error_px_median"] < 20
    with pytest.raises(ConfigError, match="pulls"):
        collect(two, CollectConfig(per_robot=6, robots=("hsr",), pulls=3, seed=3), quiet=True)


@pytest.mark.slow
@pytest.mark.usefixtures("cores_to_ourselves")  # its collection keeps both cores busy (Ray workers)
def test_killing_collect_loses_at_most_the_sample_being_written(tmp_path):
    root = tmp_path / "data"
    cmd = [sys.executable, "-m", "bedtask.cli", "collect", "--out", str(root), "--robots", "hsr",
           "--per-robot", "40", "--pulls", "3", "--quiet"]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        if (root / MANIFEST).exists() and len(_rows(root)) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    time.sleep(1.0)  # the orphaned worker notices and stops
    ds = Dataset.open(root)
    n = len(ds)
    assert n >= 3
    for s in ds:  # every row's images are whole
        assert s.depth().shape == (480, 640) and s.rgb().shape == (480, 640, 3)
    time.sleep(2.0)
    assert len(Dataset.open(root)) == n  # nothing is still writing
    out = collect(root, CollectConfig(robots=("hsr",), per_robot=n + 2, pulls=3), quiet=True)
    ids = [s.id for s in Dataset.open(root)]
    assert out["samples"] == n + 2 and len(set(ids)) == len(ids)


# ----------------------------------------------------------------------------- relabelling


def test_relabel_rewrites_only_the_labels_and_keeps_the_old_manifest(tmp_path):
    from bedtask.learning.collect import relabel

    make_dataset(tmp_path, rollouts=4, frames=2, robots=("hsr",))
    old_text = (tmp_path / MANIFEST).read_text()
    before = Dataset.open(tmp_path)
    assert before.samples[1].label is None  # written without a label, though its mark is in the image

    dry = relabel(tmp_path, dry_run=True)
    assert dry["changed"] == 1 and dry["before"]["found"] == 7 and dry["after"]["found"] == 8
    assert (tmp_path / MANIFEST).read_text() == old_text and not list(tmp_path.glob("manifest-before-*"))

    out = relabel(tmp_path)
    after = Dataset.open(tmp_path)
    assert [s.id for s in after] == [s.id for s in before]
    lab = after.samples[1].label
    tu, tv = before.samples[1].truth  # the fixture's truth is the mark's centre + (1, -1) px
    assert lab is not None and np.hypot(lab[0] - tu + 1, lab[1] - tv - 1) < 1.5
    for a, b in zip(before, after, strict=True):  # everything but the label columns is kept
        keep = [k for k in COLUMNS if not k.startswith("label_")]
        assert [a.row[k] for k in keep] == [b.row[k] for k in keep]
    assert Path(out["backup"]).read_text() == old_text
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["labeller"]["margin"] == 0.10 and meta["relabelled"][0]["changed"] == 1
    assert json.loads((tmp_path / "labels.json").read_text())["all"]["labelled"] == 8
    assert relabel(tmp_path)["changed"] == 0  # the same labeller again changes nothing


def test_label_counts_a_corner_draped_over_the_beds_edge_but_not_one_far_beyond_it():
    bed = BedGeometry()
    rgb, depth = frame(400.0, 300.0, 0.7, np.random.default_rng(0))
    obs = _obs(rgb, depth)
    y = label_from_rgb(obs, Side.BOTTOM, bed, reach_beyond_centre=1.0, margin=1.0).candidates[0]["xyz"][1]
    # shift the bed so that the mark lies 6 cm beyond its near edge: inside the 10 cm margin, not inside 3 cm
    shifted = BedGeometry(width=2 * (abs(y) - 0.06), length=bed.length, height=bed.height)
    assert label_from_rgb(obs, Side.BOTTOM, shifted, reach_beyond_centre=1.0).found
    assert not label_from_rgb(obs, Side.BOTTOM, shifted, reach_beyond_centre=1.0, margin=0.03).found
    far = BedGeometry(width=2 * (abs(y) - 0.15), length=bed.length, height=bed.height)
    assert not label_from_rgb(obs, Side.BOTTOM, far, reach_beyond_centre=1.0).found
