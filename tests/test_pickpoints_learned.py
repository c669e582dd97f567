"""``learned``: the grasp network's pick point, with tiny random-weight checkpoints (not the shipped models)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from learning_data import tiny_checkpoint as _tiny_checkpoint
from pickpoint_scenes import BED, pixel_of, render

from bedtask.errors import ConfigError
from bedtask.geometry import Workspace, grasp_point_from_depth
from bedtask.learning.extractor import ExtractorSpec
from bedtask.pickpoints import STRATEGIES, make_strategy
from bedtask.types import CameraIntrinsics, Observation, Side

SMALL = ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1), stem_width=8)
TARGET = (0.1, -0.2)                                           # normalised (u/640 - 0.5, v/480 - 0.5)
TARGET_PX = ((TARGET[0] + 0.5) * 640, (TARGET[1] + 0.5) * 480)  # (384, 144)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_checkpoint(path: Path, kind: str = "grasp", bias=TARGET) -> Path:
    return _tiny_checkpoint(path, kind, bias)


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("models")
    return {
        "grasp": tiny_checkpoint(d / "grasp.pt"),
        "outside": tiny_checkpoint(d / "outside.pt", bias=(0.7, -0.9)),  # (768, -192): right of and above the image
        "success": tiny_checkpoint(d / "success.pt", kind="success", bias=(0.0,)),
    }


@pytest.fixture(scope="module")
def scene() -> Observation:
    return render(Side.BOTTOM, bumps=[(0.1, -0.15, 0.08, 0.05)])


@pytest.fixture
def learned(models):
    return make_strategy("learned", {"model": str(models["grasp"])}, bed=BED)


def test_registered(learned, models):
    assert "learned" in STRATEGIES
    assert learned.name == "learned" and learned.clip is True and learned.threads == 1
    assert learned.reach == "nearest" and learned.snap == 120.0
    assert learned.model_path == models["grasp"] and "grasp.pt" in repr(learned)


@pytest.mark.parametrize("side", [Side.BOTTOM, Side.TOP])
def test_the_point_is_what_the_network_says(models, side):
    obs = render(side)  # an empty bed; the point lies on its far half, which reach: ignore leaves alone
    r = make_strategy("learned", {"model": str(models["grasp"]), "reach": "ignore"}, bed=BED).select(obs, side)
    assert r.ok, r.reason
    assert (r.point.u, r.point.v) == pytest.approx(TARGET_PX, abs=1e-3)  # no per-side flipping
    assert r.info["model"] == "grasp.pt"
    assert r.info["raw"] == pytest.approx(list(TARGET_PX), abs=0.01)
    assert r.info["ms"] >= 0
    assert r.to_dict()["info"]["model"] == "grasp.pt"


def test_inference_threads_are_restored(models, scene):
    s = make_strategy("learned", {"model": str(models["grasp"]), "threads": 2})
    before = torch.get_num_threads()
    assert s.select(scene, "bottom").ok
    assert torch.get_num_threads() == before


def test_clip(models, scene):
    clipped = make_strategy("learned", {"model": str(models["outside"]), "reach": "ignore"}).select(scene, "bottom")
    assert clipped.ok and (clipped.point.u, clipped.point.v) == (639.0, 0.0)
    assert clipped.info["raw"] == pytest.approx([768.0, -192.0], abs=0.01)
    raw = make_strategy("learned", {"model": str(models["outside"]), "clip": False}).select(scene, "bottom")
    assert raw.status == "none" and "outside the 640x480 image" in raw.reason
    assert raw.info["raw"] == pytest.approx([768.0, -192.0], abs=0.01)


def test_bad_input_is_a_reason_never_an_exception(learned, scene):
    nan = dataclasses.replace(scene, depth=scene.depth.copy())
    nan.depth[100, 100] = np.nan
    assert learned.select(nan, "bottom").reason == "depth has NaN or infinite values"
    zero = dataclasses.replace(scene, depth=np.zeros_like(scene.depth))
    assert learned.select(zero, "bottom").reason == "depth has no valid returns"
    wrong = dataclasses.replace(scene, depth=scene.depth[:, :320].copy())
    r = learned.select(wrong, "bottom")
    assert r.status == "none" and r.reason.startswith("malformed observation: depth must be 480x640 float32")
    assert learned.select(None, "bottom").reason == "not an Observation: NoneType"
    assert learned.select(scene, "left").reason.startswith("bad side")


def test_a_camera_of_another_size_is_refused(learned):
    intr = CameraIntrinsics.from_fovy(320, 240, 45.0)
    obs = Observation(np.zeros((240, 320, 3), np.uint8), np.full((240, 320), 1.0, np.float32), intr,
                      render(Side.BOTTOM).camera_pose, "test", Side.BOTTOM, 0.0)
    r = learned.select(obs, "bottom")
    assert r.status == "none"
    assert r.reason == "the grasp network grasp.pt was trained on 640x480 depth images, got 320x240"


def test_bad_checkpoints_name_the_file(models, tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(ConfigError, match=r"nope\.pt does not exist"):
        make_strategy("learned", {"model": str(missing)})
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file at all")
    with pytest.raises(ConfigError, match=r"garbage\.pt cannot be read"):
        make_strategy("learned", {"model": str(garbage)})
    with pytest.raises(ConfigError, match=r"success\.pt is a success network, not a grasp network"):
        make_strategy("learned", {"model": str(models["success"])})
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(ConfigError, match=r"foreign\.pt is not a bedtask network"):
        make_strategy("learned", {"model": str(foreign)})


def test_parameters_are_checked(models):
    m = str(models["grasp"])
    accepted = r"\(accepted: model, clip, threads, snap, min_height, reach\)"
    with pytest.raises(ConfigError, match=r"has no parameter 'modle' " + accepted):
        make_strategy("learned", {"modle": m})
    with pytest.raises(ConfigError, match="learned: clip must be true or false"):
        make_strategy("learned", {"model": m, "clip": "yes"})
    with pytest.raises(ConfigError, match="learned: threads must be an integer >= 1"):
        make_strategy("learned", {"model": m, "threads": 0})
    with pytest.raises(ConfigError, match="learned: model must be the path"):
        make_strategy("learned", {"model": 3})
    with pytest.raises(ConfigError, match=r"has no parameter 'mirror'"):
        make_strategy("learned", {"model": m, "mirror": True})  # a removed option
    with pytest.raises(ConfigError, match="learned: reach must be one of nearest, ignore"):
        make_strategy("learned", {"model": m, "reach": "closest"})
    assert make_strategy("learned", {"model": models["grasp"]}).model_path == models["grasp"]


def test_a_checkpoint_recording_the_removed_mirror_option_is_refused(models, tmp_path):
    ckpt = torch.load(models["grasp"], weights_only=True)
    ckpt["mirror"] = True
    old = tmp_path / "mirrored.pt"
    torch.save(ckpt, old)
    with pytest.raises(ConfigError, match=r"^pick-point strategy 'learned': .*mirrored\.pt .*records mirror: true, "
                                          r"an option this version no longer has[^\n]*$"):
        make_strategy("learned", {"model": str(old)})


def test_importing_the_strategies_does_not_import_torch():
    code = ("import sys, bedtask.pickpoints, bedtask.pickpoints.learned, bedtask.checkers; "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_a_prediction_off_the_blanket_snaps_to_the_nearest_blanket_pixel(tmp_path):
    # a flap of blanket on the near half; the network answers 40 px to the left of it, on bare sheet
    obs = render(Side.BOTTOM, flaps=[(0.05, 0.20, -0.25, -0.10, 0.04)])
    fu, fv = pixel_of(np.array([0.05, -0.175, BED.height + 0.04]), obs)  # the flap's head-side edge
    u, v = fu - 40.0, fv
    ckpt = tiny_checkpoint(tmp_path / "off.pt", bias=(u / 640 - 0.5, v / 480 - 0.5))
    snapped = make_strategy("learned", {"model": str(ckpt)}).select(obs, Side.BOTTOM)
    assert snapped.ok and snapped.info["snapped"] > 20
    pts = obs.depth[int(snapped.point.v), int(snapped.point.u)]
    assert pts > 0 and abs(snapped.point.v - v) < 20 and snapped.point.u > u + 20
    raw = make_strategy("learned", {"model": str(ckpt), "snap": 0}).select(obs, Side.BOTTOM)
    assert raw.ok and "snapped" not in raw.info and abs(raw.point.u - u) < 0.5 and abs(raw.point.v - v) < 0.5


def _answering(tmp_path, uv) -> str:
    """A tiny checkpoint whose network answers the pixel ``uv``."""
    u, v = uv
    return str(tiny_checkpoint(tmp_path / "at.pt", bias=(u / 640 - 0.5, v / 480 - 0.5)))


def test_a_point_out_of_reach_becomes_the_nearest_blanket_within_reach(tmp_path):
    """From the bottom side (reach: y up to 5 cm past the centre line) the network answers a point on the far
    half, on a flap of blanket that crosses the centre line: the grasp goes to the reachable part of the flap
    nearest to it, not to the driver, which would refuse it (and the next attempt would repeat it)."""
    obs = render(Side.BOTTOM, flaps=[(-0.10, 0.10, -0.15, 0.30, 0.04)])
    far = np.array([0.0, 0.25, BED.height + 0.04])
    ckpt = _answering(tmp_path, pixel_of(far, obs))
    ws = Workspace(BED, Side.BOTTOM)
    r = make_strategy("learned", {"model": ckpt, "snap": 0}, bed=BED).select(obs, Side.BOTTOM)
    assert r.ok and r.info["out_of_reach"] is True
    grasp = grasp_point_from_depth(obs, r.point.u, r.point.v)
    assert ws.contains(grasp) and grasp[2] > BED.height + 0.03  # on the flap, within reach
    assert 0.20 < r.info["distance_to_point"] < 0.30 and abs(grasp[0]) < 0.1
    left = make_strategy("learned", {"model": ckpt, "snap": 0, "reach": "ignore"}, bed=BED).select(obs, Side.BOTTOM)
    assert left.ok and "out_of_reach" not in left.info
    assert not ws.contains(grasp_point_from_depth(obs, left.point.u, left.point.v))


def test_a_point_within_reach_is_left_alone(tmp_path):
    obs = render(Side.BOTTOM, flaps=[(-0.10, 0.10, -0.15, 0.30, 0.04)])
    uv = pixel_of(np.array([0.0, -0.10, BED.height + 0.04]), obs)
    r = make_strategy("learned", {"model": _answering(tmp_path, uv)}, bed=BED).select(obs, Side.BOTTOM)
    assert r.ok and "out_of_reach" not in r.info and "snapped" not in r.info
    assert abs(r.point.u - uv[0]) <= 0.5 + 1e-3 and abs(r.point.v - uv[1]) <= 0.5 + 1e-3  # its whole pixel
    assert float(r.point.u).is_integer() and float(r.point.v).is_integer()


def test_reach_is_the_robots(tmp_path):
    """A point 6.5 cm past the centre line: out of the HSR's reach (5 cm, the default), within the Fetch's
    (8 cm, the driver's ``reach_beyond_centre``, which the run passes to its strategy)."""
    obs = render(Side.BOTTOM, flaps=[(-0.10, 0.10, -0.15, 0.30, 0.04)])
    uv = pixel_of(np.array([0.0, 0.065, BED.height + 0.04]), obs)
    ckpt = _answering(tmp_path, uv)
    hsr = make_strategy("learned", {"model": ckpt, "snap": 0}, bed=BED).select(obs, Side.BOTTOM)
    assert hsr.ok and hsr.info["out_of_reach"] is True
    fetch = make_strategy("learned", {"model": ckpt, "snap": 0}, bed=BED, robot_reach=0.08).select(obs, Side.BOTTOM)
    assert fetch.ok and "out_of_reach" not in fetch.info
    assert abs(fetch.point.u - uv[0]) <= 0.5 + 1e-3 and abs(fetch.point.v - uv[1]) <= 0.5 + 1e-3  # a whole pixel
    assert float(fetch.point.u).is_integer() and float(fetch.point.v).is_integer()


def test_out_of_reach_with_no_blanket_within_reach_is_none(tmp_path):
    obs = render(Side.BOTTOM, flaps=[(-0.10, 0.10, 0.15, 0.30, 0.04)])  # all the blanket on the far half
    ckpt = _answering(tmp_path, pixel_of(np.array([0.0, 0.25, BED.height + 0.04]), obs))
    r = make_strategy("learned", {"model": ckpt}, bed=BED).select(obs, Side.BOTTOM)
    assert r.status == "none" and r.reason == "the network's point is out of reach and no blanket is within reach"
    assert r.info["out_of_reach"] is True


def test_an_rgb_network_is_fed_the_rgb_image_and_says_so(tmp_path, scene, monkeypatch):
    rgb = make_strategy("learned", {"model": str(_tiny_checkpoint(tmp_path / "rgb.pt", bias=TARGET, input="rgb")),
                                    "reach": "ignore", "snap": 0}, bed=BED)
    depth = make_strategy("learned", {"model": str(tiny_checkpoint(tmp_path / "depth.pt")), "reach": "ignore",
                                      "snap": 0}, bed=BED)
    assert rgb.model.input == "rgb" and depth.model.input == "depth"
    r = rgb.select(scene, Side.BOTTOM)  # the real forward pass, on the RGB image
    assert r.ok and (r.point.u, r.point.v) == pytest.approx(TARGET_PX, abs=1e-3)
    assert r.info["input"] == "rgb" and r.info["model"] == "rgb.pt"
    d = depth.select(scene, Side.BOTTOM)
    assert d.ok and "input" not in d.info  # a depth network's record is as it was
    fed = {}
    for name, s in (("rgb", rgb), ("depth", depth)):
        forward = s.model.predict_points
        monkeypatch.setattr(s.model, "predict_points", lambda images, f=forward, n=name: fed.setdefault(n, images)
                            and f(images))
        assert s.select(scene, Side.BOTTOM).ok
    assert fed["rgb"][0] is scene.rgb and fed["depth"][0] is scene.depth


def test_an_rgb_network_still_needs_the_depth_image_and_refuses_another_camera(tmp_path, scene):
    s = make_strategy("learned", {"model": str(_tiny_checkpoint(tmp_path / "rgb.pt", input="rgb"))}, bed=BED)
    zero = dataclasses.replace(scene, depth=np.zeros_like(scene.depth))  # snapping and reach use depth
    assert s.select(zero, "bottom").reason == "depth has no valid returns"
    with pytest.raises(ConfigError, match="trained on 640x480 RGB images; this camera's are 320x240"):
        s.check_camera((320, 240))
