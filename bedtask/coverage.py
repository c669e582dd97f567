"""Blanket coverage of the bed top: the paper's metric, from a top-down image.

The paper measures *blanket coverage* as the percentage of the bed's top surface
covered by the blanket, by contour detection on a top-down camera image.  The
authors clicked the bed corners by hand; here nobody has to:

* :func:`image_coverage` finds the bed top in the image by projecting
  :attr:`BedGeometry.top_corners` through the calibrated top-down camera of an
  :class:`~bedtask.types.Observation` (or takes a polygon found once by
  :func:`detect_bed_region` on an image of the uncovered bed), segments the
  visible, *uncovered* bed sheet by colour (:func:`segment_sheet`), and returns
  ``1 - uncovered / bed`` where both areas are measured on the bed plane (each
  pixel is weighted by the bed-top area it sees, so an oblique camera gives the
  same number as one straight above).
* :func:`draw_coverage` overlays the result on the image, for reports.

The simulator's ground truth, the area under the cloth mesh, is measured beside the
simulation (``drivers/sim/coverage.py``); the task itself needs only the image.

The sheet is dark blue; the blankets it must be told apart from include white,
a yellow-and-sky-blue pattern and teal.  Colour thresholds are in OpenCV's HSV
(hue 0-180, saturation and value 0-255) and are parameters: see
:data:`SHEET_HSV`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .geometry import project
from .types import BedGeometry, Observation

#: Default HSV range ``(lower, upper)`` of the uncovered sheet, OpenCV scale
#: (H 0-180, S and V 0-255).  The sheet (RGB about (25, 35, 95)) has hue ~116,
#: saturation ~190 and a value that shading moves between ~30 and ~190.
#: The hue window excludes teal (hue 90); the saturation floor excludes sky blue
#: (RGB (120, 170, 230): hue 106, saturation 122) in any lighting, and the value
#: ceiling excludes it once more when lit; white and yellow fail on saturation
#: and hue.
SHEET_HSV: tuple[tuple[int, int, int], tuple[int, int, int]] = ((100, 140, 15), (135, 255, 210))

_SHIFT = 8  # fixed-point bits for sub-pixel polygon coordinates in cv2 fill calls
_CORNER_NAMES = ("head-bottom", "foot-bottom", "foot-top", "head-top")


# --------------------------------------------------------------------------- image coverage


@dataclass
class CoverageResult:
    """Coverage measured from one top-down image.

    ``coverage``: fraction of the bed top covered by the blanket, in ``[0, 1]``.
    ``bed_polygon``: the bed top in the image, (4, 2) float pixel ``(u, v)``
    corners (for a calibrated camera in the order of :attr:`BedGeometry.top_corners`).
    ``uncovered_contours``: boundaries of the uncovered regions, each (K, 2) int32
    pixel coordinates; outer boundaries and the boundaries of holes in them
    (``cv2.RETR_CCOMP``) — areas come from ``uncovered_mask``, so holes count as covered.
    ``uncovered_mask``: H×W bool, the uncovered sheet pixels inside the bed top.
    ``bed_mask``: H×W bool, the pixels of the bed top.
    """

    coverage: float
    bed_polygon: np.ndarray
    uncovered_contours: list[np.ndarray]
    uncovered_mask: np.ndarray
    bed_mask: np.ndarray | None = None

    @property
    def percent(self) -> float:
        """``coverage`` in percent."""
        return 100.0 * self.coverage

    def draw(self, rgb: np.ndarray) -> np.ndarray:
        """Shorthand for :func:`draw_coverage` ``(rgb, self)``."""
        return draw_coverage(rgb, self)


def _check_rgb(rgb, what: str = "rgb") -> np.ndarray:
    if not isinstance(rgb, np.ndarray):
        raise ValueError(f"{what} must be an HxWx3 uint8 numpy array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] < 2 or rgb.shape[1] < 2:
        raise ValueError(f"{what} must be an HxWx3 uint8 image, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{what} must be uint8 (0-255), got dtype {rgb.dtype}")
    return rgb


def _check_hsv_range(sheet_hsv) -> tuple[np.ndarray, np.ndarray]:
    try:
        a = np.asarray(sheet_hsv, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"sheet_hsv must be ((h, s, v) lower, (h, s, v) upper), got {sheet_hsv!r}") from None
    if a.shape != (2, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"sheet_hsv must be ((h, s, v) lower, (h, s, v) upper), got {sheet_hsv!r}")
    hi_limit = np.array([180, 255, 255])
    if np.any(a < 0) or np.any(a > hi_limit) or np.any(a[0] > a[1]):
        raise ValueError(
            f"sheet_hsv {a.astype(int).tolist()} is not a valid OpenCV HSV range: need 0 <= lower <= upper "
            "with hue <= 180 and saturation, value <= 255"
        )
    return a[0].astype(np.uint8), a[1].astype(np.uint8)


def segment_sheet(
    rgb: np.ndarray,
    sheet_hsv=SHEET_HSV,
    morph_kernel: int = 5,
) -> np.ndarray:
    """Pixels of ``rgb`` (H×W×3 uint8, RGB order) that look like the uncovered sheet: an H×W bool mask.

    A pixel is sheet when its HSV colour lies in ``sheet_hsv`` = ``(lower, upper)``
    (OpenCV scale).  The mask is then cleaned by a morphological open (removes
    isolated sheet-coloured specks on a blanket) and close (fills pin-holes in the
    sheet) with an elliptical kernel of ``morph_kernel`` pixels (0 or 1: no cleaning).
    """
    _check_rgb(rgb)
    lower, upper = _check_hsv_range(sheet_hsv)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, lower, upper)
    if morph_kernel and morph_kernel > 1:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(morph_kernel), int(morph_kernel)))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    return mask > 0


def _order_image_corners(pts: np.ndarray) -> np.ndarray:
    """Corners clockwise on screen (v down), starting at the one nearest the image's top-left."""
    c = pts.mean(axis=0)
    ang = np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0])
    pts = pts[np.argsort(ang)]
    return np.roll(pts, -int(np.argmin(pts.sum(axis=1))), axis=0)


