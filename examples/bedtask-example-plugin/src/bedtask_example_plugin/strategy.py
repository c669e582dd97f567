"""``nearest-corner``: the blanket pixel nearest the bed top's corner at the robot's side."""

from __future__ import annotations

import numpy as np

from bedtask.geometry import deproject_image
from bedtask.nodespec import Param, at_least
from bedtask.pickpoints import PickPointResult, PickPointStrategy


class NearestCornerStrategy(PickPointStrategy):
    """The blanket pixel nearest the bed top's corner on the robot's side (``end``: the head or the foot one).

    A pixel is blanket where its depth point stands more than ``min_height`` m above the bed top, over the bed.
    """

    name = "nearest-corner"
    PARAMS = {
        "end": Param("str", "foot", "which corner of the robot's side: the head or the foot one",
                     choices=("head", "foot")),
        "min_height": Param("float", 0.005, "blanket stands more than this above the bed top, m",
                            check=at_least(0.0)),
    }

    def __init__(self, end: str = "foot", min_height: float = 0.005) -> None:
        super().__init__()
        if end not in ("head", "foot"):
            raise ValueError(f"end must be head or foot, got {end!r}")
        self.end, self.min_height = end, float(min_height)

    def propose(self, obs, side):
        head, foot = self.bed.side_corners(side)
        corner = foot if self.end == "foot" else head
        pts = deproject_image(obs.depth, obs.intrinsics, obs.camera_pose)
        x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
        with np.errstate(invalid="ignore"):
            blanket = self.bed.contains_xy(x, y) & (z > self.bed.height + self.min_height)
        if not blanket.any():
            return PickPointResult.none("no blanket on the bed")
        dist = np.where(blanket, np.hypot(x - corner[0], y - corner[1]), np.inf)
        v, u = np.unravel_index(np.argmin(dist), dist.shape)
        return PickPointResult.found(u, v, to_corner=round(float(dist[v, u]), 3))
