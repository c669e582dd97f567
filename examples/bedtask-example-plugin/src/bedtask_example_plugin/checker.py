"""``blanket-depth``: the near half is covered when enough of it, seen in depth, has blanket on it."""

from __future__ import annotations

import numpy as np

from bedtask.checkers import CoverageChecker, threshold_param
from bedtask.geometry import deproject_image
from bedtask.nodespec import Param, at_least


class BlanketDepthChecker(CoverageChecker):
    """The fraction of the near half of the bed top that the head camera sees with blanket on it: depth points
    over that half standing more than ``min_height`` m above the bed top, among all its points seen."""

    name = "blanket-depth"
    PARAMS = {
        "threshold": threshold_param(0.9, "the near half's blanket fraction that passes"),
        "min_height": Param("float", 0.005, "blanket stands more than this above the bed top, m",
                            check=at_least(0.0)),
    }

    def __init__(self, threshold: float = 0.9, min_height: float = 0.005) -> None:
        super().__init__(threshold)
        self.min_height = float(min_height)

    def measure(self, obs, side, bed):
        pts = deproject_image(obs.depth, obs.intrinsics, obs.camera_pose)
        x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
        with np.errstate(invalid="ignore"):
            near = bed.contains_xy(x, y) & (side.sign * y > 0) & (z > bed.height - 0.05)
        if not near.any():
            raise ValueError("the near half of the bed is not in view")
        return float(np.count_nonzero(near & (z > bed.height + self.min_height)) / np.count_nonzero(near))