def _line_intersection(l1: np.ndarray, l2: np.ndarray) -> np.ndarray | None:
    """Intersection of two lines given as (vx, vy, x0, y0), or None if (nearly) parallel."""
    d1, p1 = l1[:2], l1[2:]
    d2, p2 = l2[:2], l2[2:]
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-6:
        return None
    t = ((p2[0] - p1[0]) * d2[1] - (p2[1] - p1[1]) * d2[0]) / den
    return p1 + t * d1


def detect_bed_region(
    rgb: np.ndarray,
    *,
    sheet_hsv=SHEET_HSV,
    morph_kernel: int = 5,
    min_area_frac: float = 0.01,
    refine: bool = True,
) -> np.ndarray:
    """Find the bed top in an image of the *uncovered* bed, by contour detection.

    The largest sheet-coloured contour (see :func:`segment_sheet`) is approximated
    by a quadrilateral with ``cv2.approxPolyDP`` on its convex hull; with ``refine``
    each side is then re-fitted to the contour points along it (``cv2.fitLine``)
    and the corners are the intersections of adjacent sides (sub-pixel, and robust
    to rounded or clipped corners).

    Returns (4, 2) float pixel corners ``(u, v)``, clockwise on screen starting at
    the one nearest the image's top-left corner.  Use it once, on a picture of the
    bed without blanket, when the top-down camera is not calibrated, and pass the
    result as ``bed_polygon`` to :func:`image_coverage`.

    Raises ``ValueError`` if no sheet-coloured region covers ``min_area_frac`` of the
    image or none is close to a quadrilateral.
    """
    cnt = _largest_sheet_region(rgb, sheet_hsv, morph_kernel, min_area_frac)
    hull = cv2.convexHull(cnt)
    peri = cv2.arcLength(hull, True)
    quad = _order_image_corners(_quadrilateral(hull, peri))
    if not refine:
        return quad
    return _refined_corners(quad, cnt.reshape(-1, 2).astype(float), peri)


def _largest_sheet_region(rgb: np.ndarray, sheet_hsv, morph_kernel: int, min_area_frac: float) -> np.ndarray:
    """The outer contour of the largest sheet-coloured region of ``rgb``; ``ValueError`` if there is none that
    covers ``min_area_frac`` of the image."""
    mask = segment_sheet(rgb, sheet_hsv, morph_kernel).astype(np.uint8)
    h, w = mask.shape
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ValueError("detect_bed_region: no sheet-coloured pixels in the image (is the bed in view, uncovered?)")
    cnt = max(contours, key=cv2.contourArea)
    area = cv2.contourArea(cnt)
    if area < min_area_frac * h * w:
        raise ValueError(
            f"detect_bed_region: the largest sheet-coloured region is {area:.0f} px, under "
            f"{min_area_frac:.0%} of the {w}x{h} image (is the bed in view, uncovered?)"
        )
    return cnt


