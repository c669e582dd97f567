"""The pick-point dataset on disk: PNG images and one manifest table.

Layout of a dataset folder::

    DATA/
      manifest.csv        one row per sample (columns: :data:`COLUMNS`)
      meta.json           how it was collected (command, robots, blanket, threshold, ...)
      images/ROBOT/       ROLLOUT_pPP_rgb.png (8-bit RGB) and ROLLOUT_pPP_depth.png (16-bit, millimetres)

Every sample carries the robot, blanket, seed, rollout id and pull index;
the pick-point label found in the RGB image by :mod:`bedtask.learning.labels`
(``label_u``/``label_v``, empty when no mark was found); the simulator's true
nearest corner beside it (``true_u``/``true_v``, ``true_visible``) to measure
the labeller; the near side's coverage and the success label ``covered``
(``side_coverage >= coverage_threshold``); and the head camera's intrinsics and
pose, so a sample can be turned back into an :class:`~bedtask.types.Observation`.

Writes are append-only and crash-safe: a sample's images are written to
temporary names and renamed into place *before* its manifest row is
appended, flushed and fsynced, so killing the writer at any moment loses at
most the sample being written.  A torn last row (no newline) is cut off when
the manifest is next opened for appending, and images without a row are
simply rewritten.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..imageio import load_depth, load_rgb, save_depth, save_rgb
from ..types import CameraIntrinsics, Observation, Pose, Side

MANIFEST = "manifest.csv"
META = "meta.json"

#: The manifest's columns, in order.
COLUMNS = (
    "sample", "robot", "blanket", "seed", "rollout", "pull", "side", "rgb", "depth", "width", "height",
    "label_found", "label_u", "label_v", "label_reason", "true_u", "true_v", "true_visible", "label_error_px",
    "side_coverage", "coverage", "coverage_threshold", "covered",
    "fx", "fy", "cx", "cy", "cam_x", "cam_y", "cam_z",
    "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
)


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


def make_row(*, robot: str, blanket: str, seed: int, rollout: str, pull: int, obs: Observation,
             label, truth_uv, truth_visible: bool, side_coverage: float, coverage: float,
             threshold: float) -> dict:
    """A manifest row (all values as strings) for one sample; ``label`` is a :class:`~bedtask.learning.labels.Label`."""
    sid = sample_id(rollout, pull)
    intr, pose = obs.intrinsics, obs.camera_pose
    err = _label_error(label, truth_uv)
    row = {
        "sample": sid, "robot": robot, "blanket": blanket, "seed": seed, "rollout": rollout, "pull": pull,
        "side": Side.parse(obs.side).value, "rgb": f"images/{robot}/{sid}_rgb.png",
        "depth": f"images/{robot}/{sid}_depth.png", "width": intr.width, "height": intr.height,
        "label_found": bool(label.found), "label_u": label.u, "label_v": label.v, "label_reason": label.reason,
        "true_u": None if truth_uv is None else float(truth_uv[0]),
        "true_v": None if truth_uv is None else float(truth_uv[1]),
        "true_visible": bool(truth_visible), "label_error_px": err,
        "side_coverage": float(side_coverage), "coverage": float(coverage), "coverage_threshold": float(threshold),
        "covered": bool(side_coverage >= threshold),
        "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
        "cam_x": pose.position[0], "cam_y": pose.position[1], "cam_z": pose.position[2],
    }
    for i in range(3):
        for j in range(3):
            row[f"r{i}{j}"] = float(pose.rotation[i, j])
    return {k: _fmt(row[k]) for k in COLUMNS}


def _label_error(label, truth_uv) -> float | None:
    """Pixel distance of a found label from the true corner (``None`` without either)."""
    if not label.found or truth_uv is None:
        return None
    return float(np.hypot(label.u - truth_uv[0], label.v - truth_uv[1]))


def with_label(row: dict, label) -> dict:
    """A copy of manifest ``row`` with its label columns replaced by ``label`` (a
    :class:`~bedtask.learning.labels.Label`), the error against the row's true corner included."""
    u, v = _float(row["true_u"]), _float(row["true_v"])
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
    stamp = time.strftime("%Y%m%d-%H%M%S")
    backup, n = root / f"{backup_stem}-{stamp}.csv", 1
    while backup.exists():
        n += 1
        backup = root / f"{backup_stem}-{stamp}-{n}.csv"
    shutil.copyfile(root / MANIFEST, backup)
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
    return backup


def write_images(root: str | Path, row: dict, rgb: np.ndarray, depth: np.ndarray) -> None:
    """Write a sample's images atomically (temporary name, then rename) to the paths its row names."""
    root = Path(root)
    for key, data, save in (("rgb", rgb, save_rgb), ("depth", depth, save_depth)):
        final = root / row[key]
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(final.stem + ".tmp.png")
        save(tmp, data)
        os.replace(tmp, final)


