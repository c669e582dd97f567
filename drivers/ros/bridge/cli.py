"""``bedtask ros-sim``: start the simulated robot's ROS node (and a ``roscore`` if none answers).

Registered through the ``bedtask.commands`` entry-point group, so that the
``bedtask`` command offers it without importing ROS or MuJoCo until it runs.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse

HELP = "serve the simulated bed as a real robot's ROS 1 interfaces (for --driver hsr|fetch)"
DESCRIPTION = (
    "Start a ROS node that is the HSR (or the Fetch) to a driver: its controllers, gripper, move_base, head "
    "camera, joint_states and tf, from the MuJoCo bed; plus a top-down camera, a seeded reset service, the "
    "operator's short pulls for `bedtask collect --driver` (/bedtask_sim/operator_pull) and the red mark's true "
    "pixel (/bedtask_sim/mark). "
    "Starts roscore first when no master answers at ROS_MASTER_URI. Then, in another shell: "
    "bedtask run trees/bed_making.yaml --driver hsr")


def add_arguments(p) -> None:
    p.add_argument("--robot", choices=("hsr", "fetch"), default="hsr", help="the robot to serve (default hsr)")
    p.add_argument("--blanket", default="white", help="blanket preset: white, yb, teal (default white)")
    p.add_argument("--bed-pose", type=float, nargs=3, metavar=("X", "Y", "YAW"), default=(1.5, 0.8, 0.3),
                   help="the bed frame's pose in the map frame (m, m, rad; set as /bedtask/bed_pose)")
    p.add_argument("--hold-speed", type=float, default=1.0,
                   help="at most this many times real time while the hand holds cloth (default 1)")
    p.add_argument("--fault", default="none",
                   help="start with a fault: none, arm_silent, arm_abort, camera_stop, tf_stale; KIND@grasp waits "
                        "for the hand's next closing (or publish one to /bedtask_sim/fault)")
    p.add_argument("--no-roscore", action="store_true", help="fail instead of starting roscore")


def _master_up(uri: str) -> bool:
    url = urllib.parse.urlparse(uri)
    try:
        with socket.create_connection((url.hostname, url.port or 11311), timeout=0.5):
            return True
    except OSError:
        return False


def _preflight(args) -> None:
    """Everything ``ros-sim`` needs, checked before it starts anything: ROS 1 (every module imports), the
    simulation (MuJoCo), and the options.  One-line ConfigErrors naming the fix."""
    from bedtask.errors import ConfigError

    from ..rosenv import require_ros

    require_ros("bedtask ros-sim")
    try:
        from bedtask_drivers.sim.blankets import get_blanket
        from bedtask_drivers.sim.robots import SimRobot  # noqa: F401 - MuJoCo and the simulated robots import
    except ImportError as exc:
        raise ConfigError(f"bedtask ros-sim needs the simulation ({exc}): bash scripts/setup.sh --ros") from None
    from .node import FAULTS, parse_fault

    try:
        parse_fault(args.fault)
    except ValueError:
        raise ConfigError(f"--fault {args.fault!r} is not one of {', '.join(FAULTS)} (each optionally "
                          "KIND@grasp)") from None
    get_blanket(args.blanket)  # an unknown blanket is a ConfigError naming the presets


def _start_roscore(uri: str):
    """Start ``roscore`` on ``uri``'s port and wait for it to answer; the process (its own group)."""
    from bedtask.errors import ConfigError

    roscore = shutil.which("roscore")
    if roscore is None:
        raise ConfigError("roscore is not installed: bash scripts/setup.sh --ros")
    port = urllib.parse.urlparse(uri).port or 11311
    core = subprocess.Popen([roscore, "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            start_new_session=True)
    deadline = time.monotonic() + 30
    while not _master_up(uri):
        if core.poll() is not None or time.monotonic() > deadline:
            _stop_roscore(core)
            raise ConfigError(f"roscore did not start on port {port}")
        time.sleep(0.1)
    print(f"[ros-sim] started roscore at {uri}", file=sys.stderr)
    return core


def _stop_roscore(core) -> None:
    try:
        os.killpg(core.pid, signal.SIGTERM)
        core.wait(10)
    except ProcessLookupError:
        pass
    except subprocess.TimeoutExpired:
        os.killpg(core.pid, signal.SIGKILL)
        core.wait(10)


def run(args) -> int:
    from bedtask.errors import ConfigError

    _preflight(args)  # nothing is started before this passes
    uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")
    os.environ["ROS_MASTER_URI"] = uri
    core = None
    if not _master_up(uri):
        if args.no_roscore:
            raise ConfigError(f"no ROS master answers at {uri} (start roscore, or drop --no-roscore)")
        core = _start_roscore(uri)
    try:
        return _serve(args, uri)
    finally:  # the roscore this command started goes with it, however it ends
        if core is not None:
            _stop_roscore(core)


def _serve(args, uri: str) -> int:
    from bedtask.errors import ConfigError

    from .node import SimBridge

    try:
        bridge = SimBridge(robot=args.robot, blanket=args.blanket, bed_pose=tuple(args.bed_pose),
                           hold_speed=args.hold_speed, fault=args.fault)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    print(f"[ros-sim] serving the simulated {args.robot} at {uri}; try: "
          f"bedtask run trees/bed_making.yaml --driver {args.robot} --strategy analytic", file=sys.stderr, flush=True)

    def _stop(*_):
        bridge.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        bridge.spin()
    finally:
        bridge.world.close()
    return 0
