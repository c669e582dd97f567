"""The ROS drivers' own path tolerance (:mod:`bedtask_drivers.ros.following`): where a goal puts each joint at
a time, and
the fault for a joint that stays off it (no ROS needed: goals are plain objects with the message's fields)."""

from __future__ import annotations

from types import SimpleNamespace as NS  # noqa: N814 - short, as the messages nest deeply

import pytest

from bedtask.errors import DriverFault
from bedtask_drivers.ros.following import Following, expected, prismatic_joints


def goal(stamp: float, times, positions, joints=("arm_flex_joint", "arm_lift_joint")):
    sec = lambda t: NS(to_sec=lambda: t)  # noqa: E731 - rospy.Time / Duration
    points = [NS(time_from_start=sec(t), positions=list(p)) for t, p in zip(times, positions, strict=True)]
    return NS(trajectory=NS(header=NS(stamp=sec(stamp)), joint_names=list(joints), points=points))


def test_expected_interpolates_from_the_stamp_or_from_when_it_was_sent():
    g = goal(10.0, [0.0, 2.0], [[0.0, 0.1], [1.0, 0.3]])
    assert expected(g, sent_at=9.7, now=9.0) == {"arm_flex_joint": 0.0, "arm_lift_joint": 0.1}  # before its start
    assert expected(g, sent_at=9.7, now=11.0) == pytest.approx({"arm_flex_joint": 0.5, "arm_lift_joint": 0.2})
    assert expected(g, sent_at=9.7, now=20.0) == pytest.approx({"arm_flex_joint": 1.0, "arm_lift_joint": 0.3})
    now = goal(0.0, [0.0, 2.0], [[0.0, 0.1], [1.0, 0.3]])  # stamp 0: "start now", from when it was sent
    assert expected(now, sent_at=5.0, now=6.0)["arm_flex_joint"] == pytest.approx(0.5)


def test_a_joint_off_its_trajectory_for_the_hold_time_is_a_fault_naming_it():
    g = goal(0.0, [0.0, 2.0], [[0.0, 0.1], [1.0, 0.1]])
    f = Following(0.15, 0.04, 0.5, frozenset({"arm_lift_joint"}))
    watched = [("/hsrb/arm_trajectory_controller/follow_joint_trajectory", g, 0.0)]
    stuck = {"arm_flex_joint": 0.0, "arm_lift_joint": 0.1}  # a silent controller: nothing moves
    f.check(watched, stuck, 0.2)  # 0.1 rad behind: within the tolerance
    f.check(watched, stuck, 0.4)  # 0.2 rad off since now
    f.check(watched, stuck, 0.8)  # off for 0.4 s: not yet
    with pytest.raises(DriverFault, match=r"arm_flex_joint is not following its trajectory: 0\.500 rad off it"):
        f.check(watched, stuck, 1.0)


def test_a_joint_back_on_its_trajectory_starts_the_hold_again_and_prismatic_joints_are_in_metres():
    g = goal(0.0, [0.0, 2.0], [[0.0, 0.0], [0.0, 0.2]])
    f = Following(0.15, 0.04, 0.5, frozenset({"arm_lift_joint"}))
    watched = [("arm", g, 0.0)]
    f.check(watched, {"arm_lift_joint": 0.0}, 1.0)  # 0.1 m behind: off (0.04 m) since 1.0
    f.check(watched, {"arm_lift_joint": 0.1}, 1.2)  # back on it (0.12 expected)
    f.check(watched, {"arm_lift_joint": 0.0}, 1.4)  # off again since 1.4
    f.check(watched, {"arm_lift_joint": 0.0}, 1.8)
    with pytest.raises(DriverFault, match=r"arm_lift_joint .* m off it"):
        f.check(watched, {"arm_lift_joint": 0.0}, 1.95)
    Following(0.0, 0.0, 0.5, frozenset()).check(watched, {"arm_lift_joint": 9.0}, 5.0)  # 0: unchecked


def test_only_joints_heard_on_joint_states_are_checked_and_prismatic_joints_come_from_the_urdf():
    g = goal(0.0, [0.0, 1.0], [[0.0], [1.0]], joints=("odom_x",))
    Following(0.15, 0.04, 0.1, frozenset()).check([("base", g, 0.0)], {}, 5.0)  # the base's virtual joint
    urdf = ('<robot name="r"><joint name="lift" type="prismatic"/><joint name="flex" type="revolute"/>'
            '<joint name="f" type="fixed"/></robot>')
    assert prismatic_joints(urdf) == {"lift"}
