"""Pre-train the shipped ``bedtask-tiny`` feature extractor on a synthetic depth-image task.

The paper's extractor was pre-trained on Pascal VOC.  Nothing can be downloaded
here, so this module stands in for ImageNet/VOC pre-training with a broad,
procedurally generated task on depth-like images.  It uses no bed-making data
and not the bedtask simulator: the scenes are generic (planes and ramps, tables,
boxes, Gaussian bumps, sheets with folds and creases, seen from above at an angle
by a noisy depth sensor), so the features learnt are generic too — edges,
corners, local maxima, slopes and heights.

Each 224×224 image (single channel in [0, 255], triplicated, like the real
input) comes with

* ``labels`` — which of 7 element types the scene contains (multi-label classification);
* ``heat`` — 2 coarse heatmaps at the extractor's stride (28×28): visible corners of
  polygons (tables, boxes, sheets) and the peaks of bumps;
* ``edge`` — a 28×28 map of object boundaries and depth discontinuities;
* ``grad`` — the mean depth gradient (x, y) per cell;
* ``depth`` — the mean clean depth per cell (so noise and holes must be seen through).

Small heads on the extractor's features predict these during pre-training
only; they are discarded and only the extractor is saved (with
:func:`bedtask.learning.nets.save_extractor`, plus a JSON training record).

Run::

    .venv/bin/python -m bedtask.learning.pretrain --out bedtask/models/extractor.pt --minutes 35 --seed 0 --threads 2

(the shipped file's run; its record, ``bedtask/models/extractor.json``, has the steps and losses).

``--init FILE`` continues from an earlier run's extractor file instead of random weights (a warm restart:
the same recipe on scenes that run did not see, with fresh pre-training heads); the record keeps the earlier
run's and counts the images of both.

Training uses one thread by default (``--threads``).  Given the seed it is
deterministic except for the number of steps, which is fitted to ``--minutes``
from the timing of the first steps; ``--steps N`` fixes it (the record says how
many steps were run, so a run can be repeated exactly).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from bedtask.errors import ConfigError
from bedtask.learning.extractor import (
    ExtractorSpec,
    FeatureExtractor,
    build_extractor,
    load_extractor,
    save_extractor,
)
from bedtask.learning.nets import INPUT_SIZE

log = logging.getLogger(__name__)

#: The element types of the scene-classification target, in label order.
ELEMENTS = ("ramp", "table", "box", "bump", "sheet", "fold", "holes")

#: Default shipped-extractor location (relative to the repository root).
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "models" / "extractor.pt"

TASK_NAME = "bedtask-synthetic-depth-v1"

#: Scene size of the cheaper first part of training, and the fraction of the steps spent on it.
SMALL_SIZE = 160
SMALL_FRACTION = 0.7


# ----------------------------------------------------------------------------- scene generator

@dataclass
class Sample:
    """One synthetic image and its targets (``grid`` = size / stride cells a side)."""

    image: np.ndarray  # (S, S) float32 in [0, 255], noisy: the network input (before triplication)
    labels: np.ndarray  # (len(ELEMENTS),) float32 in {0, 1}
    heat: np.ndarray  # (2, G, G) float32 in [0, 1]: corners, bump peaks
    edge: np.ndarray  # (G, G) float32 in {0, 1}
    grad: np.ndarray  # (2, G, G) float32: mean d(depth)/dx, d(depth)/dy per cell, in units of 0-255 per 4 px
    depth: np.ndarray  # (G, G) float32: mean clean depth per cell / 255 - 0.5


def _smooth_field(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth random field in about [-1, 1]: cubic upsampling of ``cells``×``cells`` noise."""
    low = rng.uniform(-1, 1, (cells, cells)).astype(np.float32)
    return cv2.resize(low, (size, size), interpolation=cv2.INTER_CUBIC)


def _rect(rng: np.random.Generator, size: int, lo: float, hi: float) -> np.ndarray:
    """Corners (4, 2) of a random rotated rectangle with sides in [lo, hi]·size, centred in the image."""
    w, h = rng.uniform(lo, hi, 2) * size
    c = rng.uniform(0.1, 0.9, 2) * size
    return cv2.boxPoints(((float(c[0]), float(c[1])), (float(w), float(h)), float(rng.uniform(0, 180))))


