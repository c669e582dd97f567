"""The synthetic depth scenes the shipped extractor was pre-trained on (:mod:`bedtask.learning.pretrain`).

The scenes are generic (planes and ramps, tables, boxes, Gaussian bumps, sheets with folds and creases, seen
from above at an angle by a noisy depth sensor), with no bed-making data and not the bedtask simulator, so the
features learnt on them are generic too — edges, corners, local maxima, slopes and heights.

Each 224×224 image (single channel in [0, 255], triplicated, like the real
input) comes with

* ``labels`` — which of 7 element types the scene contains (multi-label classification);
* ``heat`` — 2 coarse heatmaps at the extractor's stride (28×28): visible corners of
  polygons (tables, boxes, sheets) and the peaks of bumps;
* ``edge`` — a 28×28 map of object boundaries and depth discontinuities;
* ``grad`` — the mean depth gradient (x, y) per cell;
* ``depth`` — the mean clean depth per cell (so noise and holes must be seen through).

A scene is drawn from a seeded generator (:func:`make_scene`): the same state, the same scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from .nets import INPUT_SIZE

#: The element types of the scene-classification target, in label order.
ELEMENTS = ("ramp", "table", "box", "bump", "sheet", "fold", "holes")

#: How often each element is in a scene, in the order of :data:`ELEMENTS`.
_PRESENCE = (0.4, 0.45, 0.5, 0.45, 0.55, 0.4, 0.4)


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


@dataclass
class _Scene:
    """A scene being drawn: the heights above the supporting plane and what lies on top at each pixel."""

    size: int
    xx: np.ndarray
    yy: np.ndarray
    height: np.ndarray
    ids: np.ndarray  # which object is on top at each pixel (0: the ground)
    corners: list[tuple[int, float, float]] = field(default_factory=list)  # (object id, x, y)
    peaks: list[tuple[float, float]] = field(default_factory=list)
    next_id: int = 1
    drawn: dict[str, int] = field(default_factory=lambda: dict.fromkeys(ELEMENTS, 0))  # how many landed
    sheet_mask: np.ndarray | None = None

    def place(self, mask: np.ndarray, corners=()) -> None:
        """A new object on top where ``mask`` is, with these corners."""
        self.ids[mask] = self.next_id
        self.corners += [(self.next_id, float(x), float(y)) for x, y in corners]
        self.next_id += 1


def _add_ramp(rng: np.random.Generator, sc: _Scene) -> None:
    """A step or a ramp along a random line."""
    s, xx, yy = sc.size, sc.xx, sc.yy
    a = rng.uniform(0, 2 * np.pi)
    d = (xx - rng.uniform(0.2, 0.8) * s) * np.cos(a) + (yy - rng.uniform(0.2, 0.8) * s) * np.sin(a)
    if rng.random() < 0.5:
        sc.height += np.where(d > 0, rng.uniform(0.04, 0.15), 0.0).astype(np.float32)
        sc.place(d > 0)
    else:
        sc.height += (np.clip(d, 0, None) * rng.uniform(0.0008, 0.003)).astype(np.float32)


def _add_table(rng: np.random.Generator, sc: _Scene) -> None:
    """A large raised flat top."""
    s, xx, yy = sc.size, sc.xx, sc.yy
    pts = _rect(rng, s, 0.35, 0.9)
    m = _fill((s, s), pts)
    top = rng.uniform(0.08, 0.3) + rng.uniform(-3e-4, 3e-4) * (xx - s / 2) + rng.uniform(-3e-4, 3e-4) * (yy - s / 2)
    sc.height = np.where(m, top, sc.height).astype(np.float32)
    sc.place(m, pts)


def _add_boxes(rng: np.random.Generator, sc: _Scene) -> None:
    s = sc.size
    for _ in range(int(rng.integers(1, 5))):
        pts = _rect(rng, s, 0.07, 0.3)
        m = _fill((s, s), pts)
        if not m.any():
            continue
        top = float(np.median(sc.height[m])) + rng.uniform(0.03, 0.2)
        sc.height[m] = top
        sc.place(m, pts)
        sc.drawn["box"] += 1


def _add_bumps(rng: np.random.Generator, sc: _Scene) -> None:
    s, xx, yy = sc.size, sc.xx, sc.yy
    for _ in range(int(rng.integers(1, 8))):
        cx, cy = rng.uniform(0.05, 0.95, 2) * s
        sig = rng.uniform(6, 24)
        sc.height += (rng.uniform(0.03, 0.12) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sig**2))).astype(
            np.float32
        )
        sc.peaks.append((float(cx), float(cy)))


def _add_sheets(rng: np.random.Generator, sc: _Scene) -> None:
    """Cloth-like polygons draped over whatever is there."""
    s = sc.size
    for _ in range(int(rng.integers(1, 4))):
        pts = _polygon(rng, s)
        m = _fill((s, s), pts)
        if not m.any():
            continue
        k = int(rng.choice([5, 9, 13]))
        draped = cv2.GaussianBlur(sc.height, (k, k), 0)
        wrinkles = rng.uniform(0.0, 0.025) * _smooth_field(rng, s, int(rng.integers(6, 16)))
        sc.height = np.where(m, draped + rng.uniform(0.008, 0.04) + wrinkles, sc.height).astype(np.float32)
        sc.sheet_mask |= m
        sc.drawn["sheet"] += 1
        sc.place(m, _sharp_vertices(pts))


def _add_folds(rng: np.random.Generator, sc: _Scene) -> None:
    """Creases and folds: ridges along random segments, on the sheets if any."""
    s = sc.size
    region = sc.sheet_mask if sc.sheet_mask.any() else np.ones((s, s), bool)
    for _ in range(int(rng.integers(1, 6))):
        a, b = rng.uniform(0, s, 2), rng.uniform(0, s, 2)
        w = rng.uniform(5, 14)
        ridge = rng.uniform(0.01, 0.05) * np.clip(1 - _segment_distance(sc.xx, sc.yy, a, b) / w, 0, None)
        if rng.random() < 0.3:
            ridge = -ridge  # a crease rather than a fold
        sc.height += np.where(region, ridge, 0).astype(np.float32)


def _sense(rng: np.random.Generator, plane: np.ndarray, sc: _Scene, holes: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(clean, image)``: what the sensor sees of the scene, without and with its noise, blur, holes and dots.

    Depth = plane - height (× a viewing factor); no return beyond the cut-off or too near (all heights scaled
    by one log-uniform factor, so scenes run from subtle to high-contrast)."""
    s = sc.size
    depth = plane - sc.height * float(np.exp(rng.uniform(np.log(0.7), np.log(2.5))))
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
    if holes:  # sensor drop-outs: blobs of zeros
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
    return clean, np.clip(np.round(img), 0, 255).astype(np.float32)


