"""Fixtures for the ROS tests: ROS present (or the test skips, saying why), a private ``roscore`` on a free port,
and ``ros_python`` to run a ROS node in a subprocess (rospy.init_node works once per process, on one master).

The pytest process itself never imports rospy: every ROS node runs in a subprocess with the roscore's env.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
#: run first by ros_python for code given as a string: Debian's ROS and the generated messages importable
PRELUDE = "from bedtask_drivers.ros.rosenv import require_ros; require_ros('the ROS tests')\n"


#: grasp attempts per side in the ROS tests' rollouts of the paper's tree: one.  A retry adds nothing a driver does
#: differently: after a grasp that slipped or missed the driver looks at the bed and grasps again, as it does on the
#: other side after the first side's grasp, which every rollout still has (and the slip itself is in the first
#: attempt); each grasp through ROS costs tens of seconds of real time
ATTEMPTS = 1


def paper_tree(folder: Path, attempts: int = ATTEMPTS, drivers: dict | None = None) -> Path:
    """``trees/bed_making.yaml`` with at most ``attempts`` grasp attempts per side (and ``run: drivers:`` set to
    ``drivers`` where given), written to ``folder/bed_making.yaml``: the same tree, every node type of it, run
    through ROS in a fraction of the paper's 8 grasps."""
    doc = yaml.safe_load((REPO / "trees/bed_making.yaml").read_text())
    for child in doc["tree"]["children"]:
        if child.get("use") == "make_side":
            child["args"]["attempts"] = attempts
    if drivers is not None:
        doc["run"]["drivers"] = drivers
    path = Path(folder) / "bed_making.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _run_group(cmd: Sequence[str], env: dict | None, timeout: float) -> subprocess.CompletedProcess:
    """``cmd`` in its own process group, output captured; on timeout the whole group is killed."""
    proc = subprocess.Popen(cmd, cwd=REPO, env=dict(os.environ if env is None else env), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"{' '.join(cmd[:3])}... still running after {timeout} s\n--- stdout\n{out[-4000:]}"
                             f"\n--- stderr\n{err[-4000:]}") from None
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def ros_python(code_or_args: str | Sequence[str], env: dict | None = None, timeout: float = 60.0,
               check: bool = True, prelude: bool = True) -> subprocess.CompletedProcess:
    """Run the venv's Python (the one running pytest) in the repository root, in its own process group.

    ``code_or_args``: a string is run with ``-c`` (after PRELUDE unless ``prelude=False``); a sequence is passed as
    the arguments (``["-m", "bedtask_drivers.ros.genmsgs", "--out", d]``).  ``env``: usually the ``roscore``
    fixture's dict
    (default: this process's environment).  Returns the CompletedProcess (text stdout/stderr); with ``check`` a
    non-zero exit fails the test showing the output; a timeout always does (and kills the group).
    """
    if isinstance(code_or_args, str):
        args = ["-c", (PRELUDE if prelude else "") + code_or_args]
    else:
        args = list(code_or_args)
    done = _run_group([sys.executable, *args], env, timeout)
    if check and done.returncode != 0:
        raise AssertionError(f"python {' '.join(args)[:200]} exited {done.returncode}\n--- stdout\n"
                             f"{done.stdout[-4000:]}\n--- stderr\n{done.stderr[-4000:]}")
    return done


@pytest.fixture(name="ros_python", scope="session")
def ros_python_fixture():
    """:func:`ros_python` (``ros_python(code_or_args, env=None, timeout=60, check=True, prelude=True)``)."""
    return ros_python


@pytest.fixture(scope="session")
def ros_env() -> None:
    """ROS 1 is installed and the generated messages are current; otherwise the test skips, saying what is missing
    and the fix.  Checked in a subprocess (this pytest process keeps its sys.path)."""
    if shutil.which("roscore") is None:
        pytest.skip("roscore is not installed: bash scripts/setup.sh --ros")
    done = ros_python("pass", timeout=120, check=False)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or [f"exit {done.returncode}"]
        pytest.skip(lines[-1])


