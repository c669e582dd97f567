"""Drivers ``hsr`` and ``fetch`` through a real ROS master against ``bedtask ros-sim``: conformance, the whole
tree, and the faults a real robot has (a silent or aborting controller, a camera or tf that stops, the master
dying mid-rollout), each ending in a clear failure with the robot safe and only true records written.

Every ROS node runs in a subprocess of its own (rospy.init_node works once per process); each test has its
own roscore on a free port and its own simulator.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import paper_tree

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600), pytest.mark.usefixtures("cores_to_ourselves")]

BEDTASK = str(Path(sys.executable).with_name("bedtask"))
#: short limits, so that a fault test fails in seconds
FAST = {"connect": 5, "sensor": 3, "action_slack": 4}


@contextlib.contextmanager
def simulator(env: dict, robot: str, fault: str = "none"):
    """``bedtask ros-sim --robot ROBOT`` on the test's master, until the block ends."""
    log = Path(env["ROS_HOME"]) / f"ros-sim-{robot}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([BEDTASK, "ros-sim", "--robot", robot, "--no-roscore", "--fault", fault],
                                cwd=REPO, env={**env, "MUJOCO_GL": "egl"}, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while "serving" not in log.read_text():
            assert proc.poll() is None, f"ros-sim exited: {log.read_text()[-2000:]}"
            assert time.monotonic() < deadline, f"ros-sim did not start: {log.read_text()[-2000:]}"
            time.sleep(0.2)
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


def driver_script(robot: str, body: str) -> str:
    """Python that builds driver ``robot`` with short timeouts, runs ``body`` and prints its ``out`` as JSON."""
    return f"""
import json, numpy as np
from bedtask.registry import make_driver
from bedtask.manipulator import wait
from bedtask.testing import check_driver
from bedtask.types import Side
from bedtask.errors import DriverError
d = make_driver({robot!r}, timeouts={FAST!r})
out = {{}}
try:
{chr(10).join('    ' + line for line in body.strip().splitlines())}
finally:
    print("RESULT " + json.dumps(out))
"""


def result(proc: subprocess.CompletedProcess) -> dict:
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    assert line, f"no result; output:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return json.loads(line[-1][len("RESULT "):])


SAFE = """
q = d._joints()
out["fingers"] = sum(q[j] for j in d.iface.finger_joints)
out["open"] = out["fingers"] >= d.iface.finger_open * len(d.iface.finger_joints) - 1e-3
out["running_goals"] = [c.action_client.ns for c in d._goals if c.get_state() in (0, 1)]
"""


@pytest.mark.parametrize("robot", ["hsr", "fetch"])
def test_check_driver_through_ros(roscore, ros_python, robot):
    """The Manipulator contract (bedtask.check_driver), determinism included, through ROS."""
    with simulator(roscore, robot):
        proc = ros_python(driver_script(robot, 'out["passed"] = len(check_driver(d, seed=3))'), env=roscore,
                          timeout=300)
    assert result(proc)["passed"] > 25


