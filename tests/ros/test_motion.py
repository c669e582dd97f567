"""bedtask_drivers.ros.motion without ROS: ruckig-timed paths within the URDF's limits at a speed scale, from
the measured
state, ending at the goal; goals past the limits refused; the scale validated."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ruckig")

from bedtask.errors import ConfigError, TargetUnreachable  # noqa: E402
from bedtask_drivers.ros.motion import (  # noqa: E402
    DEFAULT_SPEED_SCALE,
    check_path,
    check_scale,
    limits_from_urdf,
    parameterise,
    point_to_point,
)
from bedtask_drivers.ros.robots import FETCH_INTERFACE, HSR_INTERFACE  # noqa: E402

URDF = {"hsr": "drivers/ros/urdf/hsrb.urdf", "fetch": "drivers/ros/urdf/fetch.urdf"}


def _limits(robot):
    from pathlib import Path

    return limits_from_urdf((Path(__file__).resolve().parents[2] / URDF[robot]).read_text())


def _assert_within(path, limits, scale):
    joints = path.joints
    v = np.array([limits[j].velocity * scale for j in joints])
    a = np.array([limits[j].acceleration * scale for j in joints])
    lo = np.array([limits[j].lower for j in joints])
    hi = np.array([limits[j].upper for j in joints])
    q, qd, t = path.positions, path.velocities, path.times
    assert np.all(np.diff(t) > 0)
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
    assert np.all(np.abs(qd) <= v * (1 + 1e-6) + 1e-9)
    dt = np.diff(t)[:, None]
    assert np.all(np.abs(np.diff(q, axis=0)) / dt <= v * (1 + 1e-6) + 1e-9)  # finite differences too
    assert np.all(np.abs(np.diff(qd, axis=0)) / dt <= a * (1 + 1e-6) + 1e-9)
    assert check_path(path, limits, scale) == []


def test_limits_come_from_the_urdf():
    hsr, fetch = _limits("hsr"), _limits("fetch")
    assert hsr["arm_lift_joint"].velocity == 0.2 and hsr["arm_lift_joint"].upper == 0.69
    assert hsr["head_pan_joint"].velocity == 1.0 and hsr["hand_motor_joint"].velocity == 1.0
    assert fetch["torso_lift_joint"].velocity == 0.1 and fetch["shoulder_pan_joint"].velocity == 1.256
    assert fetch["forearm_roll_joint"].lower == -np.inf  # continuous
    assert all(hsr[j].acceleration > 0 and hsr[j].jerk > 0 for j in HSR_INTERFACE.arm_joints)
    assert {"odom_x", "odom_y", "odom_t"} <= set(hsr)


@pytest.mark.parametrize("scale", [DEFAULT_SPEED_SCALE, 1.0, 0.2])
def test_the_head_turn_of_the_finding_stays_within_its_limits(scale):
    lim = _limits("hsr")
    path = point_to_point(HSR_INTERFACE.head_joints, [0.0, 0.0], [-1.571, -0.6], lim, scale)
    _assert_within(path, lim, scale)
    assert path.duration >= 1.571 / (1.0 * scale)
    np.testing.assert_allclose(path.positions[0], [0.0, 0.0])
    np.testing.assert_allclose(path.velocities[0], 0.0)
    np.testing.assert_allclose(path.positions[-1], [-1.571, -0.6])
    np.testing.assert_allclose(path.velocities[-1], 0.0)


@pytest.mark.parametrize("robot", ["hsr", "fetch"])
def test_a_path_through_waypoints_starts_at_the_measured_state_and_ends_at_the_goal(robot):
    lim = _limits(robot)
    joints = (HSR_INTERFACE if robot == "hsr" else FETCH_INTERFACE).arm_joints
    rng = np.random.default_rng(0)
    lo = np.array([max(lim[j].lower, -2.0) for j in joints])
    hi = np.array([min(lim[j].upper, 2.0) for j in joints])
    start = lo + 0.3 * (hi - lo)
    waypoints = [start] + [lo + (hi - lo) * rng.uniform(0.2, 0.8, len(joints)) for _ in range(4)]
    planned = [0.1, 5.0, 0.1, 0.1]  # one segment planned slower than the limits need: kept
    path = parameterise(joints, waypoints, lim, 0.5, planned)
    _assert_within(path, lim, 0.5)
    np.testing.assert_allclose(path.positions[0], start)
    np.testing.assert_allclose(path.velocities[0], 0.0)
    np.testing.assert_allclose(path.positions[-1], waypoints[-1])
    np.testing.assert_allclose(path.velocities[-1], 0.0)
    # every waypoint is passed through, at rest
    for w in waypoints:
        assert np.min(np.max(np.abs(path.positions - w), axis=1)) < 1e-9
    assert path.duration >= sum(planned)


def test_a_slow_plan_is_kept_and_a_fast_one_is_slowed_to_the_limits():
    lim = _limits("hsr")
    fast = point_to_point(["arm_lift_joint"], [0.0], [0.2], lim, 0.5, min_duration=0.1)
    assert fast.duration >= 0.2 / 0.1  # 0.2 m at 0.1 m/s at the least
    slow = point_to_point(["arm_lift_joint"], [0.0], [0.01], lim, 0.5, min_duration=3.0)
    assert slow.duration == pytest.approx(3.0, abs=1e-6)


def test_a_goal_outside_the_position_limits_is_refused_with_one_line():
    lim = _limits("hsr")
    with pytest.raises(TargetUnreachable) as exc:
        point_to_point(["arm_lift_joint"], [0.1], [0.8], lim)
    assert "arm_lift_joint" in str(exc.value) and "\n" not in str(exc.value)
    # a measured start resting a hair past a stop is where the robot is: it may move away from it
    path = point_to_point(["arm_lift_joint"], [-0.005], [0.1], lim)
    assert path.positions[-1][0] == pytest.approx(0.1)


def test_a_continuous_joint_has_no_position_limit():
    lim = _limits("fetch")
    path = point_to_point(["forearm_roll_joint"], [0.0], [7.0], lim, 0.5)
    _assert_within(path, lim, 0.5)


@pytest.mark.parametrize("bad", [0, -0.1, 1.5, "fast", True, None])
def test_the_speed_scale_is_validated(bad):
    with pytest.raises(ConfigError, match="speed_scale"):
        check_scale(bad)
    with pytest.raises(ConfigError):
        point_to_point(["arm_lift_joint"], [0.0], [0.1], _limits("hsr"), bad)


def test_check_path_reports_what_a_hand_timed_trajectory_breaks():
    from bedtask_drivers.ros.motion import TimedPath

    lim = _limits("hsr")
    bad = TimedPath(("head_pan_joint",), np.array([0.0, 0.5]), np.array([[0.0], [-1.571]]), np.zeros((2, 1)))
    (why,) = check_path(bad, lim, 0.5)
    assert "head_pan_joint" in why


def test_the_speed_scale_is_a_driver_parameter_checked_when_the_run_is_read():
    assert HSR_INTERFACE.speed_scale == DEFAULT_SPEED_SCALE
    assert HSR_INTERFACE.with_overrides({"speed_scale": 0.8}).speed_scale == 0.8
    for bad in (0, 1.2, "slow"):
        with pytest.raises(ConfigError, match="speed_scale"):
            FETCH_INTERFACE.with_overrides({"speed_scale": bad})
