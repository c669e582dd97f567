"""Issue 33, findings 4-6, through a real ROS master against ``bedtask ros-sim`` (each node in a subprocess):

- trajectory goals stamped so that none starts in the past when it reaches the controller (the bridge rejects a
  late start, as strictly as a joint_trajectory_controller drops the points already past);
- the operator's reset over ROS confirmed by a message that arrives after each prompt, every time;
- the Fetch gripper's ``max_effort`` in newtons, enough to hold the cloth through a pull: checked on the Fetch's
  shared run of the paper's tree (test_ros_drivers' ``test_the_fetch_gripper_holds_the_cloth_through_its_pulls``).
"""

from __future__ import annotations

import pytest
from test_ros_drivers import driver_script, result, simulator

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400), pytest.mark.usefixtures("cores_to_ourselves")]

#: wrap every action client of the driver ``d`` so that a goal reaches its server this long after the driver
#: stamped it (the delivery delay of a loaded robot network)
DELAY = """
import time
DELAY = 0.1
def _late(client):
    send = client.send_goal
    def late_send(goal, *a, **k):
        time.sleep(DELAY)
        return send(goal, *a, **k)
    client.send_goal = late_send
for _c in {d.arm, d.head, d.base, d.grip, d.grip_open} - {None}:
    _late(_c)
"""


def test_goals_delivered_late_still_start_in_the_future(roscore, ros_python):
    """Each kind of trajectory goal the HSR driver sends (head and arm postures, a whole-body arm + base motion,
    the hand opening now) reaches the strict bridge 0.1 s after the driver stamped it, and none starts in the
    past; a goal stamped in the past is rejected with OLD_HEADER_TIMESTAMP."""
    with simulator(roscore, "hsr"):
        body = DELAY + """
d.reset(seed=0, side=Side.BOTTOM)  # the look posture: head (and arm) goals
wait(d._timed("open", d._open_gripper("open", (0.0, 1.0))))  # the hand opening now
root = d._grasp_stand(Side.BOTTOM)
q = d._q_in(root)
q2 = dict(q); q2["arm_lift_joint"] = q["arm_lift_joint"] + 0.02; q2["odom_x"] = q["odom_x"] + 0.01
clients, names, dur = d._send_motion([q, q2], [0.0, 0.6], root)  # a whole-body motion: arm and base together
wait(d._timed("move", d._await(clients, names, dur, "move")))
out["ok"] = True
# the bridge's strictness itself: a goal stamped 0.5 s ago is refused with the controller's error code
import rospy
from control_msgs.msg import FollowJointTrajectoryResult as R
goal = d._trajectory_goal(list(d.iface.head_joints), [[0.0, -0.3]], [1.0], 0.0)
goal.trajectory.header.stamp = rospy.Time.from_sec(d.t.now() - 0.5)
d.head.send_goal(goal); d.head.wait_for_result(rospy.Duration(5))
out["old_code"] = d.head.get_result().error_code
out["old_expected"] = R.OLD_HEADER_TIMESTAMP
"""
        code = driver_script("hsr", "try:\n" + "\n".join("    " + x for x in body.strip().splitlines())
                             + "\nexcept DriverError as exc:\n    out['error'] = f'{type(exc).__name__}: {exc}'")
        proc = ros_python(code, env=roscore, timeout=200)
    out = result(proc)
    assert out.get("ok") and "error" not in out, out
    assert out["old_code"] == out["old_expected"] == -3, out


def test_every_operator_reset_waits_for_a_confirmation_after_its_own_prompt(roscore, ros_python):
    """Three resets by the operator over ROS (stdin not a terminal): the first and second are confirmed by a
    message published after their prompts; a confirmation sent before a prompt does not count; one never
    confirmed ends in a DriverTimeout after ``timeouts.operator``, moving nothing."""
    with simulator(roscore, "hsr"):
        body = """
import os, sys, threading, time, rospy
from std_msgs.msg import Empty
sys.stdin = open(os.devnull)
import dataclasses
d.iface = dataclasses.replace(d.iface, timeouts=dataclasses.replace(d.iface.timeouts, operator=3.0))
d.reset_service = ""  # no reset service: the operator resets the bed
pub = rospy.Publisher(d.iface.operator_ready, Empty, queue_size=10)
d.t.latest(d.iface.operator_ready, Empty, keep=1)  # what the driver subscribes to
t0 = time.monotonic()
while pub.get_num_connections() < 1 and time.monotonic() - t0 < 5:
    time.sleep(0.05)
def confirm_in(s):
    threading.Timer(s, lambda: pub.publish(Empty())).start()
for name in ("first", "second"):
    pub.publish(Empty()); time.sleep(0.5)  # a confirmation before the prompt: it must not count
    confirm_in(1.0)
    t = time.monotonic()
    try:
        d._reset_operator(0, Side.BOTTOM)
        out[name] = time.monotonic() - t
    except DriverError as exc:
        out[name] = f"{type(exc).__name__}: {exc}"
t = time.monotonic()
try:
    d._reset_operator(0, Side.BOTTOM)
    out["unconfirmed"] = "returned"
except DriverError as exc:
    out["unconfirmed"] = f"{type(exc).__name__}: {exc}"
out["waited"] = time.monotonic() - t
"""
        proc = ros_python(driver_script("hsr", body), env=roscore, timeout=200)
    out = result(proc)
    for name in ("first", "second"):
        assert isinstance(out[name], float) and 0.8 < out[name] < 2.5, out
    assert out["unconfirmed"].startswith("DriverTimeout") and "did not confirm" in out["unconfirmed"], out
    assert 2.5 < out["waited"] < 6, out
