"""Issue 33, finding 1: every joint trajectory a full rollout sends, as the robot's controllers receive it, lies
within the URDF's position and velocity limits at the driver's speed scale (and within the accelerations
:mod:`bedtask_drivers.ros.motion` allows, where the goal's points carry velocities).

The goals are read where the controllers would read them: a separate ROS node subscribes to every
FollowJointTrajectory action's goal topic (arm, head, the HSR's omni base and hand) and to joint_states, and
writes down each goal with the joint positions at its arrival, so that the speed from where the joints are to
the first point counts too.  The base's virtual joints (odom_x, odom_y, odom_t) have no URDF limits and are not
checked here.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import paper_tree  # tests/ros is on sys.path (pytest's rootdir-less import)
from test_ros_drivers import BEDTASK, REPO, assert_a_true_rollout, simulator

PRELUDE = "from bedtask_drivers.ros.rosenv import require_ros; require_ros('the ROS tests')\n"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.usefixtures("cores_to_ourselves")]

#: relative and absolute slack on a velocity (the controllers' clocks, float rounding)
REL_TOL, ABS_TOL = 0.02, 1e-3

RECORDER = """
import json, sys, threading
import rospy
import control_msgs.msg as control
import sensor_msgs.msg as sensor
from bedtask_drivers.ros.robots import INTERFACES
iface = INTERFACES[sys.argv[1]]
out = open(sys.argv[2], "w")
state, lock = {}, threading.Lock()
rospy.init_node("goal_recorder", anonymous=True, disable_signals=True)

def on_state(msg):
    with lock:
        state.update(zip(msg.name, msg.position))

def on_goal(action):
    def cb(msg):
        traj = msg.goal.trajectory
        with lock:
            begin = [state.get(n) for n in traj.joint_names]
        rec = {"action": action, "joints": list(traj.joint_names), "stamp": traj.header.stamp.to_sec(),
               "begin": begin, "t": [p.time_from_start.to_sec() for p in traj.points],
               "q": [list(p.positions) for p in traj.points], "v": [list(p.velocities) for p in traj.points]}
        out.write(json.dumps(rec) + "\\n")
        out.flush()
    return cb

rospy.Subscriber(iface.joint_states, sensor.JointState, on_state, queue_size=50)
for action in (iface.arm_action, iface.head_action, iface.base_trajectory_action, iface.gripper_trajectory_action):
    if action:
        rospy.Subscriber(action + "/goal", control.FollowJointTrajectoryActionGoal, on_goal(action), queue_size=50)
print("recording", flush=True)
rospy.spin()
"""


def _urdf_limits(robot: str):
    from bedtask_drivers.ros.motion import limits_from_urdf

    name = {"hsr": "hsrb.urdf", "fetch": "fetch.urdf"}[robot]
    return limits_from_urdf((REPO / "drivers" / "ros" / "urdf" / name).read_text())


def _violations(goals: list[dict], limits, scale: float) -> list[str]:
    """What in the received goals breaks the limits at ``scale`` (one line each)."""
    bad = []
    for k, g in enumerate(goals):
        cols = [i for i, n in enumerate(g["joints"]) if n in limits and not n.startswith("odom_")]
        if not cols:
            continue
        names = [g["joints"][i] for i in cols]
        t = np.array(g["t"], float)
        q = np.array(g["q"], float)[:, cols]
        vmax = np.array([limits[n].velocity * scale for n in names]) * (1 + REL_TOL) + ABS_TOL
        amax = np.array([limits[n].acceleration * scale for n in names]) * (1 + REL_TOL) + ABS_TOL
        lo = np.array([limits[n].lower for n in names]) - 1e-3
        hi = np.array([limits[n].upper for n in names]) + 1e-3
        where = f"goal {k} on {g['action']}"
        for i in np.flatnonzero(np.any((q < lo) | (q > hi), axis=0)):
            bad.append(f"{where}: {names[i]} outside its position limits")
        if g["v"] and all(len(v) == len(g["joints"]) for v in g["v"]):
            v = np.abs(np.array(g["v"], float)[:, cols])
            for i in np.flatnonzero(np.any(v > vmax, axis=0)):
                bad.append(f"{where}: {names[i]} point velocity {v[:, i].max():.3f} > {vmax[i]:.3f}")
            # the acceleration the points' velocities imply, from rest (every motion starts and ends at rest)
            vs = np.vstack([np.zeros(len(cols)), np.array(g["v"], float)[:, cols]]) if t[0] > 1e-6 else \
                np.array(g["v"], float)[:, cols]
            ts = np.concatenate([[0.0], t]) if t[0] > 1e-6 else t
            if len(ts) > 1 and np.all(np.diff(ts) > 0):
                acc = np.abs(np.diff(vs, axis=0)) / np.diff(ts)[:, None]
                for i in np.flatnonzero(np.any(acc > amax, axis=0)):
                    bad.append(f"{where}: {names[i]} acceleration {acc[:, i].max():.3f} > {amax[i]:.3f}")
        # the speed consecutive points imply, from where the joints were when the goal arrived
        begin = [g["begin"][i] for i in cols]
        if all(b is not None for b in begin) and t[0] > 1e-6:
            t, q = np.concatenate([[0.0], t]), np.vstack([begin, q])
        dt = np.diff(t)
        if len(dt) and np.any(dt <= 0):
            bad.append(f"{where}: times do not increase")
            continue
        if len(dt):
            fd = np.abs(np.diff(q, axis=0)) / dt[:, None]
            for i in np.flatnonzero(np.any(fd > vmax, axis=0)):
                bad.append(f"{where}: {names[i]} at {fd[:, i].max():.3f} (Δq/Δt) > {vmax[i]:.3f}")
    return bad


@pytest.mark.parametrize("robot", ["hsr", "fetch"])
def test_every_trajectory_of_a_rollout_is_within_the_urdf_limits_at_the_speed_scale(roscore, tmp_path, robot):
    from bedtask_drivers.ros.motion import DEFAULT_SPEED_SCALE

    record = tmp_path / "goals.jsonl"
    out = tmp_path / "run"
    with simulator(roscore, robot):
        rec = subprocess.Popen([sys.executable, "-c", PRELUDE + RECORDER, robot, str(record)], cwd=REPO,
                               env=dict(roscore), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
        try:
            assert rec.stdout.readline().strip() == "recording"
            time.sleep(1.0)  # the subscriptions connect
            proc = subprocess.run([BEDTASK, "run", str(paper_tree(tmp_path)), "--driver", robot, "--strategy",
                                   "analytic", "--rollouts", "1", "--seed", "1", "--out", str(out), "--quiet"],
                                  cwd=REPO, env={**roscore, "MUJOCO_GL": "egl"}, capture_output=True, text=True,
                                  timeout=800)
            time.sleep(1.0)
        finally:
            os.killpg(rec.pid, signal.SIGINT)
            try:
                rec.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(rec.pid, signal.SIGKILL)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_a_true_rollout(out, proc, robot)  # test_ros_drivers' paper tree, the analytic strategy's rollout
    goals = [json.loads(x) for x in record.read_text().splitlines()]
    actions = {g["action"] for g in goals}
    assert any("arm" in a for a in actions) and any("head" in a for a in actions), actions
    bad = _violations(goals, _urdf_limits(robot), DEFAULT_SPEED_SCALE)
    assert not bad, f"{len(bad)} violation(s) in {len(goals)} goals:\n" + "\n".join(bad[:30])
