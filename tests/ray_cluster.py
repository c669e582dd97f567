"""A two-node Ray cluster on this machine, for tests and benchmarks: a head (``ray start --head``) and a
second node (``ray start --address``), each with its own temporary folder and free ports, each in its own
process session so that stopping them stops nothing else (not ``ray stop``, which stops every Ray here).
The cluster has its own authentication token (Ray's token authentication); :func:`cluster_env` is the
environment a client needs to join it.

    with two_node_cluster(tmp_path) as address:
        subprocess.run([..., "bedtask", "run", ..., "--ray-address", address], env=cluster_env(tmp_path))
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

RAY = str(Path(sys.executable).with_name("ray"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def node_ip() -> str:
    """The address Ray gives this machine's nodes (its own choice of this machine's addresses)."""
    from ray._private.services import get_node_ip_address

    return get_node_ip_address()


def _ports() -> list[str]:
    return ["--node-manager-port", str(free_port()), "--object-manager-port", str(free_port()),
            "--dashboard-agent-listen-port", str(free_port()), "--dashboard-agent-grpc-port", str(free_port()),
            "--runtime-env-agent-port", str(free_port()), "--metrics-export-port", str(free_port())]


def cluster_env(root: Path) -> dict[str, str]:
    """The environment of a process that joins the cluster under ``root`` (its token)."""
    token = Path(root) / "auth_token"
    if not token.is_file():
        Path(root).mkdir(parents=True, exist_ok=True)
        token.write_text(secrets.token_hex(32))
        token.chmod(0o600)
    return {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "token",
            "RAY_AUTH_TOKEN_PATH": str(token), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _start(args: list[str], temp: Path, log: Path) -> subprocess.Popen:
    temp.mkdir(parents=True, exist_ok=True)
    env = cluster_env(temp.parent)
    return subprocess.Popen([RAY, "start", "--block", "--disable-usage-stats", "--temp-dir", str(temp),
                             "--object-store-memory", str(200 * 1024 * 1024), *args, *_ports()],
                            stdout=log.open("wb"), stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _wait_cpus(address: str, cpus: int, timeout: float, env: dict, node: subprocess.Popen, log: Path) -> None:
    code = ("import ray, sys, time\n"
            f"ray.init(address={address!r}, logging_level='ERROR', log_to_driver=False)\n"
            f"t = time.time()\n"
            f"while ray.cluster_resources().get('CPU', 0) < {cpus} and time.time() - t < {timeout}:\n"
            "    time.sleep(0.2)\n"
            f"sys.exit(0 if ray.cluster_resources().get('CPU', 0) >= {cpus} else 1)\n")
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and node.poll() is None and "--block" not in log.read_text(errors="replace"):
        time.sleep(0.2)  # `ray start` logs "--block" once its node is up
    if node.poll() is not None:
        raise RuntimeError(f"ray start failed: {log.read_text(errors='replace')[-800:]}")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=timeout + 60, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"the cluster at {address} did not reach {cpus} CPU(s): {r.stderr.decode()[-500:]}")


def _stop(p: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGTERM)
    try:
        p.wait(15)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(5)


@contextlib.contextmanager
def two_node_cluster(root: Path, cpus_per_node: int = 1, timeout: float = 120) -> Iterator[str]:
    """Start a head and a second node under ``root`` (their temporary folders and logs: keep the path short,
    Ray's sockets live there and a socket's path has at most 107 bytes); yield the head's address; stop both."""
    root = Path(root)
    port = free_port()
    address = f"{node_ip()}:{port}"
    nodes = [_start(["--head", "--port", str(port), "--num-cpus",
                     str(cpus_per_node), "--include-dashboard", "false",
                     "--dashboard-port", str(free_port())], root / "head", root / "head.log")]
    try:
        _wait_cpus(address, cpus_per_node, timeout, cluster_env(root), nodes[0], root / "head.log")
        nodes.append(_start(["--address", address, "--num-cpus",
                             str(cpus_per_node)], root / "node2", root / "node2.log"))
        _wait_cpus(address, 2 * cpus_per_node, timeout, cluster_env(root), nodes[1], root / "node2.log")
        yield address
    finally:
        for p in reversed(nodes):
            _stop(p)
        time.sleep(0.5)
