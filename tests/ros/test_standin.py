"""The real ``hsr`` and ``fetch`` drivers (``bedtask run trees/bed_making.yaml``) against an independent stand-in
robot (:mod:`tests.ros.standin`: its own controllers, written from the interfaces and the real controllers'
documented behaviour, not from ``drivers/ros/bridge``), checked from the goals the stand-in received:

(a) every trajectory point within the URDF's position and velocity limits, (b) no ``header.stamp`` in the past,
(c) the closed fingertips never below the bed top, (d) after an injected fault (an aborted arm goal, a silent arm
controller, a camera that stops): exit 1 with one error line, no goal after the fault but cancels and a gripper
opening, and only true rows in ``results.jsonl``.

The stand-in has no top camera (coverage is not measured: the rows' coverage is ``null``), no reset service (the
operator confirms on ``/bedtask/operator_ready``, which the stand-in publishes once a second) and the ``image``
checker of the tree reads its head camera.  Strategy ``random``: a blanket pixel of the synthetic image.

The runs (two clean rollouts, four faults) are made by one module fixture, :data:`AT_ONCE` at a time, each on a
master of its own; the tests inspect them.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import paper_tree, start_roscore

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.ros.standin import check as standin_check  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.usefixtures("cores_to_ourselves")]

BEDTASK = str(Path(sys.executable).with_name("bedtask"))
NODE = REPO / "tests/ros/standin/node.py"
#: short limits, so that a fault ends the run in seconds
FAST = {"connect": 10, "sensor": 3, "action_slack": 4}
#: the bed in the map frame, where the robot starts, and an odom frame a little off the map's
BED_POSE, START, MAP_ODOM = [0.0, 0.0, 0.0], [0.0, -1.3, 1.5708], [0.05, -0.03, 0.02]


def task_file(tmp: Path, robot: str) -> Path:
    """trees/bed_making.yaml (conftest's ``paper_tree``) with the driver's short timeouts (``run: drivers: ROBOT:
    timeouts``)."""
    return paper_tree(tmp, drivers={robot: {"timeouts": FAST}})


@contextlib.contextmanager
def standin(env: dict, tmp: Path, robot: str, fault: dict | None = None, **extra):
    """The stand-in node on the test's master until the block ends; yields its record's path.  ``extra``: more
    of the node's config (``taut_after``)."""
    record = tmp / f"standin-{robot}.jsonl"
    record.write_text("")
    cfg = {"robot": robot, "record": str(record), "bed_pose": BED_POSE, "start": START, "map_odom": MAP_ODOM,
           "fault": fault or {}, **extra}
    (tmp / "standin.json").write_text(json.dumps(cfg))
    log = tmp / f"standin-{robot}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, str(NODE), "--config", str(tmp / "standin.json")], cwd=REPO,
                                env=dict(env), stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while "standin serving" not in log.read_text():
            assert proc.poll() is None, f"the stand-in exited: {log.read_text()[-3000:]}"
            assert time.monotonic() < deadline, f"the stand-in did not start: {log.read_text()[-3000:]}"
            time.sleep(0.2)
        time.sleep(1.0)  # the first joint_states, tf and images
        yield record
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


def tucked(robot: str) -> dict[str, float]:
    """The driver's observe posture of ``robot`` (arm tucked, head on the bed): where a rollout leaves the robot."""
    from bedtask_drivers.ros.bodies import ROBOT_KINEMATICS

    return dict(ROBOT_KINEMATICS[robot].observe_posture)


def run_task(env: dict, tmp: Path, robot: str, max_wall: float, seed: int = 1) -> subprocess.CompletedProcess:
    out = tmp / "run"
    return subprocess.run([BEDTASK, "run", str(task_file(tmp, robot)), "--driver", robot, "--strategy", "random",
                           "--rollouts", "1", "--seed", str(seed), "--max-wall", str(max_wall), "--out", str(out),
                           "--quiet", "--overwrite"], cwd=REPO, env={**env, "MUJOCO_GL": "egl"},
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=max_wall + 240)


def rows(tmp: Path) -> list[dict]:
    path = tmp / "run" / "results.jsonl"
    return [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []


#: the clean rollouts: the HSR with the pull stopped on force (its pull, its force stop and the lowering: every HSR
#: motion) and the Fetch; a plain HSR rollout adds nothing these two do not check, and each costs about two minutes
CLEAN = ("hsr-taut", "fetch")
#: the fault runs: ROBOT-FAULT (see test_a_fault_mid_grasp_stops_the_run_truthfully)
FAULTS = ("hsr-arm_abort", "hsr-arm_silent", "hsr-camera_stop", "fetch-arm_abort")
#: stand-in runs at once, each on its own master: a run is the robot's real time, mostly waiting (the stand-in, which
#: renders its camera again only when the camera or the blanket has moved, and the driver together keep about half a
#: core busy), so two share the module's two cores without slowing each other, while another xdist worker runs
#: the suite's other files beside them
AT_ONCE = 2
#: the runs from the longest down (so that the lanes end together)
LONGEST_FIRST = ("fetch", "hsr-taut", "hsr-camera_stop", "hsr-arm_silent", "fetch-arm_abort", "hsr-arm_abort")


@dataclass(frozen=True)
class StandinRun:
    """One ``bedtask run`` of the paper's tree against the stand-in: its folder, exit and output, record and
    violations (:func:`standin_check.check`, also written to ``violations.json`` there)."""

    robot: str
    tmp: Path
    proc: subprocess.CompletedProcess
    record: Path
    violations: dict


def stand_in_run(name: str, tmp: Path) -> StandinRun:
    """The run ``name`` (of :data:`CLEAN` or :data:`FAULTS`) on a master of its own in ``tmp``.

    ``hsr-taut``: the HSR's wrist reads 10 N once the held cloth has been pulled 12 cm, so that the driver stops the
    pull and lowers from there.  A fault run starts with the arm tucked (:func:`tucked`) and its fault armed at the
    first grasp; the camera's fault run has the HSR's wrist taut too (the camera stops once the robot looks at the
    bed after the grasp: a pull stopped on force gets there sooner than a pull to its end)."""
    robot, _, what = name.partition("-")
    with start_roscore(tmp / "ros") as master:
        if name in FAULTS:
            ctx = standin(master, tmp, robot, {"kind": what, "trigger": "grasp"}, joints=tucked(robot),
                          taut_after=0.12 if what == "camera_stop" else 0.0)
        else:
            ctx = standin(master, tmp, robot, taut_after=0.12 if what == "taut" else 0.0)
        with ctx as record:
            proc = run_task(master, tmp, robot, max_wall=200 if name in FAULTS else 300)
    violations = standin_check.check(record, robot)
    standin_check.write(violations, tmp / "violations.json")
    return StandinRun(robot, tmp, proc, record, violations)


def _selected_runs(request) -> list[str]:
    """The runs the module's selected tests inspect, longest first."""
    names = set()
    for item in request.session.items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        if item.module is request.module and "clean_rollout" in params:
            names.add(params["clean_rollout"])
        elif item.module is request.module and "fault" in params:
            names.add(f"{params['robot']}-{params['fault']}")
    return sorted(names, key=LONGEST_FIRST.index)


@pytest.fixture(scope="module")
def standin_runs(ros_env, request, tmp_path_factory) -> dict[str, Future]:
    """Every stand-in run the selected tests inspect, :data:`AT_ONCE` at a time: name -> the future of its
    :class:`StandinRun` (its ``result()`` raises what the run raised)."""
    names = _selected_runs(request)
    with ThreadPoolExecutor(AT_ONCE) as pool:
        return {n: pool.submit(stand_in_run, n, tmp_path_factory.mktemp(f"standin-{n}")) for n in names}


@pytest.fixture(params=CLEAN)
def clean_rollout(request, standin_runs):
    """One rollout of the paper's tree on the stand-in, no fault: ``(robot, run, rows, violations)``."""
    run = standin_runs[request.param].result()
    return run.robot, run.proc, rows(run.tmp), run.violations


def test_the_rollout_runs_through(clean_rollout):
    robot, proc, recs, v = clean_rollout
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    (rec,) = recs
    assert rec["robot"] == robot and rec["status"] == "success", rec
    assert rec["grasps"] >= 1 and v["goals"] > 5
    assert rec["coverage_start"] is None  # no top camera on the stand-in: coverage not measured


def test_no_goal_past_the_urdf_position_or_velocity_limits(clean_rollout):
    robot, _, _, v = clean_rollout
    assert v["unknown_joints"] == [] and v["rejected"] == [], (v["unknown_joints"], v["rejected"])
    assert v["position"] == [], v["position"][:5]
    assert v["velocity"] == [], standin_check.worst(v["velocity"], "speed")
    assert v["velocity_field"] == [], standin_check.worst(v["velocity_field"], "velocity")


def test_no_trajectory_stamp_in_the_past(clean_rollout):
    _, _, _, v = clean_rollout
    assert v["stamp"] == [], v["stamp"][:5]


def test_the_closed_fingertips_never_go_below_the_bed_top(clean_rollout):
    _, _, _, v = clean_rollout
    assert v["fingertip"] == [], v["fingertip"][:5]


def assert_stopped_truthfully(proc, v: dict) -> None:
    """After a fault, ``bedtask run`` exited 1 with one error line and no traceback, and the record ``v``
    (:func:`standin_check.check`) shows nothing sent after the fault but cancels and openings, and every goal
    running when the driver reacted cancelled."""
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-3000:])
    errors = [x for x in proc.stderr.splitlines() if x.startswith("error")]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert v["after_fault"] == [], v["after_fault"]
    assert v["not_cancelled"] == [], (v["running_at_fault"], v["not_cancelled"])


