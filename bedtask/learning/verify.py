"""``bedtask verify``: a dataset folder (:mod:`bedtask.learning.dataset`) checked whole, every problem listed."""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import ConfigError
from ..imageio import load_depth, load_rgb
from ..types import Side
from .dataset import read_manifest, read_meta, row_problems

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
        rows, torn, short = read_manifest(root)
    except ConfigError as exc:
        out["problems"].append(str(exc).removeprefix(f"{root}: "))
        return out
    out["samples"] = len(rows)
    if torn:
        out["notes"].append("the manifest's last line is torn (a row being written, or cut short by a kill): "
                            "it is not a sample, and the next `bedtask collect` cuts it off")
    out["problems"] += [f"line {n}: not every column has a value (a damaged row; it is left out)" for n in short]
    found = row_problems(root, rows)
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