def _polygon(rng: np.random.Generator, size: int) -> np.ndarray:
    """A random star-shaped (sometimes convex) polygon, (k, 2)."""
    k = int(rng.integers(3, 9))
    c = rng.uniform(0.15, 0.85, 2) * size
    r = rng.uniform(0.1, 0.35) * size
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    # keep vertices apart so the polygon does not degenerate
    ang = ang[np.concatenate([[True], np.diff(ang) > 0.3])]
    if len(ang) < 3:
        ang = np.sort(rng.uniform(0, 2 * np.pi) + np.array([0.0, 2.1, 4.2]))
    rad = r * rng.uniform(0.45, 1.0, len(ang))
    pts = np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)], axis=1).astype(np.float32)
    if rng.random() < 0.4:
        pts = cv2.convexHull(pts).reshape(-1, 2)
    return pts


def _sharp_vertices(pts: np.ndarray, min_turn_deg: float = 30.0) -> np.ndarray:
    """Vertices of a closed polygon whose direction changes by at least ``min_turn_deg``."""
    prev = pts - np.roll(pts, 1, axis=0)
    nxt = np.roll(pts, -1, axis=0) - pts
    cos = (prev * nxt).sum(1) / (np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1) + 1e-9)
    return pts[np.degrees(np.arccos(np.clip(cos, -1, 1))) >= min_turn_deg]