def _quadrilateral(hull: np.ndarray, peri: float) -> np.ndarray:
    """The convex ``hull`` (of perimeter ``peri``) approximated by four corners (``cv2.approxPolyDP``, the
    finest tolerance that gives four); ``ValueError`` if none does."""
    for eps in (0.01, 0.02, 0.03, 0.05, 0.08):
        approx = cv2.approxPolyDP(hull, eps * peri, True)
        if len(approx) == 4:
            return approx.reshape(4, 2).astype(float)
    raise ValueError(
        "detect_bed_region: the largest sheet-coloured region is not a quadrilateral "
        f"({len(approx)} sides at the coarsest approximation); is the bed fully in view and uncovered?"
    )


def _refined_corners(quad: np.ndarray, pts: np.ndarray, peri: float) -> np.ndarray:
    """``quad``'s corners as the intersections of its sides re-fitted to the contour points ``pts`` along them
    (``cv2.fitLine``); ``quad`` itself where a side is too short or too thinly supported, or a corner would
    move more than 5 % of the perimeter ``peri``."""
    centre = quad.mean(axis=0)
    lines = []
    for i in range(4):
        line = _fit_side(quad[i], quad[(i + 1) % 4], pts, centre)
        if line is None:
            return quad
        lines.append(line)
    refined = []
    for i in range(4):
        p = _line_intersection(lines[i - 1], lines[i])
        if p is None or np.hypot(*(p - quad[i])) > 0.05 * peri:
            return quad
        refined.append(p)
    return np.array(refined)


