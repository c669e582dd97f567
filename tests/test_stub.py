"""The scripted stub driver: outcomes, timing, coverage, recorded calls, synthetic images."""

import re
from pathlib import Path

import numpy as np
import pytest

from bedtask.errors import ConfigError, DriverFault, GraspMissed, GraspSlipped, InvalidTarget, TargetUnreachable
from bedtask.geometry import deproject_image, project
from bedtask.manipulator import wait
from bedtask.types import ActionState, GraspResult, Side
from bedtask_drivers.stub import BED_SIDE_RGB, BLANKET_RGB, FLOOR_RGB, SHEET_RGB, StubDriver

BED_H = 0.45
PICK = np.array([0.0, -0.15, 0.46])
TARGET = np.array([0.45, -0.33, 0.47])


def make(**kw):
    d = StubDriver(**kw)
    d.reset(seed=0, side=Side.BOTTOM)
    return d


def poll_states(handle, max_polls=50):
    """States of successive polls until the action ends."""
    states = []
    while len(states) < max_polls:
        states.append(handle.poll().state)
        if states[-1].done:
            return states
    raise AssertionError("action did not end")


def blanket_fraction(obs):
    blanket = np.all(obs.rgb == BLANKET_RGB, axis=-1).sum()
    sheet = np.all(obs.rgb == SHEET_RGB, axis=-1).sum()
    return blanket / (blanket + sheet)


# -- grasp outcomes -------------------------------------------------------------------

def test_success_runs_grasp_polls_then_returns_result(stub):
    h = stub.start_grasp_pull(PICK, TARGET)
    assert poll_states(h) == [ActionState.RUNNING] * 3 + [ActionState.SUCCEEDED]
    res = h.result()
    assert isinstance(res, GraspResult) and not res.slipped
    np.testing.assert_array_equal(res.grasp_point, PICK)
    np.testing.assert_array_equal(res.release_point, TARGET)
    assert res.pulled == pytest.approx(np.linalg.norm(TARGET - PICK))
    assert res.robot_time == 18.0 and stub.robot_time == pytest.approx(18.0)
    assert h.feedback.robot_time == pytest.approx(18.0)
    assert not stub.gripper_closed


def test_phases_and_progress(stub):
    h = stub.start_grasp_pull(PICK, TARGET)
    fbs = [h.poll() for _ in range(3)]
    assert [f.phase for f in fbs] == ["grasp", "pull", "pull"]
    assert [f.progress for f in fbs] == pytest.approx([1 / 3, 2 / 3, 1.0])
    assert [f.robot_time for f in fbs] == pytest.approx([6.0, 12.0, 18.0])


@pytest.mark.parametrize("outcome, exc, running_polls", [
    ("unreachable", TargetUnreachable, 0),
    ("miss", GraspMissed, 1),
    ("fault", DriverFault, 2),  # max(1, 5 // 2)
    ("slip", GraspSlipped, 4),  # max(1, 5 - 1): partway through the pull
])
def test_scripted_failure_arrives_through_the_handle_at_its_poll(outcome, exc, running_polls):
    d = make(outcomes=[outcome], grasp_polls=5)
    h = d.start_grasp_pull(PICK, TARGET)  # never raises at start: the failure is the action's
    assert d.grasps_started == 1
    states = poll_states(h)
    assert states == [ActionState.RUNNING] * running_polls + [ActionState.FAILED]
    assert type(h.error) is exc
    with pytest.raises(exc):
        h.result()
    assert d.robot_time == pytest.approx(18.0 * running_polls / 5)
    assert d.coverage == 0.6 and d.successes == 0
    assert not d.gripper_closed
    assert "release" not in [c[0] for c in d.calls]


def test_outcomes_consumed_in_order_then_last_repeats():
    d = make(outcomes=["miss", "slip", "success"], grasp_polls=1)
    errors = []
    for _ in range(5):
        h = d.start_grasp_pull(PICK, TARGET)
        poll_states(h)
        errors.append(type(h.error).__name__ if h.error else "ok")
    assert errors == ["GraspMissed", "GraspSlipped", "ok", "ok", "ok"]
    assert d.outcomes_drawn == ["miss", "slip", "success", "success", "success"]
    assert d.successes == 3