def _fill(mask_shape: tuple[int, int], pts: np.ndarray) -> np.ndarray:
    m = np.zeros(mask_shape, np.uint8)
    cv2.fillPoly(m, [np.round(pts * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


def _segment_distance(xx: np.ndarray, yy: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((xx - a[0]) * ab[0] + (yy - a[1]) * ab[1]) / (ab @ ab + 1e-9), 0, 1)
    return np.hypot(xx - (a[0] + t * ab[0]), yy - (a[1] + t * ab[1]))


def _render_heat(points: list[tuple[float, float]], grid: int, stride: int, sigma: float = 0.8) -> np.ndarray:
    heat = np.zeros((grid, grid), np.float32)
    if not points:
        return heat
    c = np.arange(grid, dtype=np.float32)
    for x, y in points:
        gx, gy = x / stride - 0.5, y / stride - 0.5
        g = np.exp(-((c[None, :] - gx) ** 2 + (c[:, None] - gy) ** 2) / (2 * sigma**2))
        np.maximum(heat, g, out=heat)
    return heat


def make_scene(rng: np.random.Generator, size: int = INPUT_SIZE[0], stride: int = 8) -> Sample:
    """One synthetic depth scene and its targets, drawn with ``rng`` (deterministic given its state)."""
    s, grid = size, size // stride
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float32)
    present = rng.random(len(ELEMENTS)) < np.array([0.4, 0.45, 0.5, 0.45, 0.55, 0.4, 0.4])
    has = dict(zip(ELEMENTS, present, strict=True))

    # depth of the supporting plane, as a fraction of the sensor cut-off: a camera looking down at an angle
    base = rng.uniform(0.45, 0.9)
    plane = base - rng.uniform(0.0, 0.45) * (yy / s - 0.5) + rng.uniform(-0.12, 0.12) * (xx / s - 0.5)
    height = 0.015 * _smooth_field(rng, s, int(rng.integers(3, 9)))  # gentle unevenness everywhere
    ids = np.zeros((s, s), np.int32)  # which object is on top at each pixel (0: the ground)
    corners: list[tuple[int, float, float]] = []  # (object id, x, y)
    peaks: list[tuple[float, float]] = []
    next_id = 1
    drawn = dict.fromkeys(ELEMENTS, 0)  # how many of each element actually landed in the image

    if has["ramp"]:  # a step or a ramp along a random line
        a = rng.uniform(0, 2 * np.pi)
        d = (xx - rng.uniform(0.2, 0.8) * s) * np.cos(a) + (yy - rng.uniform(0.2, 0.8) * s) * np.sin(a)
        if rng.random() < 0.5:
            height += np.where(d > 0, rng.uniform(0.04, 0.15), 0.0).astype(np.float32)
            ids[d > 0] = next_id
            next_id += 1
        else:
            height += (np.clip(d, 0, None) * rng.uniform(0.0008, 0.003)).astype(np.float32)
    if has["table"]:  # a large raised flat top
        pts = _rect(rng, s, 0.35, 0.9)
        m = _fill((s, s), pts)
        top = rng.uniform(0.08, 0.3) + rng.uniform(-3e-4, 3e-4) * (xx - s / 2) + rng.uniform(-3e-4, 3e-4) * (yy - s / 2)
        height = np.where(m, top, height).astype(np.float32)
        ids[m] = next_id
        corners += [(next_id, float(x), float(y)) for x, y in pts]
        next_id += 1
    if has["box"]:
        for _ in range(int(rng.integers(1, 5))):
            pts = _rect(rng, s, 0.07, 0.3)
            m = _fill((s, s), pts)
            if not m.any():
                continue
            top = float(np.median(height[m])) + rng.uniform(0.03, 0.2)
            height[m] = top
            ids[m] = next_id
            corners += [(next_id, float(x), float(y)) for x, y in pts]
            next_id += 1
            drawn["box"] += 1
    if has["bump"]:
        for _ in range(int(rng.integers(1, 8))):
            cx, cy = rng.uniform(0.05, 0.95, 2) * s
            sig = rng.uniform(6, 24)
            height += (rng.uniform(0.03, 0.12) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sig**2))).astype(
                np.float32
            )
            peaks.append((float(cx), float(cy)))
    sheet_mask = np.zeros((s, s), bool)
    if has["sheet"]:  # cloth-like polygons draped over whatever is there
        for _ in range(int(rng.integers(1, 4))):
            pts = _polygon(rng, s)
            m = _fill((s, s), pts)
            if not m.any():
                continue
            k = int(rng.choice([5, 9, 13]))
            draped = cv2.GaussianBlur(height, (k, k), 0)
            wrinkles = rng.uniform(0.0, 0.025) * _smooth_field(rng, s, int(rng.integers(6, 16)))
            height = np.where(m, draped + rng.uniform(0.008, 0.04) + wrinkles, height).astype(np.float32)
            ids[m] = next_id
            sheet_mask |= m
            drawn["sheet"] += 1
            corners += [(next_id, float(x), float(y)) for x, y in _sharp_vertices(pts)]
            next_id += 1
    if has["fold"]:  # creases and folds: ridges along random segments, on the sheets if any
        region = sheet_mask if sheet_mask.any() else np.ones((s, s), bool)
        for _ in range(int(rng.integers(1, 6))):
            a, b = rng.uniform(0, s, 2), rng.uniform(0, s, 2)
            w = rng.uniform(5, 14)
            ridge = rng.uniform(0.01, 0.05) * np.clip(1 - _segment_distance(xx, yy, a, b) / w, 0, None)
            if rng.random() < 0.3:
                ridge = -ridge  # a crease rather than a fold
            height += np.where(region, ridge, 0).astype(np.float32)

    # the sensor: depth = plane - height (× a viewing factor); no return beyond the cut-off or too near
    # (all heights scaled by one log-uniform factor, so scenes run from subtle to high-contrast)
    depth = plane - height * float(np.exp(rng.uniform(np.log(0.7), np.log(2.5))))
    depth = np.where((depth > 1.0) | (depth < 0.05), 0.0, depth).astype(np.float32)
    clean = depth * np.float32(255.0 * rng.uniform(0.75, 1.25))  # random brightness (depth-scale) factor
    clean = np.clip(clean, 0, 255).astype(np.float32)

    img = clean.copy()
    if rng.random() < 0.5:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.2))
    img = img + rng.normal(0, rng.uniform(0, 6), img.shape).astype(np.float32)
    if rng.random() < 0.5:
        img = img + rng.uniform(-4, 4, img.shape).astype(np.float32)
    img = np.where(clean > 0, img, 0)  # no return stays no return
    if has["holes"]:  # sensor drop-outs: blobs of zeros
        hm = np.zeros((s, s), np.uint8)
        for _ in range(int(rng.integers(1, 7))):
            c = tuple(int(v) for v in rng.uniform(0, s, 2))
            ax = tuple(int(v) for v in rng.uniform(2, 18, 2))
            cv2.ellipse(hm, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        img[hm.astype(bool)] = 0
    dots = rng.random((s, s))
    p = rng.uniform(0, 0.01)
    img[dots < p] = 0
    img[(dots >= p) & (dots < p + rng.uniform(0, 0.004))] = 255
    img = np.clip(np.round(img), 0, 255).astype(np.float32)

    # targets at the stride
    def pool(a: np.ndarray, op: str = "mean") -> np.ndarray:
        r = a.reshape(grid, stride, grid, stride)
        return (r.max(axis=(1, 3)) if op == "max" else r.mean(axis=(1, 3))).astype(np.float32)

    boundary = np.zeros((s, s), bool)
    boundary[:, 1:] |= ids[:, 1:] != ids[:, :-1]
    boundary[1:, :] |= ids[1:, :] != ids[:-1, :]
    gx = np.zeros_like(clean)
    gy = np.zeros_like(clean)
    gx[:, 1:-1] = (clean[:, 2:] - clean[:, :-2]) / 2
    gy[1:-1, :] = (clean[2:, :] - clean[:-2, :]) / 2
    boundary |= np.hypot(gx, gy) > 10.0  # depth discontinuities (incl. the cut-off's)
    visible = []
    for oid, x, y in corners:
        if not (0 <= x < s and 0 <= y < s):
            continue
        xi, yi = int(x), int(y)
        if (ids[max(yi - 1, 0):yi + 2, max(xi - 1, 0):xi + 2] == oid).any() and clean[yi, xi] > 0:
            visible.append((x, y))
    peaks = [(x, y) for x, y in peaks if 0 <= x < s and 0 <= y < s and clean[int(y), int(x)] > 0]
    heat = np.stack([_render_heat(visible, grid, stride), _render_heat(peaks, grid, stride)])
    labels = present.astype(np.float32)
    for name in ("box", "sheet"):
        labels[ELEMENTS.index(name)] = float(drawn[name] > 0)
    grad = np.clip(np.stack([pool(gx), pool(gy)]) / 4.0, -3, 3)
    return Sample(img, labels, heat, pool(boundary.astype(np.float32), "max"), grad, pool(clean) / 255.0 - 0.5)


def make_batch(rng: np.random.Generator, n: int, size: int = INPUT_SIZE[0], stride: int = 8) -> dict[str, Tensor]:
    """``n`` scenes as tensors: ``image`` (n, 3, S, S) in [0, 255] and the targets."""
    samples = [make_scene(rng, size, stride) for _ in range(n)]
    img = np.stack([x.image for x in samples])
    out = {"image": torch.from_numpy(np.ascontiguousarray(np.repeat(img[:, None], 3, axis=1)))}
    for name in ("labels", "heat", "edge", "grad", "depth"):
        out[name] = torch.from_numpy(np.stack([getattr(x, name) for x in samples]))
    return out


# ----------------------------------------------------------------------------- model and losses

class PretrainHeads(nn.Module):
    """Pre-training-only heads on the extractor's features: light, so the information must be in the features."""

    def __init__(self, channels: int, n_labels: int = len(ELEMENTS), hidden: int = 64) -> None:
        super().__init__()
        self.dense = nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, 6, 1))
        self.cls = nn.Linear(2 * channels, n_labels)

    def forward(self, f: Tensor) -> dict[str, Tensor]:
        """Logits and regressions: ``labels`` (B, L), ``heat`` (B, 2, G, G), ``edge``, ``grad``, ``depth``."""
        d = self.dense(f)
        pooled = torch.cat([f.mean(dim=(2, 3)), f.amax(dim=(2, 3))], dim=1)
        return {"labels": self.cls(pooled), "heat": d[:, 0:2], "edge": d[:, 2], "grad": d[:, 3:5], "depth": d[:, 5]}


