"""Where a grasp is pulled to: past the uncovered bed corner of the robot's side nearest the grasp.

:class:`PullTarget` is the rule :class:`~bedtask.behaviours.GraspPull` pulls by, and the one the ``lookahead``
strategy trials its candidates' pulls with.  The two bed-top corners on the robot's side are (head, foot); a
corner is *uncovered* when the sheet (:func:`~bedtask.coverage.segment_sheet`) fills more than
``uncovered_fraction`` of a ``window_px`` window around the image of a point ``inset`` m inside the bed from
it.  The uncovered corner nearest the grasp point wins, else the ``default_corner``; the target lies
``beyond`` m past that corner (outwards along the bed's length and width) and ``above`` m over the bed top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coverage import SHEET_HSV, segment_sheet
from .geometry import BedGeometry, project
from .types import Observation, Side

#: the bed-top corners of a side, in the order :meth:`BedGeometry.side_corners` gives them
CORNERS = ("head", "foot")


@dataclass(frozen=True)
class PullTarget:
    """The pull-target rule and its parameters (the defaults are :class:`~bedtask.behaviours.GraspPull`'s)."""

    beyond: float = 0.03
    above: float = 0.01
    inset: float = 0.05
    window_px: int = 6
    uncovered_fraction: float = 0.5
    default_corner: str = "foot"

    def corner_uncovered(self, obs: Observation, side: Side, bed: BedGeometry) -> dict[str, float | None]:
        """Per corner (head, foot) on ``side``: the sheet fraction seen just inside it, or ``None`` if not in
        view."""
        out: dict[str, float | None] = {}
        h, w = obs.rgb.shape[:2]
        for name, corner in zip(CORNERS, bed.side_corners(side), strict=True):
            probe = corner - np.array([np.sign(corner[0]) * self.inset, side.sign * self.inset, 0.0])
            (u, v), z = project(probe, obs.intrinsics, obs.camera_pose)
            if not (z > 0 and np.isfinite(u) and np.isfinite(v)):
                out[name] = None
                continue
            iu, iv, r = int(round(u)), int(round(v)), self.window_px
            pad = r + 4
            x0, y0, x1, y1 = max(0, iu - pad), max(0, iv - pad), min(w, iu + pad + 1), min(h, iv + pad + 1)
            if not (0 <= iu < w and 0 <= iv < h) or x1 - x0 < 3 or y1 - y0 < 3:
                out[name] = None
                continue
            sheet = segment_sheet(np.ascontiguousarray(obs.rgb[y0:y1, x0:x1]), SHEET_HSV)
            win = sheet[max(0, iv - r) - y0: iv + r + 1 - y0, max(0, iu - r) - x0: iu + r + 1 - x0]
            out[name] = float(win.mean()) if win.size else None
        return out

    def choose(self, obs: Observation, side: Side, grasp: np.ndarray,
               bed: BedGeometry) -> tuple[np.ndarray, str, dict[str, float | None]]:
        """``(target, corner name, sheet fraction per corner)`` for a grasp at ``grasp`` from ``side``."""
        corners = dict(zip(CORNERS, bed.side_corners(side), strict=True))
        fractions = self.corner_uncovered(obs, side, bed)
        uncovered = [c for c in CORNERS if fractions[c] is not None and fractions[c] > self.uncovered_fraction]
        if uncovered:
            name = min(uncovered, key=lambda c: float(np.linalg.norm(corners[c][:2] - grasp[:2])))
        else:
            name = self.default_corner
        c = corners[name]
        return c + np.array([np.sign(c[0]) * self.beyond, side.sign * self.beyond, self.above]), name, fractions
