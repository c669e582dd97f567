"""Drivers ``hsr`` and ``fetch`` through a real ROS master against ``bedtask ros-sim``: conformance, the whole
tree, and the faults a real robot has (a silent or aborting controller, a camera or tf that stops, the master
dying mid-rollout), each ending in a clear failure with the robot safe and only true records written.

Every ROS node runs in a subprocess of its own (rospy.init_node works once per process); each test has its
own roscore on a free port and its own simulator; the runs of the paper's tree are one per robot, shared
by the tests that inspect them (:data:`PAPER_RUNS`).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import paper_tree, start_roscore
from test_ros_limits import urdf_limits, violations

from bedtask_drivers.sim.config import GraspModel
from tests.ros.standin import check as standin_check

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


#: the one run of the paper's tree per robot through ros-sim, shared by the tests that inspect it (the rollout's row,
#: every goal's limits, the master killed): the strategy, and whether the ROS master is killed 3 s into the run's
#: second rollout (of three asked for).  ``learned``: the one strategy that asks the driver for more than an
#: observation (its network checks the robot's camera); the stand-in runs ``random`` on both robots, test_dry_run
#: ``analytic`` (which reads the observation as learned does, and plans every grasp through the driver).
PAPER_RUNS = {"hsr": ("learned", True), "fetch": ("learned", False)}
#: their first rollout's seed: ros-sim's toss of seed 2 lands at the first try (seed 1's takes five, seconds more)
SEED = 2


@dataclass(frozen=True)
class PaperRun:
    """A finished ``bedtask run`` of the paper's tree: ``proc`` (its exit and output), ``out`` (its folder),
    ``record`` (conftest's goal recorder: every goal, cancel and result on the robot's actions)."""

    robot: str
    strategy: str
    killed: bool
    proc: subprocess.CompletedProcess
    out: Path
    record: Path

    def rows(self) -> list[dict]:
        return [json.loads(x) for x in (self.out / "results.jsonl").read_text().splitlines()]

    @property
    def sim_log(self) -> Path:
        """ros-sim's output (:func:`simulator`'s log in the master's ROS_HOME)."""
        return self.out.parent / "ros" / f"ros-sim-{self.robot}.log"


