"""Coverage checkers: the head-camera image heuristic and simulator truth."""

import numpy as np
import pytest

from bedtask.checkers import CHECKERS, make_checker
from bedtask.errors import ConfigError
from bedtask.geometry import look_at
from bedtask.types import BedGeometry, CameraIntrinsics, Observation, Side
from drivers.stub import render_scene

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