def test_refused_calls_draw_no_outcome(stub):
    stub.outcome_script = ["miss", "success"]
    with pytest.raises(InvalidTarget, match="pull target"):
        stub.start_grasp_pull(PICK, [np.nan, 0.0, 0.5])
    with pytest.raises(InvalidTarget, match="grasp point"):
        stub.start_grasp_pull([0.0, 0.0], TARGET)
    with pytest.raises(TargetUnreachable, match="from the bottom side"):
        stub.start_grasp_pull(PICK, [0.0, 0.33, 0.5])  # far side
    assert stub.grasps_started == 0 and stub.outcomes_drawn == []
    assert stub.count("grasp_pull") == 0
    with pytest.raises(GraspMissed):
        wait(stub.start_grasp_pull(PICK, TARGET))  # the first scripted outcome is still next


# -- coverage -----------------------------------------------------------------------------

def test_coverage_rises_after_each_success_and_is_capped(stub):
    seen = [stub.observe().info["coverage"]]
    for _ in range(6):
        wait(stub.start_grasp_pull(PICK, TARGET))
        seen.append(stub.observe().info["coverage"])
    assert seen == pytest.approx([0.6, 0.7, 0.8, 0.9, 1.0, 1.0, 1.0])


def test_failures_do_not_change_coverage():
    d = make(outcomes=["slip", "miss", "success"], coverage=[0.3, 0.55])
    for _ in range(2):
        with pytest.raises((GraspSlipped, GraspMissed)):
            wait(d.start_grasp_pull(PICK, TARGET))
        assert d.coverage == 0.3
    assert wait(d.start_grasp_pull(PICK, TARGET)).info["coverage"] == 0.55


def test_top_image_shows_the_scripted_coverage():
    for cov in (0.0, 0.25, 0.6, 1.0):
        top = make(coverage=[cov]).observe_top()
        assert top.side is None and top.info["coverage"] == cov
        assert blanket_fraction(top) == pytest.approx(cov, abs=0.01)
    top = make(coverage=[0.5]).observe_top()
    row = top.rgb[240]
    is_blanket = np.all(row == BLANKET_RGB, axis=-1)
    is_sheet = np.all(row == SHEET_RGB, axis=-1)
    assert np.flatnonzero(is_blanket).max() < np.flatnonzero(is_sheet).min()  # head (blanket) on the left


def test_head_image_blanket_grows_with_coverage():
    fractions = [blanket_fraction(make(coverage=[c]).observe()) for c in (0.2, 0.5, 0.8)]
    assert fractions[0] < fractions[1] < fractions[2]


# -- moves --------------------------------------------------------------------------------

def test_move_side_none_during_then_new_side(stub):
    h = stub.start_move_to_side(Side.TOP)
    assert stub.side is None
    assert h.poll().state is ActionState.RUNNING and stub.side is None
    obs = stub.observe()
    assert obs.side is None
    with pytest.raises(TargetUnreachable, match="no side"):
        stub.start_grasp_pull(PICK, TARGET)
    assert h.poll().state is ActionState.RUNNING and stub.side is None
    assert h.poll().state is ActionState.SUCCEEDED
    assert stub.side is Side.TOP and stub.robot_time == pytest.approx(32.0)
    assert stub.observe().side is Side.TOP
    assert stub.workspace().side is Side.TOP


def test_move_to_current_side_is_instant(stub):
    h = stub.start_move_to_side("bottom")
    assert stub.side is Side.BOTTOM
    assert poll_states(h) == [ActionState.SUCCEEDED]
    assert stub.robot_time == 0.0


def test_move_bad_side_is_invalid_target(stub):
    with pytest.raises(InvalidTarget, match="expected one of: bottom, top"):
        stub.start_move_to_side("left")
    assert stub.side is Side.BOTTOM and stub.moves_started == 0


