"""The labeller's report on a dataset (:func:`label_report`: its error against the simulator's truth) and
``bedtask relabel`` (:func:`relabel`: every frame labelled again with the current labeller)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from ...fileio import write_json
from ..dataset import META, Dataset, Sample, read_meta
from ..dataset_writer import DatasetLock, rewrite_manifest, with_label
from ..labels import LABELLER, label_from_rgb
from .protocol import robot_reach


def label_report(ds: Dataset) -> dict:
    """The labeller's own error against the simulator's truth, per robot and overall."""
    out = {}
    for robot in sorted({s.robot for s in ds}) + ["all"]:
        ss = [s for s in ds if robot == "all" or s.robot == robot]
        vis = [s for s in ss if s.row["true_visible"] == "1"]
        found = [s for s in ss if s.label is not None]
        errs = np.array([float(s.row["label_error_px"]) for s in found if s.row["label_error_px"]])
        out[robot] = {
            "samples": len(ss), "labelled": len(found), "corner_visible": len(vis),
            "missed_visible": sum(1 for s in vis if s.label is None),
            "error_px_mean": float(errs.mean()) if errs.size else None,
            "error_px_std": float(errs.std()) if errs.size else None,
            "error_px_median": float(np.median(errs)) if errs.size else None,
            "error_px_p95": float(np.percentile(errs, 95)) if errs.size else None,
            "over_20px": int((errs > 20).sum()),
            "covered": sum(1 for s in ss if s.covered),
        }
    return out


def _label_moved(a: dict, b: dict, tol_px: float = 0.5) -> bool:
    """Whether two manifest rows' labels differ: found in one only, or more than ``tol_px`` apart."""
    if a["label_found"] != b["label_found"]:
        return True
    if a["label_found"] != "1":
        return False
    du = float(a["label_u"]) - float(b["label_u"])
    dv = float(a["label_v"]) - float(b["label_v"])
    return float(np.hypot(du, dv)) > tol_px


def relabel(root: str | Path, dry_run: bool = False, stream: TextIO | None = None) -> dict:
    """Label every frame of the dataset at ``root`` again, from its RGB and depth images, with the current
    labeller (:data:`~bedtask.learning.labels.LABELLER`), e.g. after the labeller changed.

    The truth columns, images and every other column are kept.  The manifest is
    rewritten whole: the old one is first copied to ``manifest-before-relabel-TIME.csv``
    beside it, the new one written to a temporary file and renamed into place,
    so a kill at any moment leaves one complete manifest.  ``meta.json`` records
    the run and ``labels.json`` is recomputed.  Do not run it while ``bedtask
    collect`` writes to the same folder: the folder is locked while relabelling (a
    collector at work is refused, and refuses to start).  ``dry_run`` only counts.  Returns a
    summary: frames, labels changed, found / more than 20 px from the truth before and after.
    """
    root = Path(root)
    if dry_run:
        return _relabel(root, dry_run, stream or sys.stderr)
    Dataset.open(root)  # a folder that is no dataset is refused before a lock file is made in it
    with DatasetLock(root):
        return _relabel(root, dry_run, stream or sys.stderr)


def _relabel(root: Path, dry_run: bool, stream: TextIO) -> dict:
    ds = Dataset.open(root)
    t0 = time.perf_counter()
    rows, changed = [], 0
    for i, s in enumerate(ds):
        if s.camera_pose() is None:  # a recorded frame without tf near its stamp: nothing to place a mark with
            rows.append(s.row)
            continue
        label = label_from_rgb(s.observation(), s.side, reach_beyond_centre=robot_reach(s.robot))
        new = with_label(s.row, label)
        changed += _label_moved(s.row, new)
        rows.append(new)
        if (i + 1) % 500 == 0:
            el = time.perf_counter() - t0
            stream.write(f"relabel: {i + 1}/{len(ds)} frames, {changed} changed ({el:.0f} s, "
                         f"ETA {el / (i + 1) * (len(ds) - i - 1):.0f} s)\n")
            stream.flush()
    report = label_report(Dataset(root, [Sample(root, r) for r in rows], ds.meta))
    before = label_report(ds)["all"]
    summary = {"frames": len(ds), "changed": changed,
               "before": {"found": before["labelled"], "over_20px": before["over_20px"]},
               "after": {"found": report["all"]["labelled"], "over_20px": report["all"]["over_20px"]},
               "labeller": dict(LABELLER), "wall_s": round(time.perf_counter() - t0, 1)}
    if dry_run:
        return summary
    backup = rewrite_manifest(root, rows, "manifest-before-relabel")
    meta = read_meta(root)
    meta.setdefault("relabelled", []).append({"time": time.strftime("%Y%m%d-%H%M%S"),
                                             "labeller_before": meta.get("labeller"), "changed": changed,
                                             "backup": backup.name})
    meta["labeller"] = dict(LABELLER)
    write_json(root / META, meta)
    write_json(root / "labels.json", report)
    summary["backup"] = str(backup)
    return summary
