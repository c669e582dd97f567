"""``bedtask ros-sim`` checks what it needs before it starts anything, and the roscore it started goes with it.

A ROS installation that is present but broken (a Debian module whose own dependency is missing) is stood in for
by a package on PYTHONPATH that fails to import, as such a module does.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

pytestmark = pytest.mark.usefixtures("ros_env")


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _gone(port: int, within: float = 10.0) -> bool:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        if not _listening(port):
            return True
        time.sleep(0.2)
    return False


def _env(tmp_path, port: int, pythonpath: str | None = None) -> dict:
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOME=str(tmp_path / "ros"),
               ROS_LOG_DIR=str(tmp_path / "ros" / "log"), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    return env


def _ros_sim(env: dict, *args: str, code: str | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "bedtask.cli", "ros-sim", *args]
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout,
                          start_new_session=True)


def test_broken_ros_is_one_line_and_starts_no_roscore(tmp_path):
    broken = tmp_path / "broken" / "tf2_ros"
    broken.mkdir(parents=True)
    (broken / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'tf2_py'\", name='tf2_py')\n")
    port = free_port()
    done = _ros_sim(_env(tmp_path, port, str(broken.parent)), "--robot", "hsr")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "tf2_ros" in lines[0] and "bash scripts/setup.sh --ros" in lines[0], done.stderr
    assert "started roscore" not in done.stderr
    assert not _listening(port), "a roscore was left running"


def test_a_bad_option_starts_no_roscore(tmp_path):
    port = free_port()
    done = _ros_sim(_env(tmp_path, port), "--robot", "hsr", "--fault", "nonsense")
    assert done.returncode == 2 and "--fault 'nonsense'" in done.stderr, done.stderr
    assert "started roscore" not in done.stderr and not _listening(port)


_BRIDGE_FAILS = """
import sys
import bedtask_drivers.ros.bridge.node as node
class Broken:
    def __init__(self, **kw):
        raise RuntimeError("the bridge failed to start")
node.SimBridge = Broken
from bedtask.cli import main
try:
    main(["ros-sim", "--robot", "hsr"])
except RuntimeError as exc:
    print("raised:", exc)
"""


@pytest.mark.slow
def test_the_roscore_it_started_stops_when_the_bridge_fails(tmp_path):
    port = free_port()
    done = _ros_sim(_env(tmp_path, port), code=_BRIDGE_FAILS)
    assert "started roscore" in done.stderr and "raised: the bridge failed to start" in done.stdout, done.stderr
    assert _gone(port), "the roscore ros-sim started outlived it"
