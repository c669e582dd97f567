"""Issue 33, build item 6: ``bedtask ros-sim`` refuses what the robot's controllers refuse (and, as bridge
strictness, what they would silently clip or skip), with joint_trajectory_controller's error codes, and reports
contact of the robot with the bed as a fault.

Goals are sent raw through the ``hsr`` driver's action clients (``driver_script``), so that the bridge, not the
driver's planning, decides; the contact goal is found with the bridge's forward kinematics from where tf says the
robot stands.
"""

from __future__ import annotations

import pytest
from test_ros_drivers import REPO, driver_script, result, simulator

from bedtask_drivers.ros.bridge.fk import RobotModel
from bedtask_drivers.ros.bridge.strict import POSITION_SLACK, BedContact, check_trajectory

ARM = ("arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")


def _hsr():
    return RobotModel((REPO / "drivers/ros/urdf/hsrb.urdf").read_text())


def test_the_checks_name_the_joint_the_value_and_the_limit():
    """Without ROS: each refusal's code and one-line text (joint, value, limit); a goal within the limits passes."""
    limits, here = _hsr().limits, dict.fromkeys(ARM, 0.0)

    def check(points, times=(2.0,), velocities=None, names=ARM, start=10.0):
        vs = velocities or [[] for _ in points]
        return check_trajectory(names, ARM, times, points, vs, here, start, 10.0, limits, 0.02)

    assert check([[0.2, -0.5, 0, 0, 0]]) is None
    code, text = check([[0.8, 0, 0, 0, 0]], times=(10.0,))
    assert code == -1 and "arm_lift_joint" in text and "0.8" in text and "0.69" in text, text
    code, text = check([[0.3, 0, 0, 0, 0]], times=(0.5,))  # 0.6 m/s
    assert code == -1 and "arm_lift_joint" in text and "0.600" in text and "velocity limit 0.2" in text, text
    code, text = check([[0.1, 0, 0, 0, 0]], velocities=[[0.5, 0, 0, 0, 0]])
    assert code == -1 and "declared velocity 0.5" in text and "0.2" in text, text
    code, text = check([[0.1, 0, 0, 0, 0]], start=9.5)
    assert code == -3 and "0.500 s in the past" in text, text
    code, text = check([[0.1, 0, 0, 0, 0]], names=(*ARM[:4], "foo_joint"))
    assert code == -2 and "foo_joint" in text, text
    code, _ = check([[0.1, 0, 0, 0, 0]] * 2, times=(1.0, 1.0))
    assert code == -1
    # a position just past a limit, within the slack, passes (float rounding of a goal at the limit)
    assert check([[0.69 + POSITION_SLACK / 2, 0, 0, 0, 0]], times=(10.0,)) is None


def test_bed_contact_allows_the_blanket_layer_but_not_the_mattress():
    import numpy as np

    model = _hsr()
    contact = BedContact("hsr", 0.91, 0.67, 0.45, tolerance=0.008)
    tip = model.frame_pose({}, "hand_l_finger_tip_frame")[:3, 3]

    def base_for_tip_at(z):  # the base placed so that the left fingertip is at (0, 0, z) in the bed frame
        pose = np.eye(4)
        pose[:3, 3] = np.array([0.0, 0.0, z]) - tip
        return pose

    for z, touching in ((0.46, False), (0.45 - 0.006, False), (0.45 - 0.012, True)):
        found = [c for c in contact.contacts(model, {}, base_for_tip_at(z)) if c.startswith("hand_l_finger_tip")]
        assert bool(found) == touching, (z, found)


