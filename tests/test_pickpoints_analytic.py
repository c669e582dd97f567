"""``analytic``: the highest reachable blanket point, from depth alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pickpoint_scenes import (
    BED,
    check_on_sim_tosses,
    empty_bed_observation,
    pixel_of,
    render,
)

from bedtask.coverage import segment_sheet
from bedtask.errors import ConfigError
from bedtask.geometry import Workspace, look_at
from bedtask.pickpoints import STRATEGIES, make_strategy
from bedtask.types import Observation, Side

NEAR_BUMP = (0.10, -0.15, 0.08, 0.05)   # x, y, height, sigma: a hill on the bottom half


@pytest.fixture
def analytic():
    return make_strategy("analytic", {}, bed=BED)


def test_registered():
    assert "analytic" in STRATEGIES
    assert make_strategy("analytic").name == "analytic"


@pytest.mark.parametrize("side", [Side.BOTTOM, Side.TOP])
def test_highest_point_on_the_robots_half(analytic, side):
    # a bump on each half; the one on the far half is higher, but out of reach
    near = (0.10, side.sign * 0.15, 0.08, 0.05)  # x, y, height, sigma
    far = (0.00, -side.sign * 0.15, 0.15, 0.05)
    obs = render(side, bumps=[near, far], noise_seed=1)
    r = analytic.select(obs, side)
    assert r.ok, r.reason
    x, y, z = r.info["xyz"]
    assert np.hypot(x - near[0], y - near[1]) < 0.03
    assert r.info["height"] > 0.06
    assert Workspace(BED, side, margin=0.0, reach_beyond_centre=0.0).contains(r.info["xyz"])
    top_px = pixel_of([near[0], near[1], BED.height + near[2]], obs)
    assert np.hypot(r.point.u - top_px[0], r.point.v - top_px[1]) < 15


def test_the_far_half_counts_with_reach_beyond_the_centre_line(analytic):
    # a bump just past the centre line: unreachable by default, reachable with reach_beyond_centre
    obs = render(Side.BOTTOM, bumps=[(0.0, 0.04, 0.10, 0.02), (0.2, -0.2, 0.04, 0.04)])
    assert analytic.select(obs, "bottom").info["xyz"][1] < 0
    far = make_strategy("analytic", {"reach_beyond_centre": 0.08})
    r = far.select(obs, "bottom")
    assert r.ok and 0 < r.info["xyz"][1] < 0.08 and r.info["height"] > 0.08


def _spike(obs: Observation, u: int, v: int, height: float) -> Observation:
    """``obs`` with one pixel's depth moved to a point ``height`` above the bed top on the same ray."""
    intr, pose = obs.intrinsics, obs.camera_pose
    ray = pose.rotation @ np.array([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])
    depth = obs.depth.copy()
    depth[v, u] = (BED.height + height - pose.position[2]) / ray[2]
    return dataclasses.replace(obs, depth=depth)


def test_a_single_noisy_pixel_does_not_win(analytic):
    obs = render(Side.BOTTOM, bumps=[NEAR_BUMP], noise_seed=2)
    # a return 12 cm above the bed (higher than the 8 cm hill) on a ray that meets the bed near the centre line
    u, v = (int(round(c)) for c in pixel_of([-0.25, -0.02, BED.height], obs))
    spiked = _spike(obs, u, v, 0.12)
    r = analytic.select(spiked, "bottom")
    assert r.ok and np.hypot(r.point.u - u, r.point.v - v) > 30 and r.info["height"] < 0.1
    # without the median filter the spike wins: the filter is what makes it robust
    raw = make_strategy("analytic", {"filter_px": 1}).select(spiked, "bottom")
    assert (raw.point.u, raw.point.v) == (u, v)


@pytest.mark.parametrize("side", [Side.BOTTOM, Side.TOP])
def test_empty_bed_with_sensor_noise_has_no_blanket(analytic, side):
    obs = render(side, noise_seed=3)
    r = analytic.select(obs, side)
    assert r.status == "none" and r.reason.startswith("no blanket points on this side")