LOSS_WEIGHTS = {"labels": 1.0, "heat": 4.0, "edge": 1.0, "grad": 1.0, "depth": 10.0}


def losses(pred: dict[str, Tensor], batch: dict[str, Tensor]) -> dict[str, Tensor]:
    """Per-task losses (unweighted) and their weighted ``total``."""
    heat_w = 1.0 + 9.0 * batch["heat"]  # corners are sparse: weight the positives
    out = {
        "labels": F.binary_cross_entropy_with_logits(pred["labels"], batch["labels"]),
        "heat": F.binary_cross_entropy_with_logits(pred["heat"], batch["heat"], weight=heat_w),
        "edge": F.binary_cross_entropy_with_logits(pred["edge"], batch["edge"]),
        "grad": F.mse_loss(pred["grad"], batch["grad"]),
        "depth": F.mse_loss(pred["depth"], batch["depth"]),
    }
    out["total"] = sum(LOSS_WEIGHTS[k] * v for k, v in out.items())
    return out


@torch.no_grad()
def evaluate(extractor: FeatureExtractor, heads: PretrainHeads, val: list[dict[str, Tensor]]) -> dict[str, float]:
    """Validation losses and metrics in eval mode: label accuracy, corner recall/precision, edge F1."""
    extractor.eval()
    heads.eval()
    sums: dict[str, float] = {}
    tp_c = n_true = n_pred = tp_p = 0
    edge_tp = edge_fp = edge_fn = 0.0
    correct = total = 0
    for batch in val:
        pred = heads(extractor(batch["image"]))
        for k, v in losses(pred, batch).items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(batch["image"])
        correct += int(((pred["labels"] > 0) == (batch["labels"] > 0.5)).sum())
        total += batch["labels"].numel()
        e_pred, e_true = pred["edge"] > 0, batch["edge"] > 0.5
        edge_tp += float((e_pred & e_true).sum())
        edge_fp += float((e_pred & ~e_true).sum())
        edge_fn += float((~e_pred & e_true).sum())
        # corners: a true corner is a target cell >= 0.99; a predicted one a local maximum with p > 0.5
        prob = torch.sigmoid(pred["heat"][:, 0:1])
        local_max = (prob == F.max_pool2d(prob, 3, 1, 1)) & (prob > 0.5)
        true = batch["heat"][:, 0:1] > 0.6
        near_true = F.max_pool2d(true.float(), 3, 1, 1) > 0
        near_pred = F.max_pool2d(local_max.float(), 3, 1, 1) > 0
        n_true += int(true.sum())
        tp_c += int((true & near_pred).sum())
        n_pred += int(local_max.sum())
        tp_p += int((local_max & near_true).sum())
    n = sum(len(b["image"]) for b in val)
    out = {f"val_{k}": v / n for k, v in sums.items()}
    out["val_label_accuracy"] = correct / max(total, 1)
    out["val_corner_recall"] = tp_c / max(n_true, 1)
    out["val_corner_precision"] = tp_p / max(n_pred, 1)
    out["val_edge_f1"] = 2 * edge_tp / max(2 * edge_tp + edge_fp + edge_fn, 1.0)
    return out