def _paper_run(robot: str, tmp: Path, goal_recorder) -> PaperRun:
    strategy, kill = PAPER_RUNS[robot]
    out, record = tmp / "run", tmp / "goals.jsonl"
    cmd = [BEDTASK, "run", str(paper_tree(tmp)), "--driver", robot, "--strategy", strategy,
           "--rollouts", "3" if kill else "1", "--seed", str(SEED), "--out", str(out), "--quiet"]
    with start_roscore(tmp / "ros") as master, simulator(master, robot), goal_recorder(master, robot, record):
        run = subprocess.Popen(cmd, cwd=REPO, env={**master, "MUJOCO_GL": "egl"}, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            if kill:
                results = out / "results.jsonl"
                deadline = time.monotonic() + 300
                while not (results.exists() and results.read_text().count("\n") >= 1):
                    assert run.poll() is None, run.communicate()[1][-3000:]
                    assert time.monotonic() < deadline, "no rollout finished"
                    time.sleep(0.5)
                time.sleep(3)  # into the next rollout
                master.kill()
            stdout, stderr = run.communicate(timeout=500)
        finally:
            if run.poll() is None:
                os.killpg(run.pid, signal.SIGKILL)
        time.sleep(1.0)  # a goal still on its way is recorded
    return PaperRun(robot, strategy, kill, subprocess.CompletedProcess(cmd, run.returncode, stdout, stderr), out,
                    record)


@pytest.fixture(scope="module")
def hsr_run(ros_env, goal_recorder, tmp_path_factory) -> PaperRun:
    """The HSR's run (:data:`PAPER_RUNS`), its master killed in the second rollout."""
    return _paper_run("hsr", tmp_path_factory.mktemp("paper-hsr"), goal_recorder)


@pytest.fixture(scope="module")
def fetch_run(ros_env, goal_recorder, tmp_path_factory) -> PaperRun:
    """The Fetch's run (:data:`PAPER_RUNS`): one rollout, to the end."""
    return _paper_run("fetch", tmp_path_factory.mktemp("paper-fetch"), goal_recorder)


@pytest.fixture(params=sorted(PAPER_RUNS))
def paper_run(request) -> PaperRun:
    """Each robot's shared run."""
    return request.getfixturevalue(f"{request.param}_run")


def test_the_paper_tree_through_ros(paper_run):
    """trees/bed_making.yaml on the robot's real interfaces: a rollout with grasps, coverage measured by the
    simulator's top-down camera, robot time from the simulator's clock (the HSR's first rollout, before its master
    is killed; the Fetch's run exits 0 with that one row and no robot failure)."""
    proc, rows = paper_run.proc, paper_run.rows()
    if not paper_run.killed:
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert len(rows) == 1, rows
        assert "the robot failed" not in proc.stderr, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert_a_true_rollout(rows[0], paper_run.robot)


def assert_a_true_rollout(rec: dict, robot: str) -> None:
    """``rec``, a row of ``bedtask run``: a successful rollout of ``robot`` with grasps, coverage measured at both
    ends and robot time from the simulator's clock."""
    assert rec["robot"] == robot and rec["driver"] == robot and rec["status"] == "success", rec
    assert rec["grasps"] >= 1 and rec["coverage_start"] is not None and rec["coverage_end"] is not None, rec
    assert rec["robot_time"] > 10  # the simulator's clock, not the wall clock


def test_every_trajectory_of_the_paper_tree_is_within_the_urdf_limits_at_the_speed_scale(paper_run):
    """Issue 33, finding 1 (test_ros_limits): every trajectory goal of the shared run, as its controller received
    it, within the URDF's position and velocity limits at the driver's speed scale and the accelerations motion
    allows."""
    from bedtask_drivers.ros.motion import DEFAULT_SPEED_SCALE

    goals = [e for e in standin_check.load(paper_run.record) if e["type"] == "goal" and "points" in e]
    actions = {g["action"] for g in goals}
    assert any("arm" in a for a in actions) and any("head" in a for a in actions), actions
    bad = violations(goals, urdf_limits(paper_run.robot), DEFAULT_SPEED_SCALE)
    assert not bad, f"{len(bad)} violation(s) in {len(goals)} goals:\n" + "\n".join(bad[:30])


def test_the_fetch_gripper_holds_the_cloth_through_its_pulls(fetch_run):
    """Issue 33, finding 6 (moved from test_ros_safety, on the Fetch's shared run): the GripperCommand
    ``max_effort`` is newtons (the bridge holds the pinched cloth up to what that squeeze holds), and each closing
    of the run squeezes with the driver's grasp effort; its grasps closed on the cloth and held it through their
    pulls; none slipped for lack of grip (the simulator's random slips and misses aside)."""
    events = standin_check.load(fetch_run.record)
    closings = [e for e in events if e["type"] == "goal" and e["role"] == "gripper_command" and not e["opening"]]
    assert closings and all(10.0 <= e["max_effort"] <= 60.0 for e in closings), closings
    log = fetch_run.sim_log.read_text()
    # a slip for lack of squeeze names a hold below the simulated fingers' own friction limit (GraspModel)
    limits = [float(h) for h in re.findall(r"slipped out of the hand .*N > ([0-9.]+) N\)", log)]
    assert all(h >= GraspModel().max_hold_force for h in limits), (limits, log[-2000:])
    attempts = [a for row in fetch_run.rows() for a in row["attempts"]]
    # a grasp that closed on cloth and held it through its pull (or some of it: a slip); a lack of squeeze lets
    # the cloth go at once (a GraspMissed)
    held = [a for a in attempts if a.get("grasp") or a.get("failure_reason") == "grasp_slipped"]
    assert "the hand closed (on cloth)" in log and held, attempts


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


def test_roscore_killed_mid_run_ends_it_clearly_and_keeps_only_true_records(hsr_run):
    """The HSR's shared run (:data:`PAPER_RUNS`): its master killed 3 s into the second of three rollouts."""
    run, err, rows = hsr_run.proc, hsr_run.proc.stderr, hsr_run.rows()
    assert run.returncode == 1, err[-2000:]
    assert "ROS master" in err and "does not answer" in err, err[-2000:]
    assert "Traceback" not in err
    assert 1 <= len(rows) < 3
    assert rows[0]["status"] == "success" and rows[0]["coverage_end"] is not None
    # the rollout the master died in ends as a fault, saying why, and nothing after it is recorded (what had
    # already connected, topics and actions, goes on working without a master, so a rollout may still end
    # first: then the next one's reset faults)
    assert rows[-1]["status"] == "fault" and rows[-1]["fault"]["reason"] in ("driver_fault", "timeout"), rows[-1]
    for r in rows[1:-1]:
        assert r["status"] in ("success", "failure") and "fault" not in r, r