def test_robot_times_and_polls_are_configurable():
    d = make(robot_times={"move": 10.0, "grasp": 4.0}, move_polls=4, grasp_polls=2)
    assert poll_states(d.start_move_to_side(Side.TOP)) == [ActionState.RUNNING] * 4 + [ActionState.SUCCEEDED]
    assert poll_states(d.start_grasp_pull([0.0, 0.15, 0.46], [0.45, 0.33, 0.47])) == \
        [ActionState.RUNNING] * 2 + [ActionState.SUCCEEDED]
    assert d.robot_time == pytest.approx(14.0)


# -- cancellation ---------------------------------------------------------------------------

def test_cancel_grasp_releases_and_is_recorded(stub):
    h = stub.start_grasp_pull(PICK, TARGET)
    h.poll()
    assert stub.gripper_closed
    h.cancel()
    h.cancel()
    assert h.state is ActionState.CANCELLED
    assert stub.calls[-2:] == [("cancel", "grasp_pull"), ("release",)]
    assert stub.cancelled == 1 and stub.count("release") == 1
    assert not stub.gripper_closed
    assert stub.robot_time == pytest.approx(6.0)  # one of three steps
    assert stub.coverage == 0.6


def test_cancel_move_leaves_robot_at_no_side(stub):
    h = stub.start_move_to_side(Side.TOP)
    h.poll()
    h.cancel()
    assert stub.side is None and stub.calls[-1] == ("cancel", "move_to_side")
    assert stub.robot_time == pytest.approx(16.0)
    wait(stub.start_move_to_side(Side.BOTTOM))
    assert stub.side is Side.BOTTOM


# -- recorded calls, reset ------------------------------------------------------------------------

def test_calls_are_recorded_in_order(stub):
    stub.observe()
    wait(stub.start_grasp_pull(PICK, TARGET))
    wait(stub.start_move_to_side(Side.TOP))
    stub.observe_top()
    stub.release()
    assert stub.calls == [
        ("reset", 0, Side.BOTTOM),
        ("observe",),
        ("grasp_pull", tuple(PICK), tuple(TARGET)),
        ("move", Side.TOP),
        ("observe_top",),
        ("release",),
    ]
    assert stub.calls[3] == ("move", "top")  # Side is a str enum
    assert stub.grasps_started == 1 and stub.moves_started == 1 and stub.count("observe") == 1


def test_reset_restarts_scripts_and_clears_log():
    d = make(outcomes=["success", "miss"])
    wait(d.start_grasp_pull(PICK, TARGET))
    stale = d.start_grasp_pull(PICK, TARGET)
    d.reset(seed=7, side="top")
    assert d.calls == [("reset", 7, Side.TOP)] and d.side is Side.TOP
    assert d.robot_time == 0.0 and d.coverage == 0.6 and d.grasps_started == 0
    assert stale.poll().state is ActionState.FAILED and isinstance(stale.error, DriverFault)
    assert d.robot_time == 0.0
    assert isinstance(wait(d.start_grasp_pull([0.0, 0.15, 0.46], [0.45, 0.33, 0.47])), GraspResult)


def test_not_at_a_side_before_reset():
    d = StubDriver()
    assert d.side is None
    with pytest.raises(TargetUnreachable):
        d.start_grasp_pull(PICK, TARGET)


def test_fail_observe_raises_driver_fault():
    d = make(fail_observe=True)
    with pytest.raises(DriverFault, match="camera"):
        d.observe()
    assert d.calls[-1] == ("observe",)
    d.observe_top().validate()  # the top-down camera is separate
    d.fail_observe = False
    d.observe().validate()


# -- synthetic images -----------------------------------------------------------------------------