@torch.no_grad()
def recalibrate_batchnorm(extractor: FeatureExtractor, rng: np.random.Generator, batches: int, batch_size: int) -> None:
    """Re-estimate BatchNorm statistics (cumulative average) with the final weights, as they will be frozen."""
    bns = [m for m in extractor.modules() if isinstance(m, nn.BatchNorm2d)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None
    extractor.train()
    for _ in range(batches):
        extractor(make_batch(rng, batch_size)["image"])
    for m in bns:
        m.momentum = 0.1
    extractor.eval()


# ----------------------------------------------------------------------------- training

#: Steps of the linear learning-rate warm-up; the cosine then decays to :data:`LR_FLOOR` of the peak.
WARMUP = 50
LR_FLOOR = 0.02


def warmup_cosine(step: int, total: int, warmup: int = WARMUP) -> float:
    """The learning rate of ``step`` (from 0) as a fraction of the peak: a linear warm-up over ``warmup`` steps,
    then a cosine from 1 down to :data:`LR_FLOOR` at ``total`` steps (and the floor after)."""
    if step < warmup:
        return (step + 1) / warmup
    done = min(1.0, (step - warmup) / max(1, total - warmup))
    return LR_FLOOR + (1 - LR_FLOOR) * 0.5 * (1 + math.cos(math.pi * done))


def lr_schedule(opt: torch.optim.Optimizer, total) -> torch.optim.lr_scheduler.LambdaLR:
    """:func:`warmup_cosine` as a scheduler of ``opt`` (stepped once after each optimiser step); ``total``: the
    number of steps, or a function returning it, read at each step (pre-training fits it to its time budget
    during the warm-up, which does not depend on it)."""
    n = total if callable(total) else (lambda: total)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda step: warmup_cosine(step, n()))



