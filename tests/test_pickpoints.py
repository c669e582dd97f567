"""Pick-point strategies: the interface's guarantees, ``oracle`` and ``random``, the registry."""

from dataclasses import replace

import numpy as np
import pytest

from bedtask.coverage import segment_sheet
from bedtask.errors import ConfigError
from bedtask.geometry import half_top_corners, project
from bedtask.pickpoints import STRATEGIES, PickPointResult, PickPointStrategy, make_strategy
from bedtask.types import PickPoint, Side
from bedtask_drivers.stub import view_step


def test_registry_has_the_simple_strategies_and_suggests_names():
    assert {"oracle", "random"} <= set(STRATEGIES.names())
    with pytest.raises(ConfigError, match=r"did you mean 'oracle'"):
        make_strategy("oracel")
    with pytest.raises(ConfigError, match=r"has no parameter 'seeds' \(accepted: seed, margin_px, min_pixels\)"):
        make_strategy("random", {"seeds": 3})
    with pytest.raises(ConfigError, match="hidden must be .edge., .none. or .pixel."):
        make_strategy("oracle", {"hidden": "maybe"})
    with pytest.raises(ConfigError, match="margin_px must be an integer"):
        make_strategy("random", {"margin_px": "wide"})


def test_result_constructors_and_invariants():
    r = PickPointResult.found(10, 20, score=1.0)
    assert r.ok and r.point == PickPoint(10.0, 20.0) and r.to_dict() == {"status": "found", "u": 10.0, "v": 20.0,
                                                                          "info": {"score": 1.0}}
    n = PickPointResult.none("corner hidden")
    assert not n.ok and n.point is None and n.to_dict() == {"status": "none", "reason": "corner hidden"}
    assert PickPointResult.pending("waiting for a click").status == "pending"
    with pytest.raises(ValueError):
        PickPointResult("found")
    with pytest.raises(ValueError):
        PickPointResult("maybe")


class _Raises(PickPointStrategy):
    name = "raises"

    def propose(self, obs, side):
        raise RuntimeError("boom")


class _Outside(PickPointStrategy):
    name = "outside"

    def propose(self, obs, side):
        return PickPoint(5000.0, 3.0)


class _Bare(PickPointStrategy):
    def propose(self, obs, side):
        return PickPoint(1.0, 2.0)


def test_a_strategy_never_raises(stub):
    obs = stub.observe()
    r = _Raises().select(obs, Side.BOTTOM)
    assert r.status == "none" and r.reason == "strategy error: RuntimeError: boom"
    r = _Outside().select(obs, "bottom")
    assert r.status == "none" and "outside the 640x480 image" in r.reason
    assert _Bare().select(obs, "bottom").point == PickPoint(1.0, 2.0)
    assert _Bare().select(obs, "left").reason.startswith("bad side")
    assert _Bare().select("not an observation", "bottom").reason == "not an Observation: str"


@pytest.mark.parametrize("name", ["oracle", "random"])
@pytest.mark.parametrize("bad", ["nan_depth", "zero_depth", "wrong_shape", "wrong_dtype"])
def test_bad_input_gives_none_with_a_reason(stub, name, bad):
    obs = stub.observe()
    if bad == "nan_depth":
        obs.depth[:] = np.nan
    elif bad == "zero_depth":
        obs.depth[:] = 0
    elif bad == "wrong_shape":
        obs = replace(obs, rgb=obs.rgb[:100])
    else:
        obs = replace(obs, depth=obs.depth.astype(np.float64))
    strategy = make_strategy(name)
    if name == "oracle" and bad in ("nan_depth", "zero_depth"):
        # the oracle answers from the stub's corner pixel whatever the depth (the grasp-pull then refuses it)
        assert strategy.select(obs, Side.BOTTOM).status == "found"
        return
    r = strategy.select(obs, Side.BOTTOM)
    assert r.status == "none" and r.reason
    assert any(w in r.reason for w in ("NaN", "no valid returns", "malformed"))


def test_default_start_poll_cancel(stub):
    s = make_strategy("oracle")
    assert s.poll().status == "none"  # before start
    s.start(stub.observe(), Side.BOTTOM)
    assert s.poll().ok and s.poll().info == {"corner": 0}
    s.cancel()
    assert s.poll().reason == "poll() before start()"


# ---------------------------------------------------------------- oracle


#: two points on the bottom half of the bed top, within the bottom side's reach
NEAR_POINTS = [[-0.2, -0.25, 0.45], [0.25, -0.15, 0.45]]


def _truth(obs, visible, nearest=0, points=NEAR_POINTS):
    """Simulator-like truth for the stub's image: corners at ``points`` and the pixels they project to."""
    uv = [[round(float(c), 1) for c in project(np.array(p), obs.intrinsics, obs.camera_pose)[0]] for p in points]
    return {"xyz": [list(p) for p in points], "uv": uv, "visible": visible, "nearest": nearest}


def test_oracle_reads_simulator_truth(stub):
    obs = stub.observe()
    obs.info = {"truth": _truth(obs, [True, True], nearest=1)}
    r = make_strategy("oracle").select(obs, Side.BOTTOM)
    assert r.ok and [r.point.u, r.point.v] == obs.info["truth"]["uv"][1] and r.info["corner"] == 1


