"""A local Ray's session folder and its warden: a local :class:`~bedtask.run.parallel.Engine`'s Ray runs in a
session folder of its own (:func:`session_folder`), and a small warden process (:class:`Warden`, no Ray in it)
stops what is left of that Ray and removes the folder when the engine closes or its process dies, even by SIGKILL."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: How the session folders of local engines are named (in $RAY_TMPDIR, else the temporary folder).
SESSION_PREFIX = "bedtask-ray-"


def _start_time(pid: int) -> str | None:
    """A process's start time (clock ticks since boot), which tells it from a later one with its pid."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _temp_root() -> str:
    """Where local engines' session folders go: $RAY_TMPDIR (Ray's own setting), else the temporary folder,
    else /tmp where that is too long for Ray's socket paths (107 bytes, about 85 of them Ray's)."""
    root = os.environ.get("RAY_TMPDIR") or tempfile.gettempdir()
    return root if len(root) <= 20 or not os.path.isdir("/tmp") else "/tmp"


def session_folder() -> str:
    """A new session folder for a local Ray, owned by this process (its pid and start time in ``owner``);
    the folders of engines whose process is gone (killed with their warden) are removed first."""
    root = _temp_root()
    _remove_stale(root)
    path = tempfile.mkdtemp(prefix=SESSION_PREFIX, dir=root)
    Path(path, "owner").write_text(f"{os.getpid()} {_start_time(os.getpid())}\n")
    return path


def _remove_stale(root: str) -> None:
    try:
        names = [n for n in os.listdir(root) if n.startswith(SESSION_PREFIX)]
    except OSError:
        return
    for name in names:
        path = os.path.join(root, name)
        try:
            if os.stat(path).st_uid != os.getuid():
                continue
            pid, started = Path(path, "owner").read_text().split()
        except (OSError, ValueError):
            continue  # not one of ours, or being made
        if not pid.isdigit() or _start_time(int(pid)) != started:
            shutil.rmtree(path, ignore_errors=True)


#: The warden: until the engine's process closes its stdin or dies (EOF), it notes every second the processes
#: below that Ray's raylet (with their start times); then it SIGKILLs those of them still there and any other
#: process naming the Ray's session folder or its raylet, after a grace second, and removes the engine's
#: folder.  Only the standard library: it starts in a few milliseconds.
_WARDEN = r"""
import os, select, shutil, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
folder = sys.argv[1] if len(sys.argv) > 1 else ""
marks, raylets, known, buf = [], set(), {}, b""
if folder:
    marks.append(folder.rstrip("/").encode() + b"/")
def stat(pid):
    try:
        with open("/proc/%d/stat" % pid, "rb") as f:
            rest = f.read().rsplit(b")", 1)[1].split()
        return int(rest[1]), rest[19], rest[0]
    except (OSError, IndexError, ValueError):
        return None
def note():
    below = {p for p in raylets}
    procs = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = stat(int(d))
            if st is not None:
                procs[int(d)] = st
    grew = True
    while grew:
        grew = False
        for pid, (ppid, start, state) in procs.items():
            if ppid in below and pid not in below:
                below.add(pid)
                known[pid] = start
                grew = True
while True:
    ready = select.select([0], [], [], 1.0)[0]
    if ready:
        chunk = os.read(0, 4096)
        if not chunk:
            break
        buf += chunk
        *lines, buf = buf.split(b"\n")
        for line in lines:
            kind, _, value = line.decode().partition(" ")
            if kind == "session" and value:
                marks.append(value.rstrip("/").encode() + b"/")
            elif kind == "raylet" and value.isdigit():
                raylets.add(int(value))
    if raylets:
        note()
tags = {("RAY_RAYLET_PID=%d" % r).encode() for r in raylets}
def ours(pid):
    st = stat(pid)
    if st is None or st[2] == b"Z":
        return False
    if known.get(pid) == st[1]:
        return True
    try:
        with open("/proc/%d/cmdline" % pid, "rb") as f:
            if any(m in f.read() for m in marks):
                return True
        if tags:
            with open("/proc/%d/environ" % pid, "rb") as f:
                return bool(tags & set(f.read().split(b"\0")))
    except OSError:
        pass
    return False
me, t0 = os.getpid(), time.monotonic()
while marks or known or tags:
    pids = [int(d) for d in os.listdir("/proc") if d.isdigit() and int(d) != me and ours(int(d))]
    if not pids or time.monotonic() - t0 > 10:
        break
    if time.monotonic() - t0 > 1:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    time.sleep(0.1)
if folder:
    shutil.rmtree(folder, ignore_errors=True)
"""


class Warden:
    """The warden process of a local Ray (see :data:`_WARDEN`): in a session of its own, so that Ctrl-C in a
    terminal does not reach it, and told the Ray's session folder and raylet once it has started."""

    def __init__(self, folder: str | None) -> None:
        self.folder = folder
        self.proc = subprocess.Popen([sys.executable, "-S", "-c", _WARDEN, *([folder] if folder else [])],
                                     stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True)

    def watch(self) -> None:
        """Tell the warden what to stop: this process's Ray session folder and its raylet (Ray's own
        records of the node it started)."""
        lines = []
        try:
            from ray._private import worker

            node = worker._global_node
            lines.append(f"session {node.get_session_dir_path()}")
            lines += [f"raylet {p.process.pid}" for p in node.all_processes.get("raylet", [])]
        except Exception:  # noqa: BLE001 - Ray's internals moved: the folder is still removed
            pass
        try:
            self.proc.stdin.write("".join(line + "\n" for line in lines).encode())
            self.proc.stdin.flush()
        except OSError:
            pass

    def close(self, timeout: float = 15) -> None:
        """Let the warden finish (stop what is left, remove the folder) and wait for it."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.folder:
            shutil.rmtree(self.folder, ignore_errors=True)