def pretrain(
    out: Path,
    minutes: float = 10.0,
    seed: int = 0,
    steps: int | None = None,
    batch_size: int = 8,
    lr: float = 2e-3,
    val_images: int = 96,
    spec: ExtractorSpec | None = None,
    init: str | Path | None = None,
) -> dict:
    """Train, save the extractor to ``out`` and its record to ``out.with_suffix('.json')``; return the record.

    The first :data:`SMALL_FRACTION` of the steps use 160×160 scenes (about half the cost of a step), the rest
    the real 224×224 input; BatchNorm statistics are re-estimated at 224×224 with the final weights.

    ``init``: a bedtask extractor file (an earlier run's) to continue from, a warm restart of the same recipe:
    its weights and spec (``spec`` must then be None or the same), fresh pre-training heads (they are not
    saved), the same warm-up and cosine, and training scenes the earlier run did not see (drawn from
    ``[seed, 4]`` instead of ``seed``); the validation scenes are the same.  The record keeps the earlier
    run's (``init``), and ``images_seen_total`` counts both.

    Progress is a :func:`~bedtask.learning.log.progress` bar and messages go to this module's logger
    (``python -m bedtask.learning.pretrain`` prints them, :func:`~bedtask.learning.log.log_to_terminal`).
    """
    from .log import progress

    t_start = time.perf_counter()
    torch.manual_seed(seed)
    if init is not None:
        extractor, init_record = _initial_extractor(init, spec)
        spec = extractor.spec
        rng = np.random.default_rng([seed, 4])
    else:
        spec = spec or ExtractorSpec.tiny()
        extractor, init_record = build_extractor(spec), None
        rng = np.random.default_rng(seed)
    heads = PretrainHeads(extractor.out_channels)
    params = list(extractor.parameters()) + list(heads.parameters())
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    val = [make_batch(np.random.default_rng([seed, 1, i]), 32) for i in range(max(1, val_images // 32))]
    budget = minutes * 60.0 - (time.perf_counter() - t_start) - 30.0  # leave time for validation and saving
    warmup = WARMUP
    total = steps
    sched = lr_schedule(opt, lambda: total if total is not None else 10_000)
    bar = progress(total=total, desc="pre-training", unit="step")
    step = 0
    ema: dict[str, float] = {}
    history = []
    t_train = time.perf_counter()
    t_data = 0.0
    small, full = SMALL_SIZE, INPUT_SIZE[0]

    while True:
        if total is None and step == 15:  # fit the number of steps to the time budget
            per_small = (time.perf_counter() - t_train) / step
            per_full = per_small * (full / small) ** 2
            total = max(step + 1, int(budget / (SMALL_FRACTION * per_small + (1 - SMALL_FRACTION) * per_full)))
            log.info(f"{per_small:.2f} s/step at {small}x{small}, ~{per_full:.2f} at {full}x{full} -> {total} "
                     f"steps in {minutes:g} min")
            bar.total = total
            bar.refresh()
        if total is not None and step >= total:
            break
        size = small if step < SMALL_FRACTION * (total if total is not None else 1e9) else full
        extractor.train()
        heads.train()
        t0 = time.perf_counter()
        batch = make_batch(rng, batch_size, size)
        t_data += time.perf_counter() - t0
        loss = losses(heads(extractor(batch["image"])), batch)
        opt.zero_grad(set_to_none=True)
        loss["total"].backward()
        lr_now = opt.param_groups[0]["lr"]
        opt.step()
        sched.step()
        for k, v in loss.items():
            ema[k] = v.item() if k not in ema else 0.98 * ema[k] + 0.02 * v.item()
        step += 1
        bar.update(1)
        if step % 50 == 0 or step == 1:
            elapsed = time.perf_counter() - t_train
            bar.set_postfix_str(f"{size}px lr {lr_now:.1e} loss {ema['total']:.4f}", refresh=False)
            history.append({"step": step, "size": size, "time_s": round(elapsed, 1),
                            **{k: round(v, 5) for k, v in ema.items()}})
    bar.close()
    train_s = time.perf_counter() - t_train
    recalibrate_batchnorm(extractor, np.random.default_rng([seed, 2]), 8, 16)
    metrics = evaluate(extractor, heads, val)
    log.info("validation: " + "  ".join(f"{k} {v:.4f}" for k, v in metrics.items()))
    n_small = min(step, math.ceil(SMALL_FRACTION * step))
    record = {
        "task": TASK_NAME,
        "task_description": (
            "synthetic depth-like scenes (ramps and steps, tables, boxes, Gaussian bumps, draped polygon sheets with "
            "folds and creases, sensor noise and blur, holes and dots, random depth scale and height contrast), "
            "single channel triplicated; targets: element-type multi-label classification, corner and bump-peak "
            "heatmaps, object-boundary/discontinuity map, depth gradient and clean depth at stride 8; "
            "no bed-making data and no simulator"
        ),
        "elements": list(ELEMENTS),
        "loss_weights": LOSS_WEIGHTS,
        "spec": spec.to_dict(),
        "parameters": sum(p.numel() for p in extractor.parameters()),
        "seed": seed,
        "steps": step,
        "steps_at_size": {str(small): n_small, str(full): step - n_small},
        "batch_size": batch_size,
        "images_seen": step * batch_size,
        "images_seen_total": step * batch_size + (init_record["images_seen_total"] if init_record else 0),
        "init": init_record,
        "optimizer": f"AdamW lr {lr} (linear warm-up {warmup} steps, cosine to {LR_FLOOR:.0%}), weight decay 1e-4",
        "batchnorm": "statistics re-estimated after training on 8 batches of 16 scenes at 224x224",
        "minutes_budget": minutes,
        "train_time_s": round(train_s, 1),
        "data_time_s": round(t_data, 1),
        "total_time_s": round(time.perf_counter() - t_start, 1),
        "threads": torch.get_num_threads(),
        "final_train_losses_ema": {k: round(v, 5) for k, v in ema.items()},
        "validation": {k: round(v, 5) for k, v in metrics.items()},
        "validation_images": sum(len(b["image"]) for b in val),
        "history": history,
        "command": " ".join(["python", "-m", "bedtask.learning.pretrain", *sys.argv[1:]]),
        "torch": str(torch.__version__),
        "python": platform.python_version(),
    }
    path = save_extractor(extractor, out, **{k: v for k, v in record.items() if k != "history"})
    record["file"] = Path(out).name
    record["file_bytes"] = path.stat().st_size
    record["file_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    Path(out).with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    log.info(f"saved {path} ({record['file_bytes'] / 1e6:.2f} MB) and {Path(out).with_suffix('.json')}")
    return record


def _initial_extractor(path: str | Path, spec: ExtractorSpec | None) -> tuple[FeatureExtractor, dict]:
    """The extractor of the bedtask extractor file ``path`` and the record of how it was made (for ``init``)."""
    path = Path(path)
    extractor = load_extractor(path)
    rec = extractor.record
    if rec is None:
        raise ConfigError(f"{path}: a pre-training can only continue from a bedtask extractor file, "
                          f"not a torchvision state_dict")
    if spec is not None and spec.to_dict() != extractor.spec.to_dict():
        raise ConfigError(f"{path}: its extractor is {extractor.spec.to_dict()}, not the requested {spec.to_dict()}")
    seen = rec.get("images_seen", 0)
    return extractor, {"file": str(path), "file_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                       "command": rec.get("command", ""), "steps": rec.get("steps", 0), "images_seen": seen,
                       "images_seen_total": rec.get("images_seen_total", seen), "validation": rec.get("validation")}


def save_preview(path: Path, seed: int = 0, n: int = 8) -> None:
    """Write a PNG grid of ``n`` scenes (top: image, then corner/peak heat, edge, depth targets) for inspection."""
    rng = np.random.default_rng(seed)
    cols = []
    for _ in range(n):
        x = make_scene(rng)
        up = [cv2.resize(a, (224, 224), interpolation=cv2.INTER_NEAREST) for a in
              (x.heat[0] * 255, x.heat[1] * 255, x.edge * 255, (x.depth + 0.5) * 255)]
        cols.append(np.concatenate([x.image, *up], axis=0))
    cv2.imwrite(str(path), np.clip(np.concatenate(cols, axis=1), 0, 255).astype(np.uint8))


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m bedtask.learning.pretrain --out PATH [--minutes M] [--seed S]``."""
    from .log import log_to_terminal
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="extractor file to write (JSON record beside it)")
    ap.add_argument("--minutes", type=float, default=10.0, help="time budget (default 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None, help="fixed number of steps (otherwise fitted to --minutes)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--init", type=Path, default=None,
                    help="continue from this bedtask extractor file (a warm restart: new scenes, fresh heads)")
    ap.add_argument("--preview", type=Path, default=None, help="only write a PNG of sample scenes and targets")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    if args.preview is not None:
        save_preview(args.preview, args.seed)
        print(f"wrote {args.preview}")
        return 0
    log_to_terminal()
    try:
        pretrain(args.out, args.minutes, args.seed, args.steps, args.batch, args.lr, init=args.init)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