STRICT = """
import rospy
from std_msgs.msg import String
d.reset(seed=0, side=Side.BOTTOM)
arm = list(d.iface.arm_joints)
q = d._joints()

def send(points, times, names=arm, stamp=None, velocities=None):
    goal = d._trajectory_goal(names, points, times, stamp, velocities)
    d.arm.send_goal(goal)
    d.arm.wait_for_result(rospy.Duration(30))
    r = d.arm.get_result()
    return [r.error_code, r.error_string]

here = [q[j] for j in arm]
def moved(**change):
    return [change.get(j, q[j]) for j in arm]
out["ok"] = send([moved(arm_lift_joint=q["arm_lift_joint"] + 0.02)], [1.0])
out["position"] = send([moved(arm_lift_joint=0.8)], [10.0])
lift = q["arm_lift_joint"]
out["velocity"] = send([moved(arm_lift_joint=lift - 0.3 if lift > 0.3 else lift + 0.3)], [0.5])  # 0.6 m/s
out["late"] = send([here], [1.0], stamp=d.t.now() - 0.5)
out["unknown"] = send([here[:4] + [0.0]], [1.0], names=arm[:4] + ["foo_joint"])

# the hand into the bed: the arm held out with the hand below the bed top and off the bed, then the omni base
# driving it slowly (0.1 m/s) towards the bed's middle
import numpy as np
from bedtask_drivers.ros.bridge.fk import RobotModel
from bedtask_drivers.ros.transport import planar
model = RobotModel(rospy.get_param("/robot_description"))
T_map_bed = planar(*rospy.get_param("/bedtask/bed_pose"))
T_map_odom = d.t.transform(d.iface.map_frame, "odom", None, 5.0)
T_odom_base = d.t.transform("odom", d.iface.base_frame, None, 5.0)
T_bed_base = np.linalg.inv(T_map_bed) @ T_map_odom @ T_odom_base

# the arm forward with the hand down, below the bed top; the base turns to face the bed's middle, then drives
# towards it, stopping 0.1 m before its own body would touch: the hand, half a metre ahead, goes into the bed
low = moved(arm_lift_joint=0.0, arm_flex_joint=-1.57, arm_roll_joint=0.0, wrist_flex_joint=-1.57)
duration = max(abs(a - b) / (0.5 * model.limits[j].velocity) for j, a, b in zip(arm, low, here)) + 0.5
out["reach"] = send([low], [duration])
q = d._joints()
out["tip"] = [float(v) for v in (T_bed_base @ model.frame_pose(q, "hand_l_finger_tip_frame"))[:3, 3]]
centre = (np.linalg.inv(T_map_odom) @ T_map_bed)[:3, 3]
x, y = T_odom_base[0, 3], T_odom_base[1, 3]
yaw = float(np.arctan2(T_odom_base[1, 0], T_odom_base[0, 0]))
face = float(np.arctan2(centre[1] - y, centre[0] - x))
face = yaw + float(np.arctan2(np.sin(face - yaw), np.cos(face - yaw)))
edge = abs(T_bed_base[1, 3]) - d.bed.width / 2  # the base's distance from the bed's long edge
drive = edge - 0.215 - 0.1
t1 = abs(face - yaw) / 0.3 + 0.5
points = [[x, y, face], [x + drive * np.cos(face), y + drive * np.sin(face), face]]
contact = []
rospy.Subscriber("/bedtask_sim/contact", String, lambda m: contact.append(m.data))
goal = d._trajectory_goal(list(d.iface.base_joints), points, [t1, t1 + drive / 0.1], None)
d.base.send_goal(goal)
d.base.wait_for_result(rospy.Duration(60))
r = d.base.get_result()
out["into_bed"] = [r.error_code, r.error_string]
rospy.sleep(1.0)
out["contact_topic"] = contact
out["after_contact"] = send([low], [2.0])
"""


@pytest.mark.slow
@pytest.mark.timeout(400)
@pytest.mark.usefixtures("cores_to_ourselves")
def test_the_bridge_refuses_goals_past_the_limits_and_reports_contact(roscore, ros_python):
    """Raw arm goals on the simulated HSR: within the limits succeeds (0); past arm_lift_joint's upper limit, or at
    0.6 m/s against its 0.2 m/s, INVALID_GOAL (-1); 0.5 s late, OLD_HEADER_TIMESTAMP (-3); a joint not the arm's,
    INVALID_JOINTS (-2).  A slow base goal that drives the lowered arm into the bed is aborted with
    PATH_TOLERANCE_VIOLATED (-4), "contact: <link> with the bed", published on /bedtask_sim/contact, and the next
    arm goal is refused."""
    with simulator(roscore, "hsr"):
        proc = ros_python(driver_script("hsr", STRICT), env=roscore, timeout=300)
    out = result(proc)
    assert out["ok"][0] == 0, out
    assert out["position"][0] == -1 and "arm_lift_joint" in out["position"][1] and "0.69" in out["position"][1], out
    assert out["velocity"][0] == -1 and "velocity limit 0.2" in out["velocity"][1], out
    assert out["late"][0] == -3, out
    assert out["unknown"][0] == -2 and "foo_joint" in out["unknown"][1], out
    assert out["reach"][0] == 0 and out["tip"][2] < 0.45 - 0.05, out
    code, text = out["into_bed"]
    assert code == -4 and text.startswith("contact: ") and "with the bed" in text, out
    assert out["contact_topic"] and out["contact_topic"][0] == text, out
    assert not text.startswith("contact: the base"), out  # the arm leads (its forearm, at the mattress's side)
    assert out["after_contact"][0] == -4 and "contact" in out["after_contact"][1], out
