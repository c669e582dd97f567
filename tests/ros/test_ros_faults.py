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

import threading
import time
from pathlib import Path

import pytest
from test_ros_drivers import simulator
from test_standin import assert_fault_row, assert_stopped_truthfully, run_task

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