def _targets(sc: _Scene, clean: np.ndarray, img: np.ndarray, present: np.ndarray, stride: int) -> Sample:
    """The scene's :class:`Sample`: its image and the targets at the stride."""
    s, ids = sc.size, sc.ids
    grid = s // stride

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
    for oid, x, y in sc.corners:
        if not (0 <= x < s and 0 <= y < s):
            continue
        xi, yi = int(x), int(y)
        if (ids[max(yi - 1, 0):yi + 2, max(xi - 1, 0):xi + 2] == oid).any() and clean[yi, xi] > 0:
            visible.append((x, y))
    peaks = [(x, y) for x, y in sc.peaks if 0 <= x < s and 0 <= y < s and clean[int(y), int(x)] > 0]
    heat = np.stack([_render_heat(visible, grid, stride), _render_heat(peaks, grid, stride)])
    labels = present.astype(np.float32)
    for name in ("box", "sheet"):
        labels[ELEMENTS.index(name)] = float(sc.drawn[name] > 0)
    grad = np.clip(np.stack([pool(gx), pool(gy)]) / 4.0, -3, 3)
    return Sample(img, labels, heat, pool(boundary.astype(np.float32), "max"), grad, pool(clean) / 255.0 - 0.5)


#: How each element is drawn, in the order the elements are laid (the holes are the sensor's: :func:`_sense`).
_DRAW = {"ramp": _add_ramp, "table": _add_table, "box": _add_boxes, "bump": _add_bumps, "sheet": _add_sheets,
         "fold": _add_folds}


def make_scene(rng: np.random.Generator, size: int = INPUT_SIZE[0], stride: int = 8) -> Sample:
    """One synthetic depth scene and its targets, drawn with ``rng`` (deterministic given its state)."""
    s = size
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float32)
    present = rng.random(len(ELEMENTS)) < np.array(_PRESENCE)
    has = dict(zip(ELEMENTS, present, strict=True))

    # depth of the supporting plane, as a fraction of the sensor cut-off: a camera looking down at an angle
    base = rng.uniform(0.45, 0.9)
    plane = base - rng.uniform(0.0, 0.45) * (yy / s - 0.5) + rng.uniform(-0.12, 0.12) * (xx / s - 0.5)
    height = 0.015 * _smooth_field(rng, s, int(rng.integers(3, 9)))  # gentle unevenness everywhere
    sc = _Scene(s, xx, yy, height, np.zeros((s, s), np.int32), sheet_mask=np.zeros((s, s), bool))
    for name, draw in _DRAW.items():
        if has[name]:
            draw(rng, sc)
    clean, img = _sense(rng, plane, sc, bool(has["holes"]))
    return _targets(sc, clean, img, present, stride)


def make_batch(rng: np.random.Generator, n: int, size: int = INPUT_SIZE[0], stride: int = 8) -> dict[str, Tensor]:
    """``n`` scenes as tensors: ``image`` (n, 3, S, S) in [0, 255] and the targets."""
    samples = [make_scene(rng, size, stride) for _ in range(n)]
    img = np.stack([x.image for x in samples])
    out = {"image": torch.from_numpy(np.ascontiguousarray(np.repeat(img[:, None], 3, axis=1)))}
    for name in ("labels", "heat", "edge", "grad", "depth"):
        out[name] = torch.from_numpy(np.stack([getattr(x, name) for x in samples]))
    return out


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
