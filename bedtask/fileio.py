"""Durable writes: a file is replaced whole or left as it was, and what is written survives a crash.

Used by every output of bedtask that a later command reads back: a run's
``run.json`` and ``summary.md``, a dataset's ``meta.json``, ``labels.json`` and
manifest.  Appended JSON lines (``results.jsonl``) have their own whole-line
writer, :class:`bedtask.run.LineFile`.  One process at a time writes a folder
(a run folder, a dataset): :class:`FolderLock`.
"""

from __future__ import annotations

import errno
import fcntl
import io
import json
import os
import shlex
import socket
import sys
from pathlib import Path
from typing import Any

from .errors import BedtaskError, ConfigError

#: The lock file of a folder that one process at a time writes (a run folder, a dataset).
LOCK = ".lock"


class OutputError(BedtaskError):
    """An output file could not be written (full disk, read-only folder, ...); nothing torn is left behind."""


def why(exc: OSError) -> str:
    """The short reason of an ``OSError`` (``"No space left on device"``)."""
    return exc.strerror or str(exc)


def fsync_dir(path: str | Path) -> None:
    """fsync a folder, so that the names created or renamed in it survive a crash."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: str | Path) -> None:
    """fsync a file written by someone else (e.g. OpenCV's ``imwrite``)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | Path, text: str) -> bool:
    """Replace ``path``'s content with ``text`` atomically: a temporary file beside it, fsynced, renamed over it,
    the folder fsynced; a kill at any moment leaves the old file or the new one, whole.  Nothing is written
    when the file already holds ``text``.  Returns whether it wrote; raises :class:`OutputError` (one line)
    when it cannot."""
    path = Path(path)
    try:
        if path.read_text(encoding="utf-8") == text:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        # io.open, looked up at each call, so that tests can make the file system refuse or tear a write
        with io.open(tmp, "w", encoding="utf-8", newline="") as f:  # noqa: UP020
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise OutputError(f"cannot write {path}: {why(exc)}") from None
    return True


def write_json(path: str | Path, obj: Any) -> bool:
    """:func:`write_atomic` of ``obj`` as indented JSON."""
    return write_atomic(path, json.dumps(obj, indent=2) + "\n")


#: The locks this process holds: resolved folder -> [lock file descriptor, nesting depth].
_HELD: dict[Path, list[int]] = {}


def _holder(fd: int) -> str:
    """Who holds the lock on ``fd``, as its lock file says: ``pid N on host H: COMMAND`` (a lock file of an
    older bedtask holds only the pid)."""
    text = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
    try:
        info, _ = json.JSONDecoder().raw_decode(text)
    except ValueError:
        info = {"pid": text.split()[0] if text else "unknown"}
    if not isinstance(info, dict):
        info = {"pid": text}
    out = f"(pid {info.get('pid', 'unknown')})"
    if info.get("host"):
        out += f" on host {info['host']}"
    if info.get("command"):
        out += f": {info['command']}"
    return out


def _me() -> bytes:
    argv = [Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python", *sys.argv[1:]]
    command = shlex.join(argv)
    command = command if len(command) <= 200 else command[:197] + "..."
    return (json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": command}) + "\n").encode()


class FolderLock:
    """An exclusive lock on a folder for the one process that writes it (``with FolderLock(root, "dataset"):``).

    ``fcntl.flock`` on ``root/.lock``, not waiting: a folder locked by another process is a
    :class:`~bedtask.errors.ConfigError` naming that process (its pid, host and command line, written into
    the lock file): ``dataset DATA is being written by another process (pid N) on host H: COMMAND``.  The kernel
    drops the lock when its holder dies, however it dies, so a stale lock file locks nothing (and the file
    stays).  ``what`` names the folder in that line.  With ``reentrant`` (a dataset's: collect's writer inside
    its own lock) a process may take it again; without (a run folder), a second taker in the same process
    (another thread, a nested run) is refused like another process.  A lock file that cannot be created is an
    :class:`OutputError`."""

    def __init__(self, root: str | Path, what: str = "folder", reentrant: bool = True) -> None:
        self.root = Path(root)
        self.what = what
        self.reentrant = reentrant
        self._key: Path | None = None

    def acquire(self) -> FolderLock:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            key = self.root.resolve()
        except OSError as exc:
            raise OutputError(f"cannot create {self.root}: {why(exc)}") from None
        held = _HELD.get(key)
        if held is not None and self.reentrant:
            held[1] += 1
            self._key = key
            return self
        try:
            fd = os.open(key / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(f"cannot write {self.root / LOCK}: {why(exc)}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _holder(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise ConfigError(f"{self.what} {self.root} is being written by another process {holder}") from None
            raise ConfigError(f"{self.what} {self.root}: cannot lock {LOCK} ({exc.strerror})") from None
        me = _me()
        try:
            if os.pread(fd, len(me) + 1, 0) != me:  # the same holder again: the file is left as it is
                os.pwrite(fd, me, 0)
                os.ftruncate(fd, len(me))
        except OSError:
            pass  # who holds it is only told to the next writer; the lock itself holds
        _HELD[key] = [fd, 1]
        self._key = key
        return self

    def release(self) -> None:
        key, self._key = self._key, None
        if key is None or key not in _HELD:
            return
        held = _HELD[key]
        held[1] -= 1
        if held[1] == 0:
            del _HELD[key]
            fcntl.flock(held[0], fcntl.LOCK_UN)
            os.close(held[0])

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
