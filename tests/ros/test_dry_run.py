"""Issue 33, item 7: ``bedtask run ... --dry-run`` on the hsr and fetch drivers plans and checks every motion of the
paper's tree and sends nothing: no goal reaches any motion controller (arm, head, base, move_base, gripper),
each grasp's plan and picture are written, and the records say it was a dry run.

The goals are counted where the controllers would read them: a separate ROS node subscribes (``rospy.AnyMsg``,
whatever the action's type) to the goal topic of every action the robot's interface names.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import paper_tree
from test_ros_drivers import BEDTASK, REPO, simulator  # tests/ros is on sys.path (pytest's rootdir-less import)

PRELUDE = "from bedtask_drivers.ros.rosenv import require_ros; require_ros('the ROS tests')\n"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600), pytest.mark.usefixtures("cores_to_ourselves")]

#: counts the messages on every action goal topic of the robot's interface, printed as JSON on SIGINT
COUNTER = """
import json, signal, sys, threading
import rospy
from bedtask_drivers.ros.robots import INTERFACES
iface = INTERFACES[sys.argv[1]]
actions = [a for a in (iface.arm_action, iface.head_action, iface.base_trajectory_action, iface.move_base_action,
                       iface.gripper_action, iface.gripper_trajectory_action) if a]
counts, lock = {a: 0 for a in actions}, threading.Lock()
rospy.init_node("goal_counter", anonymous=True, disable_signals=True)

def on_goal(action):
    def cb(msg):
        with lock:
            counts[action] += 1
    return cb

for a in actions:
    rospy.Subscriber(a + "/goal", rospy.AnyMsg, on_goal(a), queue_size=100)
done = threading.Event()
signal.signal(signal.SIGINT, lambda *_: done.set())
print("counting", flush=True)
done.wait()
print(json.dumps(counts), flush=True)
"""


@pytest.mark.parametrize("robot", ["hsr", "fetch"])
def test_a_dry_run_of_the_paper_tree_sends_no_goal_and_writes_each_plan(roscore, tmp_path, robot):
    out = tmp_path / "run"  # seed 2: ros-sim's toss lands at the first try (seed 1's takes five)
    with simulator(roscore, robot):
        counter = subprocess.Popen([sys.executable, "-c", PRELUDE + COUNTER, robot], cwd=REPO, env=dict(roscore),
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                   start_new_session=True)
        try:
            assert counter.stdout.readline().strip() == "counting"
            time.sleep(1.0)  # the subscriptions connect
            proc = subprocess.run([BEDTASK, "run", str(paper_tree(tmp_path)), "--driver", robot, "--strategy",
                                   "analytic", "--rollouts", "1", "--seed", "2", "--out", str(out), "--quiet",
                                   "--dry-run"], cwd=REPO, env={**roscore, "MUJOCO_GL": "egl"},
                                  capture_output=True, text=True, timeout=400)
            time.sleep(1.0)  # a goal still on its way is counted
        finally:
            os.killpg(counter.pid, signal.SIGINT)
            tail, _ = counter.communicate(timeout=15)
    assert proc.returncode == 0, proc.stderr[-3000:]
    counts = json.loads(tail.strip().splitlines()[-1])
    # arm, head, move_base, gripper (and the HSR's omni base and hand trajectory): not one goal on any
    assert len(counts) == {"hsr": 6, "fetch": 4}[robot] and not any(counts.values()), counts

    assert "dry run: nothing was sent to the robot" in proc.stdout and "(dry run)" in proc.stdout, proc.stdout
    assert json.loads((out / "run.json").read_text())["dry_run"] is True
    (row,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert row["dry_run"] is True and row["grasps"] == 0, row
    assert row["coverage_end"] == pytest.approx(row["coverage_start"], abs=0.01)  # the bed was not touched
    asked = [a for a in row["attempts"] if a["pick_xyz"] is not None]
    assert asked and row["planned"] + sum(row["refused"].values()) == len(asked), row
    assert row["planned"] >= 1 and all(not a["grasp_started"] for a in row["attempts"])

    plans = sorted((out / "plans").glob("seed_2_*_grasp_*.json"))
    assert len(plans) == len(asked), [p.name for p in plans]
    for a in asked:
        if a["outcome"] == "planned":
            assert a["grasp"]["driver_info"]["dry_run"] is True
            assert (out / "plans" / a["grasp"]["driver_info"]["plan"]).is_file()
    for p in plans:
        plan = json.loads(p.read_text())
        assert p.with_suffix(".png").stat().st_size > 10_000, p  # the head image with the plan drawn over it
        assert plan["dry_run"] is True and plan["outcome"] in ("planned", "refused"), plan["outcome"]
        if plan["outcome"] != "planned":
            assert plan["reason"] and plan["detail"]
            continue
        arm = [g for g in plan["goals"] if g["type"] == "control_msgs/FollowJointTrajectoryGoal"
               and g["phase"] in ("approach", "pull", "retreat")]
        assert {g["phase"] for g in arm} == {"approach", "pull", "retreat"}, [g["phase"] for g in arm]
        for g in arm:
            traj = g["goal"]["trajectory"]
            assert traj["joint_names"] and len(traj["points"]) > 1
            times = [pt["time_from_start"] for pt in traj["points"]]
            assert times == sorted(times) and all(len(pt["velocities"]) == len(traj["joint_names"])
                                                  for pt in traj["points"])
        assert plan["tool_path"] and plan["release_point"] and plan["planned_robot_time_s"] > 1
        # the virtual state: the grasp is planned from where the last motion ended, and ends where it began
        assert plan["state_after"]["base_in_map"] == pytest.approx(plan["state_before"]["base_in_map"], abs=1e-3)
    moves = json.loads((out / "plans" / "seed_2_moves.json").read_text())
    if robot == "fetch":  # the Fetch drives between the sides with move_base: written down, not sent
        assert any(g["type"] == "move_base_msgs/MoveBaseGoal" for g in moves["goals"])


def test_goals_serialise_to_json_with_names_positions_velocities_times_and_stamps(ros_env, ros_python):
    done = ros_python("""