def _fit_side(a: np.ndarray, b: np.ndarray, pts: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
    """The line (vx, vy, x0, y0) fitted to the contour points ``pts`` along the side ``a`` -> ``b`` (its middle
    80 %), moved half a pixel away from ``centre``; ``None`` for a side under 4 px or with under 5 points."""
    d = b - a
    length = float(np.hypot(*d))
    if length < 4:
        return None
    n = np.array([-d[1], d[0]]) / length
    t = (pts - a) @ d / length**2
    off = (pts - a) @ n
    sel = pts[(t > 0.1) & (t < 0.9) & (np.abs(off) < max(2.0, 0.01 * length))]
    if len(sel) < 5:
        return None
    line = cv2.fitLine(sel.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).reshape(4).astype(float)
    # contour points are the centres of the outermost sheet pixels: the edge is half a pixel further out
    nrm = np.array([-line[1], line[0]])
    if (centre - line[2:]) @ nrm > 0:
        nrm = -nrm
    line[2:] += 0.5 * nrm
    return line


def _bed_polygon_from_camera(obs: Observation, bed: BedGeometry, h: int, w: int, tol: float) -> np.ndarray:
    intr = obs.intrinsics
    if (intr.height, intr.width) != (h, w):
        raise ValueError(
            f"rgb is {w}x{h} but the camera intrinsics are for {intr.width}x{intr.height} images"
        )
    uv, z = project(bed.top_corners, intr, obs.camera_pose)
    for name, (u, v), zi in zip(_CORNER_NAMES, uv, z, strict=True):
        if not zi > 1e-6:
            raise ValueError(f"bed not in view: its {name} top corner is behind the camera")
        if not (-0.5 - tol <= u <= w - 0.5 + tol and -0.5 - tol <= v <= h - 0.5 + tol):
            raise ValueError(
                f"bed not in view: its {name} top corner projects to pixel ({u:.1f}, {v:.1f}), outside the "
                f"{w}x{h} image; the whole bed top must be visible to measure coverage"
            )
    return uv


def _check_polygon(poly, h: int, w: int, tol: float) -> np.ndarray:
    try:
        p = np.asarray(poly, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"bed_polygon must be (4, 2) pixel corners, got {poly!r}") from None
    if p.shape != (4, 2) or not np.all(np.isfinite(p)):
        raise ValueError(f"bed_polygon must be (4, 2) finite pixel corners, got shape {p.shape}")
    edges = np.roll(p, -1, axis=0) - p
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    if not (np.all(turns > 0) or np.all(turns < 0)):
        raise ValueError(
            "bed_polygon must be a convex quadrilateral with its corners in cyclic order, "
            f"got {np.round(p, 1).tolist()}"
        )
    bad = (p[:, 0] < -0.5 - tol) | (p[:, 0] > w - 0.5 + tol) | (p[:, 1] < -0.5 - tol) | (p[:, 1] > h - 0.5 + tol)
    if np.any(bad):
        u, v = p[np.argmax(bad)]
        raise ValueError(f"bed not in view: bed_polygon corner ({u:.1f}, {v:.1f}) is outside the {w}x{h} image")
    return p


def _area_weights(poly: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """Bed-plane area seen by each pixel of ``box`` (x0, y0, x1, y1), up to one constant factor.

    ``poly`` is the image of a planar rectangle; the homography image -> rectangle
    (any rectangle: they differ by an affine map, whose Jacobian is constant) has
    Jacobian determinant ``det(H) / (h3 . p)^3`` at pixel ``p``.
    """
    dst = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    hm = cv2.getPerspectiveTransform(poly.astype(np.float32), dst).astype(float)
    x0, y0, x1, y1 = box
    u = np.arange(x0, x1, dtype=float)
    v = np.arange(y0, y1, dtype=float)
    q3 = hm[2, 0] * u[None, :] + hm[2, 1] * v[:, None] + hm[2, 2]
    return np.abs(np.linalg.det(hm)) / np.abs(q3) ** 3


def image_coverage(
    obs: Observation | np.ndarray,
    bed: BedGeometry = BedGeometry(),  # noqa: B008 - frozen dataclass, immutable default
    *,
    bed_polygon: np.ndarray | None = None,
    sheet_hsv=SHEET_HSV,
    morph_kernel: int = 5,
    edge_px: int = 3,
    min_area: float = 5e-4,
    view_tolerance_px: float = 1.0,
) -> CoverageResult:
    """Blanket coverage of the bed top from a top-down image: the paper's metric, with no clicks.

    ``obs`` is an :class:`Observation` from a calibrated top-down camera (its
    ``rgb``, ``intrinsics`` and ``camera_pose`` in the bed frame are used; depth is
    not), or a bare H×W×3 uint8 RGB image together with ``bed_polygon``.

    1. The bed top in the image is ``bed.top_corners`` projected through the camera,
       unless ``bed_polygon`` ((4, 2) pixel corners in cyclic order, e.g. from
       :func:`detect_bed_region`) is given.
    2. The uncovered sheet is segmented by colour (:func:`segment_sheet` with
       ``sheet_hsv`` and ``morph_kernel``).
    3. Uncovered regions are kept inside the bed top.  In a band of ``edge_px``
       pixels along the bed outline, where pixels mix sheet and floor (and where a
       slightly-off calibration lands), a pixel is uncovered when uncovered sheet
       lies within ``edge_px`` pixels inside the band.  Connected uncovered regions
       smaller than ``min_area`` (a fraction of the bed top) are ignored as specks.
    4. ``coverage = 1 - uncovered area / bed-top area``, clipped to [0, 1], where both
       areas are on the bed plane: each pixel counts with the bed area it sees
       (through the image -> bed-top homography), so perspective does not bias it.

    Raises ``ValueError`` with the reason for a malformed image, a bed top not
    fully in the image (within ``view_tolerance_px``), or invalid parameters.
    """
    rgb = _coverage_image(obs, bed_polygon)
    if not 0 <= min_area < 1:
        raise ValueError(f"min_area must be a fraction of the bed area in [0, 1), got {min_area}")
    if edge_px < 0:
        raise ValueError(f"edge_px must be >= 0, got {edge_px}")
    h, w = rgb.shape[:2]
    poly = (_check_polygon(bed_polygon, h, w, view_tolerance_px) if bed_polygon is not None
            else _bed_polygon_from_camera(obs, bed, h, w, view_tolerance_px))
    bed_mask = _bed_mask(poly, h, w)
    # work in the bed's bounding box (plus room for the morphology) for speed
    box = x0, y0, x1, y1 = _bed_box(poly, h, w, pad=int(max(morph_kernel, 2 * edge_px + 1)) + 2)
    sheet = segment_sheet(np.ascontiguousarray(rgb[y0:y1, x0:x1]), sheet_hsv, morph_kernel).astype(np.uint8)
    bmask = bed_mask[y0:y1, x0:x1]
    weights = _area_weights(poly, box)
    bed_area = float((weights * bmask).sum())
    unc = _without_specks(_uncovered_in_bed(sheet, bmask, edge_px), weights, min_area * bed_area)
    unc_area = float((weights * unc).sum())
    coverage = float(np.clip(1.0 - unc_area / bed_area, 0.0, 1.0))

    contours, _ = cv2.findContours(unc, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE, offset=(x0, y0))
    uncovered = np.zeros((h, w), bool)
    uncovered[y0:y1, x0:x1] = unc > 0
    return CoverageResult(coverage=coverage, bed_polygon=poly,
                          uncovered_contours=[c.reshape(-1, 2).astype(np.int32) for c in contours],
                          uncovered_mask=uncovered, bed_mask=bed_mask > 0)


def _coverage_image(obs, bed_polygon) -> np.ndarray:
    """The RGB image :func:`image_coverage` measures: an :class:`Observation`'s, or a bare image (with a
    ``bed_polygon``); ``ValueError`` naming what is wrong."""
    if isinstance(obs, Observation):
        return _check_rgb(obs.rgb, "observation rgb")
    if isinstance(obs, np.ndarray):
        rgb = _check_rgb(obs)
        if bed_polygon is None:
            raise ValueError(
                "image_coverage of a bare image needs bed_polygon (e.g. detect_bed_region(image_of_uncovered_bed)); "
                "or pass an Observation with the calibrated camera"
            )
        return rgb
    raise ValueError(f"obs must be an Observation or an HxWx3 uint8 array, got {type(obs).__name__}")


def _bed_mask(poly: np.ndarray, h: int, w: int) -> np.ndarray:
    """H×W uint8, 1 on the pixels of the bed top ``poly``; ``ValueError`` if it covers under 100 pixels."""
    bed_mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(bed_mask, [np.round(poly * (1 << _SHIFT)).astype(np.int32)], 1, cv2.LINE_8, _SHIFT)
    n_bed = int(bed_mask.sum())
    if n_bed < 100:
        raise ValueError(f"bed not in view: the bed top covers only {n_bed} px of the {w}x{h} image")
    return bed_mask


def _bed_box(poly: np.ndarray, h: int, w: int, pad: int) -> tuple[int, int, int, int]:
    """The bounding box ``(x0, y0, x1, y1)`` of ``poly`` grown by ``pad`` pixels, inside the H×W image."""
    x0 = max(0, int(np.floor(poly[:, 0].min())) - pad)
    y0 = max(0, int(np.floor(poly[:, 1].min())) - pad)
    x1 = min(w, int(np.ceil(poly[:, 0].max())) + pad + 1)
    y1 = min(h, int(np.ceil(poly[:, 1].max())) + pad + 1)
    return x0, y0, x1, y1


def _uncovered_in_bed(sheet: np.ndarray, bmask: np.ndarray, edge_px: int) -> np.ndarray:
    """The uncovered sheet inside the bed top (uint8 masks); in the band of ``edge_px`` pixels along its
    outline, a pixel is uncovered when uncovered sheet lies within ``edge_px`` pixels inside the band."""
    if edge_px <= 0:
        return sheet & bmask
    k = np.ones((2 * edge_px + 1, 2 * edge_px + 1), np.uint8)
    inner = cv2.erode(bmask, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    unc = sheet & inner
    unc |= cv2.dilate(unc, k) & bmask & (1 - inner)
    return unc


def _without_specks(unc: np.ndarray, weights: np.ndarray, min_area: float) -> np.ndarray:
    """``unc`` without its connected regions (8-connected) of bed-plane area (``weights``) under ``min_area``."""
    n, labels, _, _ = cv2.connectedComponentsWithStats(unc, connectivity=8)
    if n <= 1:
        return unc
    comp_area = np.bincount(labels.ravel(), weights=weights.ravel(), minlength=n)
    keep = comp_area >= min_area
    keep[0] = False
    return keep[labels].astype(np.uint8)


def draw_coverage(rgb: np.ndarray, result: CoverageResult) -> np.ndarray:
    """A copy of ``rgb`` (RGB order) with the bed outline in green, the uncovered regions
    tinted and outlined in red, and the coverage percentage written in the top-left corner."""
    out = _check_rgb(rgb).copy()
    if result.uncovered_mask.shape != out.shape[:2]:
        raise ValueError(
            f"result is for a {result.uncovered_mask.shape[1]}x{result.uncovered_mask.shape[0]} image, "
            f"rgb is {out.shape[1]}x{out.shape[0]}"
        )
    m = result.uncovered_mask
    out[m] = (0.6 * out[m] + 0.4 * np.array([255, 0, 0])).astype(np.uint8)
    if result.uncovered_contours:
        cv2.drawContours(out, [c.reshape(-1, 1, 2) for c in result.uncovered_contours], -1, (255, 0, 0), 1)
    poly = np.round(np.asarray(result.bed_polygon) * (1 << _SHIFT)).astype(np.int32)
    cv2.polylines(out, [poly], True, (0, 255, 0), 2, cv2.LINE_AA, _SHIFT)
    text = f"coverage {result.percent:.1f}%"
    scale = max(0.5, out.shape[0] / 800)
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    cv2.rectangle(out, (4, 4), (12 + tw, 12 + th + base), (0, 0, 0), -1)
    cv2.putText(out, text, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 2, cv2.LINE_AA)
    return out


__all__ = ["SHEET_HSV", "CoverageResult", "detect_bed_region", "draw_coverage", "image_coverage", "segment_sheet"]