def test_a_flat_blanket_has_nothing_to_grab(analytic):
    # a 4 mm thin layer on the whole near half: below min_height everywhere
    obs = render(Side.BOTTOM, flaps=[(-0.455, 0.455, -0.335, 0.0, 0.004)], noise_seed=4)
    assert analytic.select(obs, "bottom").reason.startswith("no blanket points")


def test_nothing_over_the_bed_in_view(analytic):
    obs = render(Side.BOTTOM, pose=look_at([3.0, -3.0, 1.2], [6.0, -6.0, 0.2]))  # looking away at the floor
    assert analytic.select(obs, "bottom").reason.startswith("no blanket points")


@pytest.mark.parametrize("mutate, reason", [
    (lambda o: dataclasses.replace(o, depth=np.full_like(o.depth, np.nan)), "depth has NaN or infinite values"),
    (lambda o: dataclasses.replace(o, depth=np.zeros_like(o.depth)), "depth has no valid returns"),
    (lambda o: dataclasses.replace(o, depth=o.depth[:, :-1]), "malformed observation: depth must be 480x640"),
    (lambda o: dataclasses.replace(o, rgb=o.rgb[..., :2]), "malformed observation: rgb must be 480x640x3"),
    (lambda o: dataclasses.replace(o, depth=o.depth.astype(np.float64)), "malformed observation"),
    (lambda o: "not an observation", "not an Observation: str"),
])
def test_bad_input_gives_a_reason_not_an_exception(analytic, mutate, reason):
    obs = render(Side.BOTTOM, bumps=[NEAR_BUMP])
    r = analytic.select(mutate(obs), "bottom")
    assert r.status == "none" and r.reason.startswith(reason), r.reason


def test_bad_side(analytic):
    r = analytic.select(render(Side.BOTTOM, bumps=[NEAR_BUMP]), "left")
    assert r.status == "none" and "unknown bed side 'left'" in r.reason


def test_some_nan_pixels_are_refused_with_the_reason(analytic):
    obs = render(Side.BOTTOM, bumps=[NEAR_BUMP])
    depth = obs.depth.copy()
    depth[10, 10] = np.nan
    assert analytic.select(dataclasses.replace(obs, depth=depth), "bottom").reason == \
        "depth has NaN or infinite values"


@pytest.mark.parametrize("params, message", [
    ({"min_height": -0.01}, "min_height must be a number in [0"),
    ({"max_height": 0.005}, "max_height must be a number in (0.01"),
    ({"filter_px": 4}, "filter_px must be one of 1, 3, 5"),
    ({"margin": "wide"}, "margin must be a number"),
    ({"min_pixels": 2.5}, "min_pixels must be an integer"),
    ({"highest": True}, "highest"),
])
def test_bad_parameters_are_config_errors(params, message):
    with pytest.raises(ConfigError) as info:
        make_strategy("analytic", params)
    assert message in str(info.value)


# -- simulated observations --------------------------------------------------------------------------------


@pytest.mark.slow
def test_on_simulated_tosses_the_point_is_on_the_blanket_and_the_robots_half(record_property):
    analytic = make_strategy("analytic")

    def check(r, obs):
        u, v = r.point.as_int()
        assert not segment_sheet(obs.rgb)[v, u], "the pick point shows the bare sheet, not the blanket"
        assert Workspace(BED, obs.side, margin=0.0, reach_beyond_centre=0.0).contains(r.info["xyz"])
        assert r.info["height"] > 0.01
        # the highest filtered point is at least as high as (almost) every blanket pixel on the half
        hmap, _ = analytic.height_map(obs, obs.side)
        assert r.info["height"] >= np.percentile(hmap[hmap > 0.01], 99)

    check_on_sim_tosses(analytic, check, record_property)


@pytest.mark.slow
def test_on_the_simulated_empty_bed_there_is_no_blanket():
    empty = empty_bed_observation()
    r = make_strategy("analytic").select(empty, empty.side)
    assert r.status == "none" and r.reason.startswith("no blanket points on this side")
