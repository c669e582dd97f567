"""``harris``: OpenCV's Harris corner detector on the depth image, as the paper tried it.

    "We applied the HCD to get a set of candidates.  Then, we selected the
    corners lying on the bed surface, and picked the one closest to the bottom
    right of the image.  We used a detector tuned for high sensitivity (block
    size 2, Sobel aperture 1, k = 0.001)." (Seita et al., Section IV-C; the
    authors' code used k = 0.04.)

The pipeline:

1. **Preprocess like the paper's network input**: depth beyond ``max_depth``
   (1.4 m) -> 0, then scale 0..``max_depth`` to 0..255, as float32 (a fixed
   scale, so responses compare across images).  With ``fill_holes`` (default on) the pixels where the
   sensor gave no return are first filled from their neighbours
   (``cv2.inpaint``), so the sensor's speckle holes do not each become a
   "corner"; the ``max_depth`` cut-off itself is applied afterwards, as the
   paper did.
2. ``cv2.cornerHarris(image, block_size, ksize, k)``.
3. The pixels **on the bed surface**: deprojected (with the measured depth)
   over the bed-top rectangle shrunk by ``margin`` (so the mattress's own
   outline and the headboard are not "corners on the bed"), no lower than
   ``surface_tolerance`` below the bed-top plane, and at least ``edge_px``
   pixels away from any zeroed pixel (the ``max_depth`` cut-off draws an
   artificial edge across a bed seen from afar, whose response would dwarf
   every real one).  ``near_half`` keeps only those on the robot's half.
4. **Corners** are the bed-surface pixels whose response exceeds ``threshold``
   times the largest response on the bed surface *and* the response of an
   ideal right-angled depth step of ``min_step`` metres (computed with the same
   preprocessing and detector settings).  The relative threshold is the usual
   OpenCV recipe; the absolute floor is what lets an empty bed — where the
   largest response is sensor noise — have no corner at all.
5. Choose the corner **closest to the anchor**: the image's bottom-right
   corner seen from the ``bottom`` side.  The view from the ``top`` side is the
   mirror image (the head of the bed is on the right, the free end on the
   left), so there the anchor is the bottom-left corner (``anchor: auto``);
   ``bottom-right`` / ``bottom-left`` force one, and ``foot-corner`` uses the
   projection of the bed-top corner at the foot on the robot's side.

No candidate -> ``none`` with the reason ``"no corner"``.  ``info`` records the
number of ``candidates`` and the chosen corner's ``strength`` (its response over the ``min_step`` floor).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..geometry import project
from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy
from .params import check_bool, check_choice, check_int, check_number, choice, flag, integer, number
from .scene import on_half, over_bed, scene_points

ANCHORS = ("auto", "bottom-right", "bottom-left", "foot-corner")


class HarrisStrategy(PickPointStrategy):
    """The Harris corner on the bed closest to the robot side's bottom-right (registered as ``harris``).

    Parameters
    ----------
    block_size:
        neighbourhood size of ``cv2.cornerHarris`` (default 2, the paper's).
    ksize:
        Sobel aperture: 1, 3, 5 or 7 (default 1, the paper's).
    k:
        Harris free parameter (default 0.001, the paper's; the authors' code used 0.04).
    threshold:
        a pixel is a corner if its response exceeds this fraction of the largest response on the bed
        surface (default 0.01) ...
    min_step:
        ... and the response of an ideal corner of a depth step this high, metres (default 0.02).
    max_depth:
        depth beyond this (m) is set to 0 before detection, as in the paper's preprocessing (default 1.4).
    fill_holes:
        fill no-return pixels from their neighbours before detection (default true).
    margin:
        grow (positive) or shrink (negative) the bed-top rectangle a corner must lie over, metres (default -0.03).
    surface_tolerance:
        a corner may lie at most this far below the bed-top plane, metres (default 0.01).
    edge_px:
        a corner must be at least this many pixels from a zeroed (cut-off or no-return) pixel (default 2).
    near_half:
        keep only corners on the robot's half of the bed (default false, like the paper).
    anchor:
        ``auto`` (bottom-right from the bottom side, bottom-left from the top side), ``bottom-right``,
        ``bottom-left`` or ``foot-corner`` (default ``auto``).
    """

    name = "harris"
    PARAMS = {
        "block_size": integer(2, "neighbourhood size of cv2.cornerHarris", lo=1),
        "ksize": integer(1, "Sobel aperture", choices=(1, 3, 5, 7)),
        "k": number(0.001, "Harris free parameter", 0.0, 0.25),
        "threshold": number(0.01, "corner if its response exceeds this fraction of the largest on the bed",
                            0.0, 1.0, lo_open=True),
        "min_step": number(0.02, "... and the response of an ideal corner of a depth step this high, m", lo=0.0),
        "max_depth": number(1.4, "depth beyond this is set to 0 before detection, m", lo=0.0, lo_open=True),
        "fill_holes": flag(True, "fill no-return pixels from their neighbours before detection"),
        "margin": number(-0.03, "grow (+) or shrink (-) the bed-top rectangle a corner must lie over, m",
                         -0.2, 0.2),
        "surface_tolerance": number(0.01, "a corner may lie at most this far below the bed-top plane, m",
                                    0.0, 0.2),
        "edge_px": integer(2, "a corner's least distance from a zeroed pixel, pixels"),
        "near_half": flag(False, "keep only corners on the robot's half of the bed"),
        "anchor": choice("auto", "the image corner the chosen corner is nearest to", ANCHORS),
    }

    def __init__(self, block_size: int = 2, ksize: int = 1, k: float = 0.001, threshold: float = 0.01,
                 min_step: float = 0.02, max_depth: float = 1.4, fill_holes: bool = True, margin: float = -0.03,
                 surface_tolerance: float = 0.01, edge_px: int = 2, near_half: bool = False,
                 anchor: str = "auto") -> None:
        super().__init__()
        n = "harris"
        self.block_size = check_int(n, "block_size", block_size, lo=1)
        self.ksize = check_int(n, "ksize", ksize, choices=(1, 3, 5, 7))
        self.k = check_number(n, "k", k, 0.0, 0.25)
        self.threshold = check_number(n, "threshold", threshold, 0.0, 1.0, lo_open=True)
        self.min_step = check_number(n, "min_step", min_step, 0.0)
        self.max_depth = check_number(n, "max_depth", max_depth, 0.0, lo_open=True)
        self.fill_holes = check_bool(n, "fill_holes", fill_holes)
        self.margin = check_number(n, "margin", margin, -0.2, 0.2)
        self.surface_tolerance = check_number(n, "surface_tolerance", surface_tolerance, 0.0, 0.2)
        self.edge_px = check_int(n, "edge_px", edge_px)
        self.near_half = check_bool(n, "near_half", near_half)
        self.anchor = check_choice(n, "anchor", anchor, ANCHORS)
        self.floor = self.reference_response(self.min_step)

    def reference_response(self, step: float) -> float:
        """The largest response to an ideal right-angled corner of a depth step of ``step`` metres."""
        size = 4 * (self.block_size + self.ksize) + 8
        img = np.zeros((size, size), np.float32)
        img[size // 2:, size // 2:] = np.float32(step * 255.0 / self.max_depth)
        return float(cv2.cornerHarris(img, self.block_size, self.ksize, self.k).max())

    # -- the steps ----------------------------------------------------------------
    def preprocess(self, depth: np.ndarray) -> np.ndarray:
        """The detector's input: H×W float32 in 0..255 (see the module docstring)."""
        d = np.asarray(depth, np.float32).copy()
        holes = ~(d > 0)
        if self.fill_holes and holes.any():
            d[holes] = 0.0
            d = cv2.inpaint(d, holes.astype(np.uint8), 3, cv2.INPAINT_NS)
        d[d > self.max_depth] = 0.0
        if not np.any(d > 0):
            raise ValueError(f"no depth within {self.max_depth:g} m")
        return d * np.float32(255.0 / self.max_depth)

    def surface(self, obs: Observation, side: Side, image: np.ndarray) -> np.ndarray:
        """H×W bool: the pixels on the bed surface where a corner may be (step 3), given the detector's input."""
        pts = scene_points(obs)
        keep = over_bed(pts, self.bed, self.margin)
        with np.errstate(invalid="ignore"):
            keep &= pts[..., 2] >= self.bed.height - self.surface_tolerance
        if self.near_half:
            keep &= on_half(pts, side, 0.0)
        if self.edge_px > 0:
            zero = (image <= 0).astype(np.uint8)
            near_zero = cv2.dilate(zero, np.ones((2 * self.edge_px + 1,) * 2, np.uint8))
            keep &= near_zero == 0
        return keep

    def candidates(self, obs: Observation, side: Side) -> tuple[np.ndarray, np.ndarray]:
        """``(mask, response)``: the H×W corners on the bed surface, and the Harris response."""
        image = self.preprocess(obs.depth)
        r = cv2.cornerHarris(image, self.block_size, self.ksize, self.k)
        keep = self.surface(obs, side, image)
        if not keep.any():
            return keep, r
        peak = float(r[keep].max())
        return keep & (r > max(self.threshold * peak, self.floor)), r

    def anchor_pixel(self, obs: Observation, side: Side) -> tuple[float, float]:
        """The image point the chosen corner is closest to."""
        h, w = obs.depth.shape
        anchor = self.anchor
        if anchor == "auto":
            anchor = "bottom-right" if side is Side.BOTTOM else "bottom-left"
        if anchor == "bottom-right":
            return float(w - 1), float(h - 1)
        if anchor == "bottom-left":
            return 0.0, float(h - 1)
        foot = self.bed.side_corners(side)[1]
        uv, z = project(foot, obs.intrinsics, obs.camera_pose)
        if not z > 0:
            raise ValueError("the bed's foot corner is behind the camera")
        return float(uv[0]), float(uv[1])

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        mask, r = self.candidates(obs, side)
        vs, us = np.nonzero(mask)
        if len(us) == 0:
            return PickPointResult.none("no corner", candidates=0)
        au, av = self.anchor_pixel(obs, side)
        i = int(np.argmin((us - au) ** 2 + (vs - av) ** 2))
        u, v = int(us[i]), int(vs[i])
        strength = round(float(r[v, u] / self.floor), 3) if self.floor > 0 else None
        return PickPointResult.found(float(u), float(v), candidates=int(len(us)), strength=strength)

    def __repr__(self) -> str:
        return (f"HarrisStrategy(block_size={self.block_size}, ksize={self.ksize}, k={self.k}, "
                f"threshold={self.threshold}, min_step={self.min_step}, max_depth={self.max_depth}, "
                f"fill_holes={self.fill_holes}, "
                f"margin={self.margin}, edge_px={self.edge_px}, near_half={self.near_half}, anchor={self.anchor!r})")