def free_port() -> int:
    """A TCP port nobody listens on now (the kernel's pick: distinct across pytest-xdist workers)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _descendants(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (roslaunch starts rosmaster and rosout in sessions of their own)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


class RosMaster(dict):
    """The environment (a dict, for ``subprocess``'s ``env=``) of nodes talking to one private roscore.

    Keys: this process's environment plus ROS_MASTER_URI, ROS_HOME, ROS_LOG_DIR, ROS_IP=127.0.0.1.
    Attributes: ``port``, ``uri``, ``log`` (roscore's output file), ``process``; ``kill()`` stops the roscore and
    its rosmaster and rosout (SIGKILL: what a crash looks like to the nodes; tests of a lost master call it).
    """

    def __init__(self, home: Path, startup_timeout: float = 30.0):
        home.mkdir(parents=True, exist_ok=True)
        self.home = home
        for _attempt in range(3):  # a port taken between free_port() and roscore's bind: try another one
            self.port = free_port()
            self.uri = f"http://127.0.0.1:{self.port}"
            super().__init__(os.environ, ROS_MASTER_URI=self.uri, ROS_HOME=str(home), ROS_LOG_DIR=str(home / "log"),
                             ROS_IP="127.0.0.1", PYTHONUNBUFFERED="1")
            self.pop("ROS_HOSTNAME", None)
            self.pop("ROS_NAMESPACE", None)
            self.log = home / f"roscore-{self.port}.out"
            with open(self.log, "w") as out:
                self.process = subprocess.Popen(["roscore", "-p", str(self.port)], env=dict(self), cwd=home,
                                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                start_new_session=True)
            self._pids: list[int] = []
            if self._wait_up(startup_timeout):
                return
            self.kill()
        raise RuntimeError(f"roscore did not come up in 3 tries; its output:\n{self.log.read_text()[-3000:]}")

    def _wait_up(self, timeout: float) -> bool:
        """True once the master answers, roscore has set /run_id and rosout is up (its start-up is done)."""
        master = xmlrpc.client.ServerProxy(self.uri)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.process.poll() is None:
            with contextlib.suppress(OSError, xmlrpc.client.Error):
                if master.getParam("/fixture", "/run_id")[0] == 1 and master.lookupNode("/fixture", "/rosout")[0] == 1:
                    self._pids = _descendants(self.process.pid)
                    return True
            time.sleep(0.1)
        return False

    def alive(self) -> bool:
        """Whether the master answers now."""
        with contextlib.suppress(OSError, xmlrpc.client.Error):
            return xmlrpc.client.ServerProxy(self.uri).getPid("/fixture")[0] == 1
        return False

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """Stop roscore, rosmaster and rosout now (idempotent)."""
        pids = set(self._pids) | set(_descendants(self.process.pid)) | set(self._logging_here())
        for pgid in {self.process.pid, *pids}:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, sig)
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout=10)

    def _logging_here(self) -> list[int]:
        """Processes whose command line names this master's log folder (a node orphaned by a killed roslaunch)."""
        mark, found = f"__log:={self['ROS_LOG_DIR']}/".encode(), []
        for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
            with contextlib.suppress(OSError, ValueError):
                if mark in cmdline.read_bytes():
                    found.append(int(cmdline.parent.name))
        return found

    def stop(self) -> None:
        """Shut down as Ctrl-C would (roslaunch stops its nodes), then make sure with SIGKILL."""
        if self.process.poll() is None:
            pids = set(self._pids) | set(_descendants(self.process.pid))
            self._pids = list(pids)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=10)
        self.kill()


@contextlib.contextmanager
def start_roscore(home: Path) -> Iterator[RosMaster]:
    """A private roscore with ROS_HOME in ``home``, stopped (the whole process tree) on exit."""
    master = RosMaster(Path(home))
    try:
        yield master
    finally:
        master.stop()


@pytest.fixture
def roscore(ros_env, tmp_path) -> Iterator[RosMaster]:
    """A private roscore for one test, on a free port; yields its env dict (see :class:`RosMaster`)."""
    with start_roscore(tmp_path / "ros") as master:
        yield master


@pytest.fixture(scope="module")
def roscore_module(ros_env, tmp_path_factory) -> Iterator[RosMaster]:
    """One private roscore shared by a test module (start-up takes about a second)."""
    with start_roscore(tmp_path_factory.mktemp("ros")) as master:
        yield master


#: a ROS node that writes, in the stand-in's record format (``tests/ros/standin/check.py``), every goal, cancel and
#: result on the robot's actions, with the joint positions when each goal arrived, plus ``ros-sim``'s contact reports
#: and injected faults (``/bedtask_sim/contact``, ``/bedtask_sim/fault_active``) and the moment the master stops
#: answering, all on the ROS clock; argv: robot, record path.  It prints ``recording`` once subscribed.
GOAL_RECORDER = """
import json, os, signal, sys, threading, time, xmlrpc.client
import rospy
import actionlib_msgs.msg as am, control_msgs.msg as control, move_base_msgs.msg as mb, sensor_msgs.msg as sensor
import std_msgs.msg as std, tmc_control_msgs.msg as tmc
from bedtask_drivers.ros.robots import INTERFACES
iface = INTERFACES[sys.argv[1]]
out, lock, state = open(sys.argv[2], "a"), threading.RLock(), {}
rospy.init_node("goal_recorder", anonymous=True, disable_signals=True)

def on_sigint(*_):  # every line is written whole and flushed under the lock: stop at once (rospy's threads can
    with lock:      # keep an exiting interpreter waiting for seconds)
        out.flush()
        os._exit(0)

signal.signal(signal.SIGINT, on_sigint)
STATES = {2: "canceled", 8: "canceled", 3: "succeeded", 4: "aborted", 5: "rejected"}

def write(**ev):
    with lock:
        out.write(json.dumps(ev) + "\\n")
        out.flush()

def on_state(msg):
    with lock:
        state.update(zip(msg.name, msg.position))

def on_goal(action, role):
    def cb(msg):
        t, g = rospy.get_time(), msg.goal
        ev = {"type": "goal", "role": role, "action": action, "receipt": t, "id": msg.goal_id.id}
        if role in ("arm", "head", "base", "hand"):
            traj = g.trajectory
            with lock:
                q0 = [state.get(n) for n in traj.joint_names]
            ev.update(stamp=traj.header.stamp.to_sec(), joints=list(traj.joint_names), q0=q0,
                      points=[{"t": p.time_from_start.to_sec(), "p": list(p.positions), "v": list(p.velocities)}
                              for p in traj.points])
        elif role == "gripper_command":
            ev.update(position=g.command.position, max_effort=g.command.max_effort,
                      opening=g.command.position >= 0.5 * iface.finger_open)
        elif role == "grasp":
            ev.update(effort=g.effort)
        write(**ev)
    return cb

def on_cancel(action):
    return lambda msg: write(type="cancel", action=action, t=rospy.get_time(), id=msg.id)

def on_result(action):
    return lambda msg: write(type="result", action=action, t=rospy.get_time(),
                             state=STATES.get(msg.status.status, str(msg.status.status)), id=msg.status.goal_id.id,
                             error_code=getattr(msg.result, "error_code", None),
                             error_string=getattr(msg.result, "error_string", None))

rospy.Subscriber(iface.joint_states, sensor.JointState, on_state, queue_size=50)
FJT = (control.FollowJointTrajectoryActionGoal, control.FollowJointTrajectoryActionResult)
actions = [(iface.arm_action, "arm", *FJT), (iface.head_action, "head", *FJT),
           (iface.move_base_action, "move_base", mb.MoveBaseActionGoal, mb.MoveBaseActionResult)]
if iface.base_trajectory_action:
    actions.append((iface.base_trajectory_action, "base", *FJT))
if iface.gripper_kind == "apply_effort":
    actions += [(iface.gripper_action, "grasp", tmc.GripperApplyEffortActionGoal, tmc.GripperApplyEffortActionResult),
                (iface.gripper_trajectory_action, "hand", *FJT)]
else:
    actions.append((iface.gripper_action, "gripper_command", control.GripperCommandActionGoal,
                    control.GripperCommandActionResult))
for ns, role, goal_type, result_type in actions:
    rospy.Subscriber(ns + "/goal", goal_type, on_goal(ns, role), queue_size=50)
    rospy.Subscriber(ns + "/cancel", am.GoalID, on_cancel(ns), queue_size=50)
    rospy.Subscriber(ns + "/result", result_type, on_result(ns), queue_size=50)
rospy.Subscriber("/bedtask_sim/contact", std.String,
                 lambda m: write(type="contact", t=rospy.get_time(), what=m.data), queue_size=10)
def on_fault(msg):  # "KIND" or "KIND goal=ID" (the goal that carries the fault)
    kind, _, goal_id = msg.data.partition(" goal=")
    write(type="fault", kind=kind, t=rospy.get_time(), **({"goal_id": goal_id} if goal_id else {}))

rospy.Subscriber("/bedtask_sim/fault_active", std.String, on_fault, queue_size=10)
print("recording", flush=True)
master = xmlrpc.client.ServerProxy(__import__("os").environ["ROS_MASTER_URI"])
while True:  # the master's death, once (the peer-to-peer topics above go on without it)
    try:
        master.getPid("/goal_recorder")
    except OSError:
        write(type="fault", kind="master_lost", t=rospy.get_time())
        break
    time.sleep(0.1)
rospy.spin()
"""


@contextlib.contextmanager
def record_goals(env: dict, robot: str, record: Path) -> Iterator[Path]:
    """:data:`GOAL_RECORDER` on ``env``'s master writing ``record`` until the block ends (subscribed before it
    begins); read it with ``tests/ros/standin/check.py``'s ``load`` and ``check``."""
    record.write_text("")
    proc = subprocess.Popen([sys.executable, "-c", PRELUDE + GOAL_RECORDER, robot, str(record)], cwd=REPO,
                            env=dict(env), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        line = proc.stdout.readline().strip()
        assert line == "recording", line + proc.stdout.read()[-3000:]
        time.sleep(1.0)  # the subscriptions connect
        yield record
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


@pytest.fixture(name="goal_recorder", scope="session")
def goal_recorder_fixture():
    """:func:`record_goals` (``with goal_recorder(env, robot, record_path): ...``)."""
    return record_goals