# the analytic strategy's rollout on each robot is test_ros_limits' (which checks this test's rollout too)
@pytest.mark.parametrize("robot,strategy", [("hsr", "learned"), ("fetch", "learned")])
def test_the_paper_tree_through_ros(roscore, tmp_path, robot, strategy):
    """trees/bed_making.yaml on the robot's real interfaces: a rollout with grasps, coverage measured by the
    simulator's top-down camera, robot time from the simulator's clock."""
    out = tmp_path / "run"
    with simulator(roscore, robot):
        proc = subprocess.run([BEDTASK, "run", str(paper_tree(tmp_path)), "--driver", robot, "--strategy", strategy,
                               "--rollouts", "1", "--seed", "1", "--out", str(out), "--quiet"], cwd=REPO,
                              env={**roscore, "MUJOCO_GL": "egl"}, capture_output=True, text=True, timeout=500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_a_true_rollout(out, proc, robot)


def assert_a_true_rollout(out: Path, proc: subprocess.CompletedProcess, robot: str) -> dict:
    """``bedtask run``'s one row in ``out``: a successful rollout of ``robot`` with grasps, coverage measured at
    both ends and robot time from the simulator's clock; no robot failure or traceback on stderr."""
    (rec,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert rec["robot"] == robot and rec["driver"] == robot and rec["status"] == "success", rec
    assert rec["grasps"] >= 1 and rec["coverage_start"] is not None and rec["coverage_end"] is not None, rec
    assert rec["robot_time"] > 10  # the simulator's clock, not the wall clock
    assert "the robot failed" not in proc.stderr and "Traceback" not in proc.stderr
    return rec


def test_a_controller_that_stops_is_a_fault_and_leaves_the_robot_safe(roscore, ros_python):
    """A silent arm (its goal accepted, nothing moving, no result): the driver's own path tolerance sees the joints
    off the trajectory long before the result is overdue."""
    with simulator(roscore, "hsr"):
        body = """
d.reset(seed=0, side=Side.BOTTOM)
import rospy; from std_msgs.msg import String
pub = rospy.Publisher("/bedtask_sim/fault", String, queue_size=1, latch=True); pub.publish("arm_silent")
import time; time.sleep(0.5)
h = d.start_grasp_pull(np.array([-0.1, -0.15, 0.47]), d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01])
try:
    wait(h)
except DriverError as exc:
    out["error"] = f"{type(exc).__name__}: {exc}"
pub.publish("none"); time.sleep(0.5)
""" + SAFE
        proc = ros_python(driver_script("hsr", body), env=roscore, timeout=200)
    out = result(proc)
    assert out["error"].startswith("DriverFault") and "arm_trajectory_controller" in out["error"], out
    assert "is not following its trajectory" in out["error"], out
    assert out["open"] and out["running_goals"] == [], out


def test_an_aborted_goal_fails_with_the_controllers_error_code(roscore, ros_python):
    with simulator(roscore, "fetch"):
        body = """
d.reset(seed=0, side=Side.BOTTOM)
import rospy, time; from std_msgs.msg import String
pub = rospy.Publisher("/bedtask_sim/fault", String, queue_size=1, latch=True); pub.publish("arm_abort")
time.sleep(0.5)
h = d.start_grasp_pull(np.array([-0.1, -0.15, 0.47]), d.bed.side_corners(Side.BOTTOM)[1] + [0.03, -0.03, 0.01])
try:
    wait(h)
except DriverError as exc:
    out["error"] = f"{type(exc).__name__}: {exc}"
out["state"] = h.state.value
pub.publish("none"); time.sleep(0.5)
""" + SAFE
        proc = ros_python(driver_script("fetch", body), env=roscore, timeout=200)
    out = result(proc)
    assert out["state"] == "failed"
    assert "aborted" in out["error"] and "error_code -4" in out["error"], out
    assert "path tolerance violated" in out["error"], out
    assert out["open"] and out["running_goals"] == [], out


@pytest.mark.parametrize("fault,names", [("camera_stop", "/hsrb/head_rgbd_sensor/rgb/image_rect_color"),
                                         ("tf_stale", "no tf map ->")])
def test_a_sensor_that_stops_is_a_fault_naming_it_not_a_hang(roscore, ros_python, fault, names):
    with simulator(roscore, "hsr"):
        body = f"""
d.reset(seed=0, side=Side.BOTTOM)
import rospy, time; from std_msgs.msg import String
pub = rospy.Publisher("/bedtask_sim/fault", String, queue_size=1, latch=True); pub.publish({fault!r})
time.sleep(0.5)
t0 = time.monotonic()
try:
    wait(d.start_move_to_side(Side.BOTTOM))
    d.observe()
except DriverError as exc:
    out["error"] = f"{{type(exc).__name__}}: {{exc}}"
out["seconds"] = time.monotonic() - t0
"""
        proc = ros_python(driver_script("hsr", body), env=roscore, timeout=200)
    out = result(proc)
    assert "error" in out and names in out["error"], out
    assert out["seconds"] < 30, out


def test_a_missing_controller_is_found_before_the_robot_moves(roscore, ros_python):
    with simulator(roscore, "fetch"):
        code = f"""
import json
from bedtask.registry import make_driver
try:
    make_driver("fetch", arm_action="/no_such_controller/follow_joint_trajectory", timeouts={FAST!r})
    print("RESULT " + json.dumps({{"error": None}}))
except Exception as exc:
    print("RESULT " + json.dumps({{"error": f"{{type(exc).__name__}}: {{exc}}"}}))
"""
        proc = ros_python(code, env=roscore, timeout=120)
    err = result(proc)["error"]
    assert err.startswith("DriverTimeout") and "/no_such_controller/follow_joint_trajectory" in err


def test_roscore_killed_mid_run_ends_it_clearly_and_keeps_only_true_records(roscore, tmp_path):
    out = tmp_path / "run"
    with simulator(roscore, "hsr"):
        run = subprocess.Popen([BEDTASK, "run", str(paper_tree(tmp_path)), "--driver", "hsr", "--strategy",
                                "analytic", "--rollouts", "3", "--out", str(out), "--quiet"],
                               cwd=REPO, env={**roscore, "MUJOCO_GL": "egl"}, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            results = out / "results.jsonl"
            deadline = time.monotonic() + 300
            while not (results.exists() and results.read_text().count("\n") >= 1):
                assert run.poll() is None, run.communicate()[1][-3000:]
                assert time.monotonic() < deadline, "no rollout finished"
                time.sleep(0.5)
            time.sleep(3)  # into the next rollout
            roscore.kill()
            _, err = run.communicate(timeout=120)
        finally:
            if run.poll() is None:
                os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 1, err[-2000:]
    assert "ROS master" in err and "does not answer" in err, err[-2000:]
    assert "Traceback" not in err
    rows = [json.loads(x) for x in results.read_text().splitlines()]
    assert 1 <= len(rows) < 3
    assert rows[0]["status"] == "success" and rows[0]["coverage_end"] is not None
    # the rollout the master died in ends as a fault, saying why, and nothing after it is recorded (what had
    # already connected, topics and actions, goes on working without a master, so a rollout may still end
    # first: then the next one's reset faults)
    assert rows[-1]["status"] == "fault" and rows[-1]["fault"]["reason"] in ("driver_fault", "timeout"), rows[-1]
    for r in rows[1:-1]:
        assert r["status"] in ("success", "failure") and "fault" not in r, r