def assert_fault_row(tmp_path: Path) -> None:
    """The run's one row says ``fault`` with a one-line message; only its last attempt faulted, and no attempt is
    recorded as a strategy's outcome it was not (``no_pick_point`` from a robot left in its grasp stance)."""
    (rec,) = rows(tmp_path)
    assert rec["status"] == "fault" and rec["fault"] and "\n" not in rec["fault"]["message"], rec
    attempts = rec["attempts"]
    assert attempts and attempts[-1]["status"] == "fault", attempts
    assert all(a["status"] != "fault" for a in attempts[:-1]), attempts
    assert not any(a.get("failure_reason") == "no_pick_point" for a in attempts), attempts


@pytest.mark.parametrize("robot,fault", [x.split("-") for x in FAULTS])
def test_a_fault_mid_grasp_stops_the_run_truthfully(standin_runs, robot, fault):
    """The fault takes effect at the first grasp (the arm's: on the pull's goal; the camera's: once the robot
    looks at the bed again).  The run exits 1 with one error line; after the fault the driver sends nothing but
    cancels and a gripper opening, cancels what was running, and the rollout's row says ``fault``.  The arm starts
    where a rollout leaves it, tucked out of the camera's view (the clean rollouts start from the all-zero arm and
    check the tuck's goals; here it would only put seconds before the first grasp)."""
    run = standin_runs[f"{robot}-{fault}"].result()
    v = run.violations
    assert v["fault"] is not None, "the fault never took effect (no grasp?)\n" + run.proc.stderr[-2000:]
    assert_stopped_truthfully(run.proc, v)
    assert_fault_row(run.tmp)
