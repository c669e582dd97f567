"""``analytic``: the paper's baseline — the highest reachable point of the blanket, from depth alone.

    "We benchmark with an analytic baseline where the robot grips the highest
    reachable point on the blanket." (Seita et al., Section V-B)

The algorithm uses the depth image and the calibrated camera only — no colour,
no simulator state:

1. deproject every pixel with a return into the bed frame
   (:func:`bedtask.geometry.deproject_image`);
2. keep the points over the bed top (the rectangle of
   :class:`~bedtask.types.BedGeometry`, shrunk by ``margin``: the default keeps
   2 cm clear of the mattress edge and the headboard's face) and on the robot's
   half of it (:class:`~bedtask.geometry.Workspace`'s rule: ``y`` on the robot's
   side of the centre line, up to ``reach_beyond_centre`` past it);
3. height of each point above the bed-top plane; a median filter of
   ``filter_px`` × ``filter_px`` pixels over that height image removes single
   noisy pixels and speckle (the PrimeSense noise is ~3 mm at 1 m, with
   quantisation steps of ~4 mm at 1.2 m), and pixels without a return or outside
   the region count as "low", so a lone return next to a hole cannot win either;
4. the blanket is what stands more than ``min_height`` above the bed top (the
   bare sheet lies within a few millimetres of it) and less than
   ``max_height`` (an arm, a person); fewer than ``min_pixels`` such pixels ->
   ``none`` ("no blanket points on this side");
5. the pick point is the pixel of greatest filtered height.

The result's ``info`` records ``height`` (m above the bed top), ``xyz`` (the
bed-frame point) and ``candidates`` (how many blanket pixels were considered).
A blanket lying flat is below ``min_height`` everywhere: then there is nothing
for this baseline to grab, and it says so.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy
from .params import check_int, check_number, integer, number
from .scene import on_half, over_bed, scene_points

_LOW = -1.0  # filtered "height" of pixels that are not candidates (m)


class AnalyticStrategy(PickPointStrategy):
    """The highest reachable blanket point, from the depth image (registered as ``analytic``).

    Parameters
    ----------
    min_height:
        a point is blanket if it stands more than this above the bed top, metres (default 0.01).
    max_height:
        ... and at most this, metres (default 0.35; higher returns are not the blanket).
    margin:
        grow (positive) or shrink (negative) the bed-top rectangle the points must lie over, metres
        (default -0.02: 2 cm inside the mattress edge and the headboard).
    reach_beyond_centre:
        how far past the bed's centre line the robot's half extends, metres (default 0.0).
    filter_px:
        median filter size over the height image: 1 (none), 3 or 5 pixels (default 5).
    min_pixels:
        fewer blanket pixels than this on the robot's half -> ``none`` (default 20).
    """

    name = "analytic"
    PARAMS = {
        "min_height": number(0.01, "a point is blanket if it stands more than this above the bed top, m", lo=0.0),
        "max_height": number(0.35, "... and at most this (more than min_height), m", lo=0.0, lo_open=True),
        "margin": number(-0.02, "grow (+) or shrink (-) the bed-top rectangle the points must lie over, m",
                         -0.2, 0.2),
        "reach_beyond_centre": number(0.0, "how far past the bed's centre line the robot's half extends, m",
                                      -0.3, 0.3),
        "filter_px": integer(5, "median filter size over the height image, pixels", choices=(1, 3, 5)),
        "min_pixels": integer(20, "fewer blanket pixels than this on the robot's half -> none"),
    }

    def __init__(self, min_height: float = 0.01, max_height: float = 0.35, margin: float = -0.02,
                 reach_beyond_centre: float = 0.0, filter_px: int = 5, min_pixels: int = 20) -> None:
        super().__init__()
        n = "analytic"
        self.min_height = check_number(n, "min_height", min_height, 0.0)
        self.max_height = check_number(n, "max_height", max_height, self.min_height, lo_open=True)
        self.margin = check_number(n, "margin", margin, -0.2, 0.2)
        self.reach_beyond_centre = check_number(n, "reach_beyond_centre", reach_beyond_centre, -0.3, 0.3)
        self.filter_px = check_int(n, "filter_px", filter_px, choices=(1, 3, 5))
        self.min_pixels = max(1, check_int(n, "min_pixels", min_pixels))

    def height_map(self, obs: Observation, side: Side) -> tuple[np.ndarray, np.ndarray]:
        """``(heights, points)``: the filtered H×W height above the bed top of the candidate region
        (``-1`` outside it) and the deprojected points (H, W, 3)."""
        pts = scene_points(obs)
        region = over_bed(pts, self.bed, self.margin) & on_half(pts, side, self.reach_beyond_centre)
        with np.errstate(invalid="ignore"):
            height = pts[..., 2] - np.float32(self.bed.height)
            region &= height <= self.max_height
        hmap = np.where(region, height, _LOW).astype(np.float32)
        if self.filter_px > 1:
            hmap = cv2.medianBlur(hmap, self.filter_px)
            hmap[~region] = _LOW  # the filter must not move the point off the region
        return hmap, pts

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        hmap, pts = self.height_map(obs, side)
        blanket = hmap > self.min_height
        n = int(np.count_nonzero(blanket))
        if n < self.min_pixels:
            return PickPointResult.none(
                f"no blanket points on this side (fewer than {self.min_pixels} pixels stand more than "
                f"{100 * self.min_height:.1f} cm above the bed top)", candidates=n)
        v, u = np.unravel_index(int(np.argmax(hmap)), hmap.shape)
        xyz = pts[v, u]
        return PickPointResult.found(float(u), float(v), height=round(float(hmap[v, u]), 4),
                                     xyz=[round(float(c), 4) for c in xyz], candidates=n)

    def __repr__(self) -> str:
        return (f"AnalyticStrategy(min_height={self.min_height}, max_height={self.max_height}, margin={self.margin}, "
                f"reach_beyond_centre={self.reach_beyond_centre}, filter_px={self.filter_px}, "
                f"min_pixels={self.min_pixels})")