import json, rospy
from control_msgs.msg import FollowJointTrajectoryGoal, GripperCommandGoal
from move_base_msgs.msg import MoveBaseGoal
from trajectory_msgs.msg import JointTrajectoryPoint
from bedtask_drivers.ros.dryrun import message_dict
g = FollowJointTrajectoryGoal()
g.trajectory.header.stamp = rospy.Time.from_sec(12.5)
g.trajectory.joint_names = ["a", "b"]
for t, q in ((0.0, [0.0, 1.0]), (1.5, [0.2, float("nan")])):
    p = JointTrajectoryPoint(positions=q, velocities=[0.1, 0.2], time_from_start=rospy.Duration.from_sec(t))
    g.trajectory.points.append(p)
m = MoveBaseGoal()
m.target_pose.header.frame_id = "map"
m.target_pose.pose.position.x, m.target_pose.pose.orientation.w = 1.25, 1.0
c = GripperCommandGoal()
c.command.position, c.command.max_effort = 0.1, 40.0
print(json.dumps([message_dict(x) for x in (g, m, c)], allow_nan=False))
""", timeout=60)
    traj, base, grip = json.loads(done.stdout.strip().splitlines()[-1])
    t = traj["trajectory"]
    assert t["header"]["stamp"] == 12.5 and t["joint_names"] == ["a", "b"]
    assert [p["time_from_start"] for p in t["points"]] == [0.0, 1.5]
    assert t["points"][1]["positions"] == [0.2, None] and t["points"][0]["velocities"] == [0.1, 0.2]
    assert base["target_pose"]["header"]["frame_id"] == "map"
    assert base["target_pose"]["pose"]["position"]["x"] == 1.25
    assert grip == {"command": {"position": 0.1, "max_effort": 40.0}}


def test_a_driver_that_cannot_dry_run_refuses_it_in_one_line(tmp_path):
    proc = subprocess.run([BEDTASK, "run", "trees/bed_making.yaml", "--driver", "sim-hsr", "--rollouts", "1",
                           "--out", str(tmp_path / "run"), "--dry-run", "--quiet"], cwd=REPO,
                          env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "driver 'sim-hsr' cannot dry-run" in lines[0], proc.stderr
    assert not (tmp_path / "run" / "results.jsonl").exists()