class ManifestWriter:
    """Appends rows to ``DATA/manifest.csv``, one fsynced line at a time (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.path = self.root / MANIFEST
        self._repair()
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._f = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - closed in close()
        if new:
            self._write_line(",".join(COLUMNS))
        else:
            header = self.path.read_text(encoding="utf-8").split("\n", 1)[0]
            if tuple(header.split(",")) != COLUMNS:
                self._f.close()
                raise ConfigError(f"{self.path}: not a bedtask manifest (its header has other columns)")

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
        self._f.close()

    def __enter__(self) -> ManifestWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _float(s: str) -> float | None:
    return float(s) if s not in ("", None) else None


@dataclass(frozen=True)
class Sample:
    """One row of the manifest, typed, with loaders for its images."""

    root: Path
    row: dict

    @property
    def id(self) -> str:
        return self.row["sample"]

    @property
    def robot(self) -> str:
        return self.row["robot"]

    @property
    def rollout(self) -> str:
        return self.row["rollout"]

    @property
    def pull(self) -> int:
        return int(self.row["pull"])

    @property
    def side(self) -> Side:
        return Side.parse(self.row["side"])

    @property
    def label(self) -> tuple[float, float] | None:
        """The labeller's pick point ``(u, v)`` in pixels, or ``None`` when no mark was found."""
        if self.row["label_found"] != "1":
            return None
        return float(self.row["label_u"]), float(self.row["label_v"])

    @property
    def truth(self) -> tuple[float, float] | None:
        """The simulator's true nearest corner ``(u, v)`` (may lie outside the image), or ``None``."""
        u, v = _float(self.row["true_u"]), _float(self.row["true_v"])
        return None if u is None or v is None else (u, v)

    @property
    def side_coverage(self) -> float:
        return float(self.row["side_coverage"])

    @property
    def covered(self) -> bool:
        """The success network's label: the near side is covered enough."""
        return self.row["covered"] == "1"

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the images."""
        return int(self.row["width"]), int(self.row["height"])

    def depth(self) -> np.ndarray:
        """The depth image, float32 metres (0 = no return)."""
        return load_depth(self.root / self.row["depth"])

    def rgb(self) -> np.ndarray:
        return load_rgb(self.root / self.row["rgb"])

    def intrinsics(self) -> CameraIntrinsics:
        w, h = self.size
        r = self.row
        return CameraIntrinsics(w, h, float(r["fx"]), float(r["fy"]), float(r["cx"]), float(r["cy"]))

    def camera_pose(self) -> Pose:
        r = self.row
        pos = np.array([float(r["cam_x"]), float(r["cam_y"]), float(r["cam_z"])])
        rot = np.array([[float(r[f"r{i}{j}"]) for j in range(3)] for i in range(3)])
        return Pose(pos, rot)

    def observation(self, rgb: bool = True, depth: np.ndarray | None = None) -> Observation:
        """The sample as the head-camera observation it was (``rgb=False``: a black image instead;
        ``depth``: the sample's depth image if already loaded)."""
        depth = self.depth() if depth is None else depth
        img = self.rgb() if rgb else np.zeros((*depth.shape, 3), np.uint8)
        return Observation(rgb=img, depth=depth, intrinsics=self.intrinsics(), camera_pose=self.camera_pose(),
                           robot=self.robot, side=self.side, timestamp=0.0,
                           info={"sample": self.id, "blanket": self.row["blanket"]})


class Dataset:
    """A dataset folder, read: its samples in manifest order (see the module docstring)."""

    def __init__(self, root: Path, samples: list[Sample], meta: dict) -> None:
        self.root = root
        self.samples = samples
        self.meta = meta

    @classmethod
    def open(cls, root: str | Path) -> Dataset:
        """Read ``root/manifest.csv``; ``ConfigError`` if it is missing or is not a manifest."""
        root = Path(root)
        path = root / MANIFEST
        if not path.is_file():
            raise ConfigError(f"{root}: no {MANIFEST} (not a dataset folder; make one with `bedtask collect`)")
        text = path.read_text(encoding="utf-8")
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # a row being written (or torn by a kill) is not a sample yet
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise ConfigError(f"{path}: not a bedtask manifest (its header has other columns)")
        rows = [r for r in reader if r.get(COLUMNS[-1]) not in (None, "")]
        meta = {}
        if (root / META).is_file():
            meta = json.loads((root / META).read_text(encoding="utf-8"))
        return cls(root, [Sample(root, r) for r in rows], meta)

    def __len__(self) -> int:
        return len(self.samples)

    def __iter__(self) -> Iterator[Sample]:
        return iter(self.samples)

    def filter(self, robots: Iterable[str] | None = None, labelled: bool = False,
               rollouts: Iterable[str] | None = None) -> Dataset:
        """The samples of some robots / rollouts; ``labelled`` keeps those with a pick-point label."""
        keep = self.samples
        if robots is not None:
            rs = set(robots)
            keep = [s for s in keep if s.robot in rs]
        if rollouts is not None:
            ro = set(rollouts)
            keep = [s for s in keep if s.rollout in ro]
        if labelled:
            keep = [s for s in keep if s.label is not None]
        return Dataset(self.root, keep, self.meta)

    def rollouts(self) -> list[str]:
        """The rollout ids, in order of first appearance."""
        return list(dict.fromkeys(s.rollout for s in self.samples))

    def groups(self) -> np.ndarray:
        """Per sample, the index of its rollout in :meth:`rollouts` (for grouped cross-validation)."""
        index = {r: i for i, r in enumerate(self.rollouts())}
        return np.array([index[s.rollout] for s in self.samples], int)
