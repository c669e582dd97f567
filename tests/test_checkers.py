"""Coverage checkers: the head-camera image heuristic, simulator truth and the success network."""

import math

import numpy as np
import pytest
from learning_data import tiny_checkpoint

from bedtask.checkers import CHECKERS, make_checker
from bedtask.errors import ConfigError
from bedtask.geometry import look_at
from bedtask.types import BedGeometry, CameraIntrinsics, Observation, Side
from bedtask_drivers.stub import render_scene

BED = BedGeometry()


def _head_obs(coverage: float, side: Side = Side.BOTTOM) -> Observation:
    """A synthetic head view (the stub's scene) from far enough back to see the whole near half."""
    intr = CameraIntrinsics.from_fovy(640, 480, 45.0)
    pose = look_at([0.0, side.sign * 1.0, 1.3], [0.0, side.sign * 0.1, BED.height])
    rgb, depth = render_scene(BED, coverage, intr, pose)
    return Observation(rgb, depth, intr, pose, "test", side, 0.0, info={"coverage": coverage})


def test_registry():
    assert {"image", "truth"} <= set(CHECKERS.names())
    with pytest.raises(ConfigError, match="did you mean 'image'"):
        make_checker("imag")
    with pytest.raises(ConfigError, match=r"threshold must be a coverage fraction in \[0, 1\]"):
        make_checker("image", threshold=1.5)


@pytest.mark.parametrize("coverage", [0.3, 0.6, 0.95])
@pytest.mark.parametrize("side", [Side.BOTTOM, Side.TOP])
def test_image_checker_measures_the_near_half(coverage, side):
    r = make_checker("image", threshold=0.9).check(_head_obs(coverage, side), side, BED)
    assert r.value == pytest.approx(coverage, abs=0.03)
    assert r.passed is (coverage >= 0.9)


def test_image_checker_reports_an_unmeasurable_view():
    obs = _head_obs(0.6)
    obs.camera_pose = look_at([0.0, -0.5, 0.6], [0.0, 0.0, BED.height])  # too close: the near half is cut off
    r = make_checker("image").check(obs, Side.BOTTOM, BED)
    assert not r.passed and r.value is None and r.reason.startswith("cannot measure coverage: bed not in view")


def test_truth_checker():
    obs = _head_obs(0.7)
    assert make_checker("truth", threshold=0.7).check(obs, Side.BOTTOM, BED).passed
    obs.info = {"truth": {"side_coverage": 0.5}}
    r = make_checker("truth", threshold=0.7).check(obs, "bottom", BED)
    assert (r.passed, r.value) == (False, 0.5)
    obs.info = {}
    r = make_checker("truth").check(obs, "bottom", BED)
    assert r.value is None and "no simulator truth" in r.reason
    assert r.to_dict()["passed"] is False and np.isfinite(r.to_dict()["threshold"])


# --------------------------------------------------------------------------- learned (the success network)

@pytest.fixture(scope="module")
def success_models(tmp_path_factory):
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    d = tmp_path_factory.mktemp("success")
    yield {logit: tiny_checkpoint(d / f"success_{logit:+.1f}.pt", "success", (logit,)) for logit in (-1.0, 0.0, 2.0)}
    torch.set_num_threads(n)


@pytest.mark.parametrize("logit", [-1.0, 0.0, 2.0])
def test_learned_checker_reports_the_networks_probability(success_models, logit):
    obs = _head_obs(0.6)
    checker = make_checker("learned", model=str(success_models[logit]))
    assert checker.threshold == 0.5 and checker.name == "learned"
    p = 1.0 / (1.0 + math.exp(-logit))  # sigmoid(logit); 0.5 exactly counts as covered
    for side in (Side.BOTTOM, Side.TOP):
        r = checker.check(obs, side, BED)
        assert r.value == pytest.approx(p, abs=1e-5) and r.reason == ""
        assert r.passed is (p >= 0.5)
        assert r.info["model"] == success_models[logit].name and r.info["ms"] >= 0
    strict = make_checker("learned", model=str(success_models[logit]), threshold=0.8)
    assert strict.check(obs, Side.BOTTOM, BED).passed is (p >= 0.8)
    assert strict.check(obs, Side.BOTTOM, BED).to_dict()["info"]["model"].endswith(".pt")


def test_learned_checker_bad_input_is_a_failed_check(success_models):
    checker = make_checker("learned", model=str(success_models[2.0]))
    obs = _head_obs(0.6)
    obs.depth = obs.depth.copy()
    obs.depth[5, 5] = np.nan
    r = checker.check(obs, Side.BOTTOM, BED)
    assert not r.passed and r.value is None and r.reason == "cannot measure coverage: depth has NaN or infinite values"
    obs.depth = np.zeros_like(obs.depth)
    assert checker.check(obs, Side.BOTTOM, BED).reason == "cannot measure coverage: depth has no valid returns"
    obs.depth = np.ones((240, 320), np.float32)
    r = checker.check(obs, Side.BOTTOM, BED)
    assert not r.passed and r.reason.startswith("cannot measure coverage: depth must be 480x640 float32")
    small = Observation(np.zeros((240, 320, 3), np.uint8), np.ones((240, 320), np.float32),
                        CameraIntrinsics.from_fovy(320, 240, 45.0), obs.camera_pose, "test", Side.BOTTOM, 0.0)
    r = checker.check(small, Side.BOTTOM, BED)
    assert not r.passed and "trained on 640x480 depth images, got 320x240" in r.reason
    assert checker.check(None, Side.BOTTOM, BED).reason == "cannot measure coverage: not an Observation: NoneType"


def test_learned_checker_bad_checkpoints_name_the_file(tmp_path):
    grasp = tiny_checkpoint(tmp_path / "grasp.pt", "grasp", (0.0, 0.0))
    with pytest.raises(ConfigError, match=r"grasp\.pt is a grasp network, not a success network"):
        make_checker("learned", model=str(grasp))
    with pytest.raises(ConfigError, match=r"missing\.pt does not exist"):
        make_checker("learned", model=str(tmp_path / "missing.pt"))
    (tmp_path / "junk.pt").write_text("junk")
    with pytest.raises(ConfigError, match=r"junk\.pt cannot be read"):
        make_checker("learned", model=str(tmp_path / "junk.pt"))
    with pytest.raises(ConfigError, match=r"has no parameter 'modle'"):
        make_checker("learned", modle=str(grasp))
    with pytest.raises(ConfigError, match=r"threshold must be"):
        make_checker("learned", model=str(grasp), threshold=2)
    with pytest.raises(ConfigError, match=r"^coverage checker 'learned': threads must be an integer >= 1, got 0$"):
        make_checker("learned", model=str(grasp), threads=0)
    assert "learned" in CHECKERS.names()


def test_learned_checker_infers_on_its_own_threads_and_restores_them(success_models, monkeypatch):
    import torch

    checker = make_checker("learned", model=str(success_models[2.0]))
    assert checker.threads == 1 and "threads=1" in repr(checker)
    seen = []
    forward = checker.model.predict_covered
    monkeypatch.setattr(checker.model, "predict_covered",
                        lambda d: (seen.append(torch.get_num_threads()), forward(d))[1])
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert checker.check(_head_obs(0.6), Side.BOTTOM, BED).passed
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_checkers_describe_their_value_against_the_threshold(success_models):
    assert make_checker("truth", threshold=0.9).describe(0.851) == "85.1% < 90%"
    learned = make_checker("learned", model=str(success_models[0.0]))
    assert learned.describe(0.12) == "P(covered) 0.12 < 0.50" and learned.describe(0.5) == "P(covered) 0.50 >= 0.50"
