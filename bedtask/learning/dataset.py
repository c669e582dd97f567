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

:mod:`bedtask.learning.dataset_writer` writes a dataset (append-only, crash-safe, one writer at a time);
:meth:`Dataset.open` reads one, checking the manifest's rows (no duplicate sample id, every
row's images present) and refusing a damaged dataset in one line;
:func:`~bedtask.learning.verify.verify_dataset` (``bedtask verify``) lists every problem.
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
from ..imageio import load_depth, load_rgb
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


def optional_float(s: str) -> float | None:
    """A manifest value as a number; ``None`` for an empty column (not measured)."""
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
        u, v = optional_float(self.row["true_u"]), optional_float(self.row["true_v"])
        return None if u is None or v is None else (u, v)

    @property
    def side_coverage(self) -> float | None:
        """The near side's coverage, ``None`` where it was not measured (a recorded frame)."""
        return optional_float(self.row["side_coverage"])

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
        rows, _, _ = read_manifest(root)
        problems = row_problems(root, rows)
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


def data_text(data) -> str:
    """How a checkpoint records its data: the folder, or several as ``DIR:WEIGHT ...`` (``--data``'s form)."""
    if isinstance(data, str | Path):
        return str(data)
    items = [d if isinstance(d, str | Path) else f"{d[0]}:{float(d[1]):g}" for d in data]
    return str(items[0]) if len(items) == 1 else " ".join(str(i) for i in items)


def truth_mask(ds: Dataset) -> np.ndarray:
    """Per sample: whether it has the simulator's truth, so that the success network's label is real: its
    dataset is not marked ``"truth": false`` (recorded frames) and its ``covered`` column is not empty."""
    measured = np.array([s.covered is not None for s in ds], bool)
    if not ds.sources:
        return measured & (ds.meta.get("truth", True) is not False)
    truth = {s.name: s.truth for s in ds.sources}
    return measured & np.array([truth[s.source] for s in ds], bool)


# ----------------------------------------------------------------------------- reading the manifest


def read_manifest(root: Path) -> tuple[list[tuple[int, dict]], bool, list[int]]:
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


def row_problems(root: Path, rows: list[tuple[int, dict]]) -> list[tuple[int, str]]:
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
