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
What was not measured is empty, never a stand-in number: a recorded frame (``bedtask import-bag``) has no
seed, no coverage and no ``covered`` label, and a frame whose camera pose is unknown (no tf near its stamp)
has no pose and no label.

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
:meth:`Dataset.open` checks the manifest's rows (no duplicate sample id, every
row's images present) and refuses a damaged dataset in one line;
:func:`verify_dataset` (``bedtask verify``) lists every problem.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..fileio import LOCK as _LOCK
from ..fileio import FolderLock, fsync_dir, fsync_file
from ..imageio import load_depth, load_rgb, save_depth, save_rgb
from ..types import CameraIntrinsics, Observation, Pose, Side

MANIFEST = "manifest.csv"
META = "meta.json"
LOCK = _LOCK  # the lock file (bedtask.fileio's)

#: The manifest's columns, in order.
COLUMNS = (
    "sample", "robot", "blanket", "seed", "rollout", "pull", "side", "rgb", "depth", "width", "height",
    "label_found", "label_u", "label_v", "label_reason", "true_u", "true_v", "true_visible", "label_error_px",
    "side_coverage", "coverage", "coverage_threshold", "covered",
    "fx", "fy", "cx", "cy", "cam_x", "cam_y", "cam_z",
    "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
)


def read_meta(root: str | Path) -> dict:
    """``root/meta.json`` (``{}`` when there is none); :class:`ConfigError` for one that is not a JSON object."""
    path = Path(root) / META
    if not path.is_file():
        return {}
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{path} cannot be read as JSON ({str(exc).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{path} is not a JSON object (it holds a {type(meta).__name__})")
    return meta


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
    def source(self) -> str:
        """The name of the dataset the sample comes from in a run on several (:func:`open_datasets`: the prefix
        of its rollout id, ``NAME/ROLLOUT``); ``""`` in a run on one."""
        return self.rollout.split("/", 1)[0] if "/" in self.rollout else ""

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
    def side_coverage(self) -> float | None:
        """The near side's coverage, ``None`` where it was not measured (a recorded frame)."""
        return _float(self.row["side_coverage"])

    @property
    def covered(self) -> bool | None:
        """The success network's label: the near side is covered enough; ``None`` where coverage was not
        measured (a recorded frame: the success network does not train on it)."""
        return None if self.row["covered"] == "" else self.row["covered"] == "1"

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

    def camera_pose(self) -> Pose | None:
        """The head camera's pose in the bed frame; ``None`` where it is unknown (a recorded frame without tf
        near its stamp)."""
        r = self.row
        if r["cam_x"] == "":
            return None
        pos = np.array([float(r["cam_x"]), float(r["cam_y"]), float(r["cam_z"])])
        rot = np.array([[float(r[f"r{i}{j}"]) for j in range(3)] for i in range(3)])
        return Pose(pos, rot)

    def observation(self, rgb: bool = True, depth: np.ndarray | None = None) -> Observation:
        """The sample as the head-camera observation it was (``rgb=False``: a black image instead;
        ``depth``: the sample's depth image if already loaded).  Its ``camera_pose`` is ``None`` where the
        sample has none (:meth:`camera_pose`)."""
        depth = self.depth() if depth is None else depth
        img = self.rgb() if rgb else np.zeros((*depth.shape, 3), np.uint8)
        return Observation(rgb=img, depth=depth, intrinsics=self.intrinsics(), camera_pose=self.camera_pose(),
                           robot=self.robot, side=self.side, timestamp=0.0,
                           info={"sample": self.id, "blanket": self.row["blanket"]})


class Dataset:
    """A dataset folder, read: its samples in manifest order (see the module docstring).  One made by
    :func:`open_datasets` from several folders has their ``sources`` (name, folder, weight, meta)."""

    def __init__(self, root: Path, samples: list[Sample], meta: dict, sources: tuple[DataSource, ...] = ()) -> None:
        self.root = root
        self.samples = samples
        self.meta = meta
        self.sources = sources

    @classmethod
    def open(cls, root: str | Path) -> Dataset:
        """Read ``root/manifest.csv``; ``ConfigError`` if it is missing or is not a manifest, if two rows have
        the same sample id, if a row's images are missing, or if ``meta.json`` is not JSON (one line naming
        the first problem and how many there are; ``bedtask verify`` lists them all).  A torn last line (a
        row being written, or cut short by a kill) is not a sample yet and is left out."""
        root = Path(root)
        rows, _, _ = _read_manifest(root)
        problems = _row_problems(root, rows)
        if problems:
            more = f" (and {len(problems) - 1} more problem{'s' if len(problems) > 2 else ''})" if len(problems) > 1 \
                else ""
            raise ConfigError(f"dataset {root} is damaged: {problems[0][1]}{more}; `bedtask verify {root}` lists "
                              "them")
        return cls(root, [Sample(root, r) for _, r in rows], read_meta(root))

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
        return Dataset(self.root, keep, self.meta, self.sources)

    def rollouts(self) -> list[str]:
        """The rollout ids, in order of first appearance."""
        return list(dict.fromkeys(s.rollout for s in self.samples))

    def groups(self) -> np.ndarray:
        """Per sample, the index of its rollout in :meth:`rollouts` (for grouped cross-validation)."""
        index = {r: i for i, r in enumerate(self.rollouts())}
        return np.array([index[s.rollout] for s in self.samples], int)


@dataclass(frozen=True)
class DataSource:
    """One dataset of a run on several: its ``name`` (the prefix of its rollout ids), folder, sampling
    ``weight`` and ``meta.json``; ``truth``: whether its frames have the simulator's truth (coverage), which
    recorded frames (``bedtask import-bag``) do not."""

    name: str
    root: Path
    weight: float
    meta: dict

    @property
    def truth(self) -> bool:
        return self.meta.get("truth", True) is not False


def parse_data_spec(text: str) -> tuple[str, float]:
    """``DIR`` or ``DIR:WEIGHT`` (a positive number) as ``(DIR, weight)``; ``ConfigError`` in one line."""
    path, sep, w = str(text).rpartition(":")
    if not sep or os.sep in w or not w:
        return str(text), 1.0
    try:
        weight = float(w)
    except ValueError:
        raise ConfigError(f"--data {text}: the weight after ':' must be a number (DIR or DIR:WEIGHT)") from None
    if not (math.isfinite(weight) and weight > 0):
        raise ConfigError(f"--data {text}: the weight must be a positive number, got {w}")
    if not path:
        raise ConfigError(f"--data {text}: no folder before ':{w}'")
    return path, weight


def open_datasets(specs) -> Dataset:
    """The dataset(s) of ``specs``: a folder, or a list of folders or ``(folder, weight)`` pairs (``DIR:WEIGHT``
    strings too, :func:`parse_data_spec`).  One folder is :meth:`Dataset.open` of it, unchanged (its weight
    is moot).  Several are one :class:`Dataset` whose rollout and sample ids are prefixed by each folder's
    name (``NAME/ROLLOUT``, so that two collections with the same seeds stay apart) and whose ``sources``
    give each one's weight: training draws from each dataset in proportion to its weight."""
    if isinstance(specs, str | Path):
        specs = [specs]
    pairs = [parse_data_spec(s) if isinstance(s, str | Path) else (str(s[0]), float(s[1])) for s in specs]
    if not pairs:
        raise ConfigError("no dataset given")
    if len(pairs) == 1:
        return Dataset.open(pairs[0][0])
    names = [Path(p).resolve().name for p, _ in pairs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"two datasets are named {dup[0]!r} (a dataset is named by its folder): rename one")
    samples, sources = [], []
    for (path, weight), name in zip(pairs, names, strict=True):
        ds = Dataset.open(path)
        sources.append(DataSource(name, ds.root, weight, ds.meta))
        for smp in ds:
            row = dict(smp.row, rollout=f"{name}/{smp.rollout}", sample=f"{name}/{smp.id}")
            samples.append(Sample(smp.root, row))
    return Dataset(sources[0].root, samples, {"sources": [s.name for s in sources]}, tuple(sources))


def sampling_weights(ds: Dataset, sample: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
    """Per row of ``rows`` (rows of a bank whose ``sample`` maps rows to samples of ``ds``), the probability
    of drawing it: each dataset's rows share its weight equally; ``None`` for one dataset (training then
    draws every row once an epoch, as it always did)."""
    if len(ds.sources) < 2:
        return None
    weight = {src.name: src.weight for src in ds.sources}
    src = np.array([ds.samples[i].source for i in sample[rows]])
    p = np.zeros(len(rows))
    present = [n for n in weight if np.any(src == n)]
    for n in present:
        m = src == n
        p[m] = weight[n] / m.sum()
    return p / p.sum()


# ----------------------------------------------------------------------------- checks


def _read_manifest(root: Path) -> tuple[list[tuple[int, dict]], bool, list[int]]:
    """``root``'s manifest rows as ``(line number, row)``, whether its last line is torn (left out), and the
    line numbers of rows without every column (left out too, as a reader always did)."""
    path = root / MANIFEST
    if not path.is_file():
        raise ConfigError(f"{root}: no {MANIFEST} (not a dataset folder; make one with `bedtask collect`)")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path} cannot be read ({str(exc).splitlines()[0]})") from None
    torn = bool(text) and not text.endswith("\n")
    if torn:
        text = text[: text.rfind("\n") + 1]  # a row being written (or torn by a kill) is not a sample yet
    reader = csv.DictReader(io.StringIO(text, newline=""))
    if tuple(reader.fieldnames or ()) != COLUMNS:
        raise ConfigError(f"{path}: not a bedtask manifest (its header has other columns)")
    rows, short = [], []
    for r in reader:
        if r.get(COLUMNS[-1]) is None or None in r:  # fewer or more fields than columns (empty ones are values)
            short.append(reader.line_num)
        else:
            rows.append((reader.line_num, r))
    return rows, torn, short


def _image_problem(rel: str) -> str | None:
    """Why a row's image path cannot be a dataset file (absolute, or leading out of the folder), or ``None``."""
    if not rel:
        return "no image path"
    norm = os.path.normpath(rel)
    if os.path.isabs(rel) or norm == ".." or norm.startswith(".." + os.sep):
        return f"image path {rel!r} leads out of the dataset folder"
    return None


def _row_problems(root: Path, rows: list[tuple[int, dict]]) -> list[tuple[int, str]]:
    """The problems ``(line, text)`` of manifest rows that :meth:`Dataset.open` refuses: duplicate sample ids
    and images that are missing (each folder is listed once, not every file looked up)."""
    problems: list[tuple[int, str]] = []
    seen: dict[str, int] = {}
    listed: dict[str, set[str]] = {}
    for line, r in rows:
        sid = r["sample"]
        if sid in seen:
            problems.append((line, f"line {line}: sample {sid} again (first on line {seen[sid]})"))
        else:
            seen[sid] = line
        for key in ("rgb", "depth"):
            rel = r[key]
            bad = _image_problem(rel)
            if bad:
                problems.append((line, f"line {line} ({sid}): {bad}"))
                continue
            folder, name = os.path.split(os.path.normpath(rel))
            if folder not in listed:
                try:
                    listed[folder] = set(os.listdir(root / folder))
                except OSError:
                    listed[folder] = set()
            if name not in listed[folder]:
                problems.append((line, f"line {line} ({sid}): its {key} image {rel} is missing"))
    return problems


#: Columns that must hold an integer, and columns that must hold a number (empty where allowed: not measured).
_INT_COLUMNS = ("seed", "pull", "width", "height")
_OPTIONAL_INTS = ("seed",)
_POSE_COLUMNS = ("cam_x", "cam_y", "cam_z", "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22")
_COVERAGE_COLUMNS = ("side_coverage", "coverage", "coverage_threshold")
_FLOAT_COLUMNS = ("fx", "fy", "cx", "cy", *_COVERAGE_COLUMNS, *_POSE_COLUMNS)
_OPTIONAL_FLOATS = ("label_u", "label_v", "true_u", "true_v", "label_error_px", *_COVERAGE_COLUMNS, *_POSE_COLUMNS)
_FLAGS = ("label_found", "true_visible", "covered")
_OPTIONAL_FLAGS = ("covered",)


def _value_problem(r: dict) -> str | None:
    """The first column of a row whose value is not of its kind, or ``None``."""
    for k in _INT_COLUMNS:
        if r[k] == "" and k in _OPTIONAL_INTS:
            continue
        try:
            int(r[k])
        except ValueError:
            return f"{k} is not an integer ({r[k]!r})"
    for k in _FLOAT_COLUMNS + _OPTIONAL_FLOATS:
        if r[k] == "" and k in _OPTIONAL_FLOATS:
            continue
        try:
            v = float(r[k])
        except ValueError:
            return f"{k} is not a number ({r[k]!r})"
        if not math.isfinite(v) and k not in ("true_u", "true_v"):
            return f"{k} is not finite ({r[k]!r})"
    for k in _FLAGS:
        if r[k] not in ("0", "1") and not (r[k] == "" and k in _OPTIONAL_FLAGS):
            return f"{k} is not 0 or 1 ({r[k]!r})"
    if r["label_found"] == "1" and (r["label_u"] == "" or r["label_v"] == ""):
        return "label_found is 1 without label_u and label_v"
    pose = [r[k] == "" for k in _POSE_COLUMNS]
    if any(pose) and not all(pose):
        return "the camera pose columns are partly empty (all or none)"
    if all(pose) and r["label_found"] == "1":
        return "label_found is 1 without a camera pose"
    if (r["covered"] == "") != (r["side_coverage"] == "" or r["coverage_threshold"] == ""):
        return "covered must be empty exactly when side_coverage or coverage_threshold is"
    try:
        Side.parse(r["side"])
    except ValueError:
        return f"side is not a side of the bed ({r['side']!r})"
    if int(r["width"]) < 1 or int(r["height"]) < 1:
        return f"the image size {r['width']}x{r['height']} is not positive"
    return None


def _decode_problem(root: Path, r: dict) -> str | None:
    """Why a row's images cannot be used (unreadable, or not of the row's size and kind), or ``None``."""
    w, h = int(r["width"]), int(r["height"])
    for key, load, shape in (("rgb", load_rgb, (h, w, 3)), ("depth", load_depth, (h, w))):
        try:
            img = load(root / r[key])
        except (OSError, ValueError) as exc:
            return f"its {key} image {r[key]} cannot be decoded ({str(exc).splitlines()[0]})"
        if img.shape != shape:
            got = "x".join(str(n) for n in (img.shape[1], img.shape[0], *img.shape[2:]))
            return f"its {key} image {r[key]} is {got}, the row says {w}x{h}"
    return None


def _empty_problem(root: Path, r: dict) -> str | None:
    """An image file of row ``r`` that is empty (a cheap check; ``deep`` decodes them)."""
    for key in ("rgb", "depth"):
        try:
            if (root / r[key]).stat().st_size == 0:
                return f"its {key} image {r[key]} is an empty file"
        except OSError:
            pass  # missing: reported with the rows' problems
    return None


def verify_dataset(root: str | Path, deep: bool = False) -> dict:
    """Check a dataset folder whole, as :meth:`Dataset.open` and more; never raises for a damaged dataset.

    Returns ``{"samples": n, "problems": [...], "notes": [...]}``: ``problems`` (one line each) are a
    manifest that is missing or foreign, rows without every column, duplicate sample ids, missing images,
    values that are not of their column's kind, empty image files, and a ``meta.json`` that is not a JSON
    object; with ``deep`` also images that cannot be decoded or are not of their row's size.  ``notes`` are
    what is tolerated: a torn last line (a row being written or cut short by a kill, left out and cut off by
    the next writer)."""
    root = Path(root)
    out: dict = {"samples": 0, "problems": [], "notes": []}
    if not root.is_dir():
        out["problems"].append("no such folder" if not root.exists() else "not a folder (a dataset is a folder)")
        return out
    try:
        rows, torn, short = _read_manifest(root)
    except ConfigError as exc:
        out["problems"].append(str(exc).removeprefix(f"{root}: "))
        return out
    out["samples"] = len(rows)
    if torn:
        out["notes"].append("the manifest's last line is torn (a row being written, or cut short by a kill): "
                            "it is not a sample, and the next `bedtask collect` cuts it off")
    out["problems"] += [f"line {n}: not every column has a value (a damaged row; it is left out)" for n in short]
    found = _row_problems(root, rows)
    out["problems"] += [text for _, text in found]
    damaged = {line for line, _ in found}
    for line, r in rows:
        bad = _value_problem(r)
        if bad:
            out["problems"].append(f"line {line} ({r['sample']}): {bad}")
        elif line not in damaged:
            bad = _decode_problem(root, r) if deep else _empty_problem(root, r)
            if bad:
                out["problems"].append(f"line {line} ({r['sample']}): {bad}")
    try:
        read_meta(root)
    except ConfigError as exc:
        out["problems"].append(str(exc))
    return out
