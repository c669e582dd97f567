"""Writing a pick-point dataset folder (:mod:`bedtask.learning.dataset`): its manifest rows and their images.


Writes are append-only and crash-safe: a sample's images are written to
temporary names, fsynced and renamed into place, and their folder fsynced,
*before* its manifest row is appended, flushed and fsynced, so killing the
writer (or losing power) at any moment loses at most the sample being written.
A torn last row (no newline) is cut off when the manifest is next opened for
appending, and images without a row are simply rewritten.  ``meta.json`` and
every other whole file are replaced atomically (:func:`bedtask.fileio.write_atomic`: a temporary
file, fsynced, renamed over the old one), and only when their content changes.

One process at a time writes a dataset: :class:`ManifestWriter` (so ``bedtask
collect``) and ``bedtask relabel`` hold an exclusive lock on ``DATA/.lock``
(:class:`DatasetLock`, a :class:`bedtask.fileio.FolderLock`); another writer is refused with the lock
holder's pid, host and command line.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..fileio import FolderLock, fsync_dir, fsync_file
from ..imageio import save_depth, save_rgb
from ..types import Observation, Side
from .dataset import COLUMNS, MANIFEST, optional_float


class DatasetLock(FolderLock):
    """An exclusive lock on a dataset folder for the one process that writes it (``with DatasetLock(root):``):
    a :class:`~bedtask.fileio.FolderLock` on ``root/.lock``; another writer is refused in one line naming the
    holder (``dataset DATA is being written by another process (pid N) ...``).  Re-entrant within a process
    (collect's writer inside its own lock)."""

    def __init__(self, root: str | Path) -> None:
        super().__init__(root, what="dataset", reentrant=True)


def sample_id(rollout: str, pull: int) -> str:
    """The id of pull ``pull`` of rollout ``rollout`` (also the stem of its image files)."""
    return f"{rollout}_p{int(pull):02d}"


def _fmt(x) -> str:
    if x is None:
        return ""
    if isinstance(x, bool | np.bool_):
        return "1" if x else "0"
    if isinstance(x, float | np.floating):
        return f"{float(x):.6g}"
    return str(x)


def make_row(*, robot: str, blanket: str, seed: int | None, rollout: str, pull: int, obs: Observation,
             label, truth_uv, truth_visible: bool, side_coverage: float | None, coverage: float | None,
             threshold: float | None) -> dict:
    """A manifest row (all values as strings) for one sample; ``label`` is a :class:`~bedtask.learning.labels.Label`.
    ``None`` (not measured: the seed, coverage and threshold of a recorded frame; ``obs.camera_pose`` of a
    frame whose pose is unknown) is an empty column, and so is ``covered`` without a coverage."""
    sid = sample_id(rollout, pull)
    intr, pose = obs.intrinsics, obs.camera_pose
    measured = side_coverage is not None and threshold is not None
    err = _label_error(label, truth_uv)
    row = {
        "sample": sid, "robot": robot, "blanket": blanket, "seed": seed, "rollout": rollout, "pull": pull,
        "side": Side.parse(obs.side).value, "rgb": f"images/{robot}/{sid}_rgb.png",
        "depth": f"images/{robot}/{sid}_depth.png", "width": intr.width, "height": intr.height,
        "label_found": bool(label.found), "label_u": label.u, "label_v": label.v, "label_reason": label.reason,
        "true_u": None if truth_uv is None else float(truth_uv[0]),
        "true_v": None if truth_uv is None else float(truth_uv[1]),
        "true_visible": bool(truth_visible), "label_error_px": err,
        "side_coverage": _opt(side_coverage), "coverage": _opt(coverage), "coverage_threshold": _opt(threshold),
        "covered": bool(side_coverage >= threshold) if measured else None,
        "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
    }
    for i, k in enumerate(("cam_x", "cam_y", "cam_z")):
        row[k] = None if pose is None else float(pose.position[i])
    for i in range(3):
        for j in range(3):
            row[f"r{i}{j}"] = None if pose is None else float(pose.rotation[i, j])
    return {k: _fmt(row[k]) for k in COLUMNS}


def _opt(x) -> float | None:
    return None if x is None else float(x)


def _label_error(label, truth_uv) -> float | None:
    """Pixel distance of a found label from the true corner (``None`` without either)."""
    if not label.found or truth_uv is None:
        return None
    return float(np.hypot(label.u - truth_uv[0], label.v - truth_uv[1]))


def with_label(row: dict, label) -> dict:
    """A copy of manifest ``row`` with its label columns replaced by ``label`` (a
    :class:`~bedtask.learning.labels.Label`), the error against the row's true corner included."""
    u, v = optional_float(row["true_u"]), optional_float(row["true_v"])
    new = dict(row)
    new.update({"label_found": _fmt(bool(label.found)), "label_u": _fmt(label.u), "label_v": _fmt(label.v),
                "label_reason": _fmt(label.reason),
                "label_error_px": _fmt(_label_error(label, None if u is None or v is None else (u, v)))})
    return new


def rewrite_manifest(root: str | Path, rows: list[dict], backup_stem: str) -> Path:
    """Replace ``root``'s whole manifest with ``rows`` (dicts with the :data:`COLUMNS`), keeping the old one
    as ``BACKUP_STEM-TIME.csv`` beside it; returns that path.  The new manifest is written to a temporary
    file, fsynced and renamed into place, so a kill at any moment leaves one complete manifest."""
    import shutil
    import time

    root = Path(root)
    with DatasetLock(root):
        stamp = time.strftime("%Y%m%d-%H%M%S")
        backup, n = root / f"{backup_stem}-{stamp}.csv", 1
        while backup.exists():
            n += 1
            backup = root / f"{backup_stem}-{stamp}-{n}.csv"
        shutil.copyfile(root / MANIFEST, backup)
        fsync_file(backup)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([r[k] for k in COLUMNS])
        tmp = root / (MANIFEST + ".tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, root / MANIFEST)
        fsync_dir(root)
    return backup


def _make_dirs(folder: Path) -> None:
    """``folder`` and its missing parents, each new one's parent fsynced so that the new name lasts."""
    if folder.is_dir():
        return
    _make_dirs(folder.parent)
    try:
        folder.mkdir()
    except FileExistsError:
        return
    fsync_dir(folder.parent)


def write_images(root: str | Path, row: dict, rgb: np.ndarray, depth: np.ndarray) -> None:
    """Write a sample's images durably to the paths its row names: each to a temporary name, fsynced, renamed
    into place, then their folder fsynced — all before the caller appends the row."""
    root = Path(root)
    folders = []
    for key, data, save in (("rgb", rgb, save_rgb), ("depth", depth, save_depth)):
        final = root / row[key]
        _make_dirs(final.parent)
        tmp = final.with_name(final.stem + ".tmp.png")
        save(tmp, data)
        fsync_file(tmp)
        os.replace(tmp, final)
        if final.parent not in folders:
            folders.append(final.parent)
    for folder in folders:
        fsync_dir(folder)


class ManifestWriter:
    """Appends rows to ``DATA/manifest.csv``, one fsynced line at a time (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.path = self.root / MANIFEST
        self._f = None
        self._lock = DatasetLock(self.root).acquire()  # refuses a folder another process writes
        try:
            self._repair()
            new = not self.path.exists() or self.path.stat().st_size == 0
            self._f = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - closed in close()
            if new:
                self._write_line(",".join(COLUMNS))
                fsync_dir(self.root)
            else:
                header = self.path.read_text(encoding="utf-8").split("\n", 1)[0]
                if tuple(header.split(",")) != COLUMNS:
                    raise ConfigError(f"{self.path}: not a bedtask manifest (its header has other columns)")
        except BaseException:
            self.close()
            raise

    def _repair(self) -> None:
        """Cut off a torn last line (a write killed half-way)."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as f:
                f.truncate(keep)

    def _write_line(self, line: str) -> None:
        self._f.write(line + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def append(self, row: dict) -> None:
        """Append one row (a dict with the :data:`COLUMNS`)."""
        buf = io.StringIO()
        csv.writer(buf, lineterminator="").writerow([row[k] for k in COLUMNS])
        self._write_line(buf.getvalue())

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        self._lock.release()

    def __enter__(self) -> ManifestWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
