"""``harris``: Harris corners on the depth image, the one nearest the robot side's bottom right."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pickpoint_scenes import BED, check_on_sim_tosses, empty_bed_observation, render

from bedtask.errors import ConfigError
from bedtask.geometry import deproject_pixel, look_at
from bedtask.pickpoints import STRATEGIES, make_strategy
from bedtask.types import Side

#: a 5 cm high rectangular flap of cloth: head end x = -0.2, foot end x = 0.15
FLAP = (-0.20, 0.15, -0.20, 0.10, 0.05)


def flap_for(side: Side) -> tuple:
    """:data:`FLAP` mirrored so that it lies the same way relative to a robot at ``side``."""
    x0, x1, y0, y1, h = FLAP
    return FLAP if side is Side.BOTTOM else (x0, x1, -y1, -y0, h)


def chosen_point(r, obs):
    u, v = r.point.as_int()
    return deproject_pixel(u, v, float(obs.depth[v, u]), obs.intrinsics, obs.camera_pose)


@pytest.fixture
def harris():
    return make_strategy("harris", {}, bed=BED)


def test_registered_with_the_papers_detector_settings(harris):
    assert "harris" in STRATEGIES and harris.name == "harris"
    assert (harris.block_size, harris.ksize, harris.k) == (2, 1, 0.001)
    assert make_strategy("harris", {"k": 0.04}).k == 0.04  # the authors' code


@pytest.mark.parametrize("noise", [None, 5])
@pytest.mark.parametrize("side", [Side.BOTTOM, Side.TOP])
def test_picks_the_flaps_corner_at_the_foot_end(harris, side, noise):
    # seen from either side the foot end of the bed is the free end: from the bottom it is on the image's
    # right, from the top (a mirrored view) on its left; the corner chosen must be at the flap's foot end
    obs = render(side, flaps=[flap_for(side)], noise_seed=noise)
    r = harris.select(obs, side)
    assert r.ok, r.reason
    x, y, z = chosen_point(r, obs)
    assert abs(x - FLAP[1]) < 0.03, f"chose x = {x:.3f}, not the foot end"
    assert BED.contains_xy(x, y) and z > BED.height - 0.01
    # and it is the candidate closest to the anchor corner of the image
    mask, _ = harris.candidates(obs, side)
    vs, us = np.nonzero(mask)
    au = obs.intrinsics.width - 1 if side is Side.BOTTOM else 0
    d = np.hypot(us - au, vs - (obs.intrinsics.height - 1))
    assert np.hypot(r.point.u - au, r.point.v - (obs.intrinsics.height - 1)) == pytest.approx(d.min())


def test_the_top_side_needs_the_mirrored_anchor():
    obs = render(Side.TOP, flaps=[flap_for(Side.TOP)])
    wrong = make_strategy("harris", {"anchor": "bottom-right"}).select(obs, "top")
    assert abs(chosen_point(wrong, obs)[0] - FLAP[0]) < 0.03  # the head end: the fixed end of the blanket
    foot = make_strategy("harris", {"anchor": "foot-corner"}).select(obs, "top")
    assert abs(chosen_point(foot, obs)[0] - FLAP[1]) < 0.05


@pytest.mark.parametrize("camera", [(1.20, 0.60, 0.0), (1.30, 0.70, -0.03)], ids=["hsr", "fetch"])
@pytest.mark.parametrize("side", [Side.BOTTOM, Side.TOP])
def test_no_corner_on_an_empty_bed_with_sensor_noise(harris, side, camera):
    height, standoff, look_y = camera
    s = side.sign
    pose = look_at([0.0, s * (BED.width / 2 + standoff), height], [0.0, s * look_y, BED.height])
    obs = render(side, pose=pose, noise_seed=7)
    r = harris.select(obs, side)
    assert r.status == "none" and r.reason == "no corner", r
    # the absolute floor (min_step) is what silences the noise: without it the noise has "corners"
    assert make_strategy("harris", {"min_step": 0.0}).select(obs, side).ok


def test_preprocessing_is_the_papers(harris):
    depth = np.array([[0.0, 0.7, 1.4, 1.5]], np.float32)
    img = make_strategy("harris", {"fill_holes": False}).preprocess(depth)
    assert img.dtype == np.float32
    np.testing.assert_allclose(img, [[0.0, 127.5, 255.0, 0.0]], atol=1e-4)  # beyond 1.4 m -> 0, 0..1.4 -> 0..255
    filled = harris.preprocess(np.array([[0.7, 0.0, 0.7]] * 3, np.float32))
    assert filled[1, 1] == pytest.approx(127.5, abs=1.0)  # a sensor hole is filled, not a corner
    with pytest.raises(ValueError, match="no depth within 1.4 m"):
        harris.preprocess(np.full((4, 4), 2.0, np.float32))


def test_everything_beyond_max_depth_is_no_corner(harris):
    obs = render(Side.BOTTOM, flaps=[FLAP])
    r = make_strategy("harris", {"max_depth": 0.6}).select(obs, "bottom")
    assert r.status == "none" and r.reason.startswith("no depth within 0.6 m")


def test_corners_off_the_bed_do_not_count(harris):
    obs = render(Side.BOTTOM, pose=look_at([3.0, -3.0, 1.2], [4.0, -4.0, 0.0]))  # only floor in view
    assert harris.select(obs, "bottom").reason in ("no corner", "no depth within 1.4 m")


@pytest.mark.parametrize("mutate, reason", [
    (lambda o: dataclasses.replace(o, depth=np.full_like(o.depth, np.nan)), "depth has NaN or infinite values"),
    (lambda o: dataclasses.replace(o, depth=np.zeros_like(o.depth)), "depth has no valid returns"),
    (lambda o: dataclasses.replace(o, depth=o.depth[::2, ::2]), "malformed observation: depth must be 480x640"),
    (lambda o: None, "not an Observation: NoneType"),
])
def test_bad_input_gives_a_reason_not_an_exception(harris, mutate, reason):
    r = harris.select(mutate(render(Side.BOTTOM, flaps=[FLAP])), "bottom")
    assert r.status == "none" and r.reason.startswith(reason), r.reason


@pytest.mark.parametrize("params, message", [
    ({"ksize": 2}, "ksize must be one of 1, 3, 5, 7"),
    ({"block_size": 0}, "block_size must be an integer >= 1"),
    ({"k": -0.1}, "k must be a number in [0"),
    ({"threshold": 0}, "threshold must be a number in (0"),
    ({"anchor": "top-left"}, "anchor must be one of auto, bottom-right, bottom-left, foot-corner"),
    ({"fill_holes": "yes"}, "fill_holes must be true or false"),
])
def test_bad_parameters_are_config_errors(params, message):
    with pytest.raises(ConfigError) as info:
        make_strategy("harris", params)
    assert message in str(info.value)


# -- simulated observations --------------------------------------------------------------------------------


@pytest.mark.slow  # four tosses of the simulated blanket, as the analytic strategy's test
def test_on_simulated_tosses_corners_lie_on_the_bed_surface(record_property):
    def check(r, obs):
        x, y, z = chosen_point(r, obs)
        assert BED.contains_xy(x, y, -0.03) and z >= BED.height - 0.01

    check_on_sim_tosses(make_strategy("harris"), check, record_property)


@pytest.mark.slow  # the simulated tosses' observations (shared, computed once per process)
def test_no_corner_on_the_simulated_empty_bed():
    empty = empty_bed_observation()
    r = make_strategy("harris").select(empty, empty.side)
    assert r.status == "none" and r.reason == "no corner"
    # the bed's own outline and the headboard are corners, but not corners *on* the bed surface
    assert make_strategy("harris", {"margin": 0.05}).select(empty, empty.side).ok