def test_head_observation_is_geometrically_consistent(stub):
    obs = stub.observe()
    obs.validate()
    assert obs.robot == "stub" and obs.side is Side.BOTTOM
    assert np.all(obs.depth > 0)
    pts = deproject_image(obs.depth, obs.intrinsics, obs.camera_pose)
    blanket = np.all(obs.rgb == BLANKET_RGB, axis=-1)
    sheet = np.all(obs.rgb == SHEET_RGB, axis=-1)
    floor = np.all(obs.rgb == FLOOR_RGB, axis=-1)
    assert blanket.any() and sheet.any() and floor.any()
    tol = 2e-4  # float32 depth
    assert np.abs(pts[sheet][:, 2] - BED_H).max() < tol
    assert np.abs(pts[floor][:, 2]).max() < tol
    x_edge = -0.455 + 0.6 * 0.91  # the default blanket covers the head end up to 60 % of the length
    b = pts[blanket]
    on_top = np.abs(b[:, 2] - (BED_H + 0.01)) < tol
    on_near_face = np.abs(b[:, 1] + 0.335) < tol  # the slab's 1 cm edge facing the robot
    on_end_face = np.abs(b[:, 0] - x_edge) < tol  # ... and its free end
    assert on_top.mean() > 0.95 and np.all(on_top | on_near_face | on_end_face)
    assert np.all((b[:, 2] > BED_H - tol) & (b[:, 2] < BED_H + 0.01 + tol))
    assert b[:, 0].max() <= x_edge + 1e-3
    assert pts[sheet][:, 0].min() >= x_edge - 1e-3
    assert np.all(np.abs(pts[sheet][:, :2]) <= [0.455 + 1e-3, 0.335 + 1e-3])
    side_face = pts[np.all(obs.rgb == BED_SIDE_RGB, axis=-1)]  # the bed's long side facing the robot
    assert len(side_face) and np.abs(side_face[:, 1] + 0.335).max() < tol
    assert side_face[:, 2].min() > -tol and side_face[:, 2].max() < BED_H + tol


def test_known_points_have_their_colour_and_depth(stub):
    obs = stub.observe()
    for point, colour in [((0.3, -0.1, BED_H), SHEET_RGB), ((-0.3, 0.0, BED_H + 0.01), BLANKET_RGB),
                          ((0.0, 1.5, 0.0), FLOOR_RGB)]:
        uv, z = project(np.array(point), obs.intrinsics, obs.camera_pose)
        u, v = np.round(uv).astype(int)
        assert tuple(obs.rgb[v, u]) == colour
        assert obs.depth[v, u] == pytest.approx(z, abs=0.01)


def test_deproject_round_trips_on_bed_centre(stub):
    obs = stub.observe()
    uv, _ = project(np.array([0.0, 0.0, BED_H]), obs.intrinsics, obs.camera_pose)
    np.testing.assert_allclose(uv, [319.5, 239.5], atol=1e-6)
    p = stub.deproject(obs, *uv)
    assert p[2] == pytest.approx(BED_H + 0.01, abs=1e-3)  # the default blanket covers the centre
    np.testing.assert_allclose(project(p, obs.intrinsics, obs.camera_pose)[0], uv, atol=1e-6)


def test_corner_info_points_at_the_blanket_corner(stub):
    obs = stub.observe()
    corner = np.array(obs.info["corner_xyz"])
    np.testing.assert_allclose(corner, [-0.455 + 0.6 * 0.91, -0.335, BED_H + 0.01])
    u, v = np.round(obs.info["corner_uv"]).astype(int)
    assert 0 <= u < 640 and 0 <= v < 480
    patch = obs.rgb[v - 3: v + 4, u - 3: u + 4].reshape(-1, 3)
    colours = {tuple(c) for c in patch}
    assert BLANKET_RGB in colours and SHEET_RGB in colours  # on the blanket's edge
    wait(stub.start_move_to_side(Side.TOP))
    assert stub.observe().info["corner_xyz"][1] == pytest.approx(0.335)


def test_opposite_side_is_the_horizontal_mirror(stub):
    bottom = stub.observe()
    stub.reset(side=Side.TOP)
    top = stub.observe()
    mismatch = np.any(top.rgb != bottom.rgb[:, ::-1], axis=-1).mean()
    assert mismatch < 0.002
    np.testing.assert_allclose(top.depth, bottom.depth[:, ::-1], atol=1e-4)


