"""``random``: a uniformly random pixel of the blanket on the robot's half of the bed.

The baseline every strategy must beat.  Candidates are the pixels that lie
inside the bed top's near half (:func:`bedtask.geometry.half_top_corners`
projected through the observation's camera), are *not* the uncovered sheet
(:func:`bedtask.coverage.segment_sheet`) — so they show the blanket — and have
a valid depth return.  One is drawn uniformly, from a generator seeded by the
rollout's seed (and the strategy's own ``seed`` parameter), so the same seed
gives the same picks.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..coverage import SHEET_HSV, segment_sheet
from ..geometry import half_top_corners, project
from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy
from .params import integer


class RandomStrategy(PickPointStrategy):
    """A random blanket pixel on the near half of the bed top (registered as ``random``).

    Parameters
    ----------
    seed:
        mixed with the rollout's seed (default 0); change it for another random sequence.
    margin_px:
        stay this many pixels inside the near half's outline (default 5).
    min_pixels:
        fewer blanket pixels than this on the near half -> ``none`` (default 20).
    """

    name = "random"
    PARAMS = {
        "seed": integer(0, "mixed with the rollout's seed"),
        "margin_px": integer(5, "stay this many pixels inside the near half's outline"),
        "min_pixels": integer(20, "fewer blanket pixels than this on the near half -> none"),
    }

    def __init__(self, seed: int = 0, margin_px: int = 5, min_pixels: int = 20) -> None:
        super().__init__()
        for what, value in (("seed", seed), ("margin_px", margin_px), ("min_pixels", min_pixels)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"random: {what} must be an integer >= 0, got {value!r}")
        self.seed = seed
        self.margin_px = margin_px
        self.min_pixels = max(1, min_pixels)
        self._rng = np.random.default_rng([seed])

    def reset(self, seed: int | None = None) -> None:
        """Re-seed from the rollout's ``seed`` and the ``seed`` parameter."""
        self._rng = np.random.default_rng([self.seed] if seed is None else [self.seed, int(seed)])

    def candidates(self, obs: Observation, side: Side) -> np.ndarray:
        """Boolean H×W mask of the pixels a random pick may land on."""
        h, w = obs.depth.shape
        uv, z = project(half_top_corners(self.bed, side), obs.intrinsics, obs.camera_pose)
        if not np.all(z > 0):
            raise ValueError("the near half of the bed is behind the camera")
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.round(uv * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        if self.margin_px > 0:
            k = np.ones((2 * self.margin_px + 1,) * 2, np.uint8)
            mask = cv2.erode(mask, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        blanket = ~segment_sheet(obs.rgb, SHEET_HSV)
        return (mask > 0) & blanket & (obs.depth > 0)

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        mask = self.candidates(obs, side)
        vs, us = np.nonzero(mask)
        if len(us) < self.min_pixels:
            return PickPointResult.none("no blanket pixels on this side", pixels=int(len(us)))
        k = int(self._rng.integers(len(us)))
        return PickPointResult.found(float(us[k]), float(vs[k]), candidates=int(len(us)))
