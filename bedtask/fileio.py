"""Durable writes: a file is replaced whole or left as it was, and what is written survives a crash.

Used by every output of bedtask that a later command reads back: a run's
``run.json`` and ``summary.md``, a dataset's ``meta.json``, ``labels.json`` and
manifest.  Appended JSON lines (``results.jsonl``) have their own whole-line
writer, :class:`bedtask.run.LineFile`.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

from .errors import BedtaskError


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