def test_observations_are_deterministic_and_independent():
    a, b = make().observe(), make().observe()
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)
    a.depth[:] = 0  # mutating a returned image must not leak into later observations
    d = make()
    d.observe().rgb[:] = 0
    assert d.observe().rgb.any()


def test_image_size():
    obs = make(image_size=(320, 240)).observe()
    obs.validate()
    assert obs.rgb.shape == (240, 320, 3) and obs.intrinsics.width == 320


def test_timestamp_is_robot_time(stub):
    wait(stub.start_grasp_pull(PICK, TARGET))
    assert stub.observe().timestamp == pytest.approx(18.0)


# -- parameter validation ---------------------------------------------------------------------

@pytest.mark.parametrize("kw, match", [
    ({"outcomes": ["success", "explode"]}, "unknown grasp outcome 'explode'; expected one of: success, miss"),
    ({"outcomes": []}, "at least one outcome"),
    ({"coverage": [0.5, 1.5]}, "fractions in"),
    ({"coverage": "abc"}, "fractions in"),
    ({"grasp_polls": 0}, "grasp_polls must be an integer >= 1"),
    ({"move_polls": 1.5}, "move_polls"),
    ({"robot_times": {"walk": 3.0}}, "unknown robot_times key 'walk'"),
    ({"robot_times": {"grasp": -1}}, "positive"),
    ({"image_size": (640,)}, "image_size"),
])
def test_bad_parameters_are_config_errors(kw, match):
    with pytest.raises(ConfigError, match=match):
        StubDriver(**kw)


def test_parameters_are_keyword_only():
    with pytest.raises(TypeError):
        StubDriver(["success"])


def test_the_image_checker_judges_the_stubs_head_frames():
    from bedtask.checkers import make_checker
    from bedtask.types import Side

    checker = make_checker("image", threshold=0.9)
    for coverage, covered in ((0.6, False), (0.95, True)):
        d = StubDriver(coverage=[coverage])
        d.reset(seed=0, side=Side.BOTTOM)
        result = checker.check(d.observe(), Side.BOTTOM, d.bed)
        assert result.value == pytest.approx(coverage, abs=0.03) and result.passed is covered, result


@pytest.mark.parametrize("params, named", [
    ({"coverage": ["0.9"]}, "coverage"),
    ({"coverage": "0.9"}, "coverage"),
    ({"coverage": True}, "coverage"),
    ({"action_timeout": "40"}, "action_timeout"),
    ({"action_timeout": "abc"}, "action_timeout"),
    ({"robot_times": {"move": "32"}}, "robot_times['move']"),
    ({"robot_times": [1, 2]}, "robot_times"),
    ({"fail_observe": "no"}, "fail_observe"),
    ({"image_size": [160.5, 120]}, "image_size"),
    ({"image_size": "160x120"}, "image_size"),
    ({"outcomes": [{"outcome": "success", "gain": "0.2"}]}, "gain"),
])
def test_a_script_value_of_the_wrong_kind_is_refused_naming_it(params, named):
    """What a task file's ``run: drivers: stub:`` gives reaches the stub as YAML read it: a quoted number is a
    string, and is refused, not read as the number it looks like."""
    with pytest.raises(ConfigError, match=re.escape(named)):
        StubDriver(**params)


def test_a_task_files_stub_script_of_the_wrong_kind_is_one_line(tmp_path, capsys):
    import yaml

    from bedtask.cli import main

    doc = yaml.safe_load((Path(__file__).parents[1] / "trees" / "bed_making.yaml").read_text())
    doc["run"]["drivers"] = {"stub": {"coverage": ["0.9"]}}
    task = tmp_path / "task.yaml"
    task.write_text(yaml.safe_dump(doc))
    assert main(["run", str(task), "--driver", "stub", "--rollouts", "1", "--out", str(tmp_path / "out"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "coverage" in err[0] and "'0.9'" in err[0], err
