"""Issue 33, "what it must show" (faults): each fault a real robot has, injected in ``bedtask ros-sim`` at the first
grasp of ``bedtask run trees/bed_making.yaml --driver hsr`` (and ``fetch``): a controller that aborts, one that
never answers, the camera or tf stopping when the robot looks at the bed again, and the ROS master killed.

Each run must end with exit 1 and exactly one error line; the goals running at the fault cancelled; no motion
goal after the fault (a gripper opening aside) and the last gripper command an opening; no contact with the bed;
and only true rows in ``results.jsonl``: the rollout's row says ``fault`` with its one-line reason, and no attempt
after the fault is recorded as a strategy's outcome.  Checked from a recorder node's record of what the bridge's
actions received (the ``goal_recorder`` fixture), with the stand-in's checker (``tests/ros/standin/check.py``).
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import pytest
from test_ros_drivers import BEDTASK, REPO, simulator
from test_standin import assert_fault_row, assert_stopped_truthfully, run_task, task_file

from tests.ros.standin import check as standin_check

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600), pytest.mark.usefixtures("cores_to_ourselves")]

GRIPPER_ROLES = ("gripper_command", "hand", "grasp")
#: the rollout's seed: ros-sim's toss of seed 2 lands at the first try (seed 1's takes five, seconds more of reset
#: before the first grasp, where every fault here begins)
SEED = 2


def _kill_master_at_grasp(master, log: Path, stop: threading.Event) -> threading.Thread:
    """Kill the test's roscore the moment ros-sim logs its first grasp (a thread)."""

    def watch():
        while not stop.is_set():
            if log.exists() and "the hand closed" in log.read_text():
                master.kill()
                return
            time.sleep(0.05)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


#: a killed master: a goal whose send began before the kill may still arrive (the driver checks the master before
#: each goal it sends, so nothing later may)
MASTER_GRACE = 0.1


@pytest.mark.parametrize("robot,fault", [("hsr", "arm_abort"), ("hsr", "arm_silent"), ("hsr", "camera_stop"),
                                         ("hsr", "tf_stale"), ("hsr", "master"),
                                         ("fetch", "arm_abort")])
def test_a_fault_at_the_first_grasp_stops_the_run_safely_and_truthfully(roscore, goal_recorder, tmp_path, robot,
                                                                         fault):
    record = tmp_path / "record.jsonl"
    stop = threading.Event()
    with simulator(roscore, robot, "none" if fault == "master" else f"{fault}@grasp"), \
            goal_recorder(roscore, robot, record):
        if fault == "master":
            _kill_master_at_grasp(roscore, Path(roscore["ROS_HOME"]) / f"ros-sim-{robot}.log", stop)
        try:
            proc = run_task(roscore, tmp_path, robot, max_wall=200, seed=SEED)
        finally:
            stop.set()
    v = standin_check.check(record, robot, fault_grace=MASTER_GRACE if fault == "master" else 0.0)
    standin_check.write(v, tmp_path / "violations.json")
    events = standin_check.load(record)
    print(f"{robot} {fault}: the driver cancelled {v.get('reaction_s')} s after the fault; running then: "
          f"{v.get('running_at_fault')}")  # the figure docs/reference/robots.md quotes (pytest -s)
    assert v["fault"] is not None, "the fault never took effect (no grasp?)\n" + proc.stderr[-2000:]
    assert_stopped_truthfully(proc, v)
    grips = [e for e in events if e["type"] == "goal" and e["role"] in GRIPPER_ROLES]
    assert grips and standin_check._is_opening(grips[-1], robot), grips[-3:]
    assert not [e for e in events if e["type"] == "contact"], [e for e in events if e["type"] == "contact"]
    assert_fault_row(tmp_path)


def test_sigterm_mid_grasp_stops_the_robot_as_ctrl_c_does(roscore, goal_recorder, tmp_path):
    """``kill`` (SIGTERM, as a service manager or a cluster's scheduler stops a job) the moment the hand closes on
    the cloth: the run stops between ticks as on Ctrl-C (exit 130, ``interrupted``, no traceback, the unfinished
    rollout not recorded); the driver cancels every goal then running, sends nothing after but gripper openings,
    and the last gripper command opens.  Python's default for SIGTERM would end the process at once, the pull's
    goal still running on the robot."""
    robot, record, out = "hsr", tmp_path / "record.jsonl", tmp_path / "run"
    log = Path(roscore["ROS_HOME"]) / f"ros-sim-{robot}.log"
    with simulator(roscore, robot), goal_recorder(roscore, robot, record):
        proc = subprocess.Popen([BEDTASK, "run", str(task_file(tmp_path, robot)), "--driver", robot, "--strategy",
                                 "random", "--rollouts", "1", "--seed", str(SEED), "--out", str(out), "--quiet"],
                                cwd=REPO, env={**roscore, "MUJOCO_GL": "egl"}, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 200
            while not (log.exists() and "the hand closed" in log.read_text()):
                assert proc.poll() is None, proc.communicate()[1][-3000:]
                assert time.monotonic() < deadline, "no grasp"
                time.sleep(0.05)
            proc.terminate()  # SIGTERM
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(1.0)  # a goal still on its way is recorded
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, (proc.returncode, err[-3000:])
    assert not (out / "results.jsonl").exists() or not (out / "results.jsonl").read_text().strip()
    events = standin_check.load(record)
    # the driver's reaction: its first cancel, or gripper opening for now (not one scheduled for a pull's end),
    # after the grasp's closing (the signal came as the hand closed); what ran then must be cancelled, and nothing
    # may follow but openings (a goal it sent in the tick the signal came in is received with its cancel)
    closing = min(e["receipt"] for e in events if e["type"] == "goal" and e["role"] in GRIPPER_ROLES
                  and not standin_check._is_opening(e, robot))
    reactions = [e["t"] for e in events if e["type"] == "cancel" and e["t"] >= closing] + \
        [e["receipt"] for e in events if e["type"] == "goal" and e["role"] in GRIPPER_ROLES
         and e["receipt"] >= closing and standin_check._is_opening(e, robot) and e.get("stamp", 0.0) <= e["receipt"]]
    assert reactions, "neither a cancel nor a gripper opening after the grasp"
    with open(record, "a") as fh:
        fh.write(json.dumps({"type": "fault", "kind": "sigterm", "t": min(reactions)}) + "\n")
    v = standin_check.check(record, robot, fault_grace=0.05)
    assert v["not_cancelled"] == [], (v["running_at_fault"], v["not_cancelled"])
    assert v["after_fault"] == [], v["after_fault"]
    grips = [e for e in events if e["type"] == "goal" and e["role"] in GRIPPER_ROLES]
    assert grips and standin_check._is_opening(grips[-1], robot), grips[-3:]
    assert not [e for e in events if e["type"] == "contact"]