def test_oracle_refuses_a_pixel_whose_grasp_point_is_out_of_reach(stub):
    """A corner within reach whose pixel the depth rule turns into a point out of reach (it sees what lies
    behind the corner) gives way to the reachable blanket nearest it."""
    obs = stub.observe()
    obs.info = {"truth": _truth(obs, [True, True], nearest=1)}
    u, v = (int(round(c)) for c in obs.info["truth"]["uv"][1])
    obs.depth[v - 10: v + 11, u - 10: u + 11] = 3.0  # the floor far behind
    r = make_strategy("oracle").select(obs, Side.BOTTOM)
    assert r.ok and r.info["out_of_reach"] and (r.point.u, r.point.v) != (u, v)
    assert stub.workspace(Side.BOTTOM).contains(stub.deproject(obs, r.point.u, r.point.v))


def test_oracle_leaves_a_pixel_without_depth_to_the_grasp_pull(stub):
    """No valid depth around the corner's pixel: the oracle still answers the corner (the grasp-pull then
    refuses it with "no valid depth"), instead of calling a corner within reach out of reach."""
    obs = stub.observe()
    obs.info = {"truth": _truth(obs, [True, True], nearest=1)}
    u, v = (int(round(c)) for c in obs.info["truth"]["uv"][1])
    obs.depth[v - 10: v + 11, u - 10: u + 11] = 0.0
    r = make_strategy("oracle").select(obs, Side.BOTTOM)
    assert r.ok and [r.point.u, r.point.v] == obs.info["truth"]["uv"][1] and "out_of_reach" not in r.info


def test_oracle_hidden_corner_and_fallback(stub):
    obs = stub.observe()
    obs.info = {"truth": _truth(obs, [True, False], nearest=1)}
    uv = obs.info["truth"]["uv"]
    assert make_strategy("oracle", {"hidden": "none"}).select(obs, Side.BOTTOM).reason == "corner hidden"
    r = make_strategy("oracle", {"fallback": True}).select(obs, Side.BOTTOM)
    assert r.ok and r.point.u == uv[0][0] and r.info == {"corner": 0, "fallback": True}
    r = make_strategy("oracle").select(obs, Side.BOTTOM)  # default: the hidden corner's pixel
    assert r.ok and r.point.u == uv[1][0] and r.info == {"corner": 1, "hidden": True}
    obs.info = {"truth": _truth(obs, [False], points=NEAR_POINTS[:1])}
    assert make_strategy("oracle", {"fallback": True, "hidden": "none"}).select(obs, Side.BOTTOM).reason == \
        "corner hidden"


def test_oracle_without_truth_and_with_malformed_truth(stub):
    obs = stub.observe()
    obs.info = {}
    assert make_strategy("oracle").select(obs, Side.BOTTOM).reason == "no simulator truth"
    obs.info = {"truth": {"uv": "nonsense"}}
    assert make_strategy("oracle").select(obs, Side.BOTTOM).reason.startswith("no simulator truth (malformed")


def test_oracle_on_the_stub_uses_its_corner_pixel(stub):
    obs = stub.observe()
    r = make_strategy("oracle").select(obs, Side.BOTTOM)
    assert r.ok and (r.point.u, r.point.v) == pytest.approx(obs.info["corner_uv"])
    stub.view_script = [view_step({"corner": "hidden"})]  # the blanket's corner hidden from the head camera
    assert make_strategy("oracle").select(stub.observe(), Side.BOTTOM).reason == "corner hidden"


# ---------------------------------------------------------------- random


def test_random_picks_blanket_pixels_on_the_near_half(stub):
    obs = stub.observe()
    s = make_strategy("random", bed=stub.bed)
    s.reset(seed=3)
    picks = [s.select(obs, Side.BOTTOM) for _ in range(30)]
    assert all(p.ok for p in picks)
    sheet = segment_sheet(obs.rgb)
    uv, _ = project(half_top_corners(stub.bed, Side.BOTTOM), obs.intrinsics, obs.camera_pose)
    import cv2

    for p in picks:
        u, v = p.point.as_int()
        assert not sheet[v, u] and obs.depth[v, u] > 0
        assert cv2.pointPolygonTest(uv.astype(np.float32), (float(u), float(v)), False) >= 0
        x = stub.deproject(obs, u, v)
        assert x[1] <= 0.01 and abs(x[0]) <= stub.bed.length / 2  # the bottom (near) half of the bed
    assert len({p.point for p in picks}) > 20  # they spread


def test_random_is_seeded(stub):
    obs = stub.observe()
    a, b = make_strategy("random"), make_strategy("random")
    a.reset(7)
    b.reset(7)
    assert [a.select(obs, "bottom").point for _ in range(5)] == [b.select(obs, "bottom").point for _ in range(5)]
    b.reset(8)
    a.reset(7)
    assert a.select(obs, "bottom").point != b.select(obs, "bottom").point
    c = make_strategy("random", {"seed": 1})
    c.reset(7)
    a.reset(7)
    assert a.select(obs, "bottom").point != c.select(obs, "bottom").point


def test_random_without_blanket_on_the_near_half(stub):
    obs = stub.observe()
    obs.rgb[:] = (30, 40, 110)  # all sheet
    r = make_strategy("random").select(obs, Side.BOTTOM)
    assert r.status == "none" and r.reason == "no blanket pixels on this side"
