"""The scene a strategy sees: the depth image deprojected into the bed frame, what lies over the bed and on
the robot's half, and what lies within the arm's reach (shared by ``analytic``, ``harris``, ``oracle`` and
``learned``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import InvalidTarget
from ..geometry import Workspace, deproject_image, grasp_point_from_depth
from ..types import BedGeometry, Observation, Side


def scene_points(obs: Observation) -> np.ndarray:
    """Every pixel of ``obs.depth`` as a bed-frame point (H, W, 3), NaN where there is no return."""
    return deproject_image(obs.depth, obs.intrinsics, obs.camera_pose)


def over_bed(points: np.ndarray, bed: BedGeometry, margin: float) -> np.ndarray:
    """H×W bool: the points whose ``(x, y)`` lies over the bed top grown by ``margin`` (shrunk if negative)."""
    x, y = points[..., 0], points[..., 1]
    with np.errstate(invalid="ignore"):
        return np.isfinite(x) & bed.contains_xy(x, y, margin)


def on_half(points: np.ndarray, side: Side, reach_beyond_centre: float) -> np.ndarray:
    """H×W bool: the points on ``side``'s half of the bed, up to ``reach_beyond_centre`` m past the centre line
    (the rule of :class:`bedtask.geometry.Workspace`)."""
    y = points[..., 1]
    with np.errstate(invalid="ignore"):
        return np.isfinite(y) & (side.sign * y >= -reach_beyond_centre)


def grasp_within_reach(obs: Observation, u: float, v: float, ws: Workspace) -> bool:
    """Whether the grasp point the robot will make of pixel ``(u, v)`` (the depth rule of
    :func:`~bedtask.geometry.grasp_point_from_depth`) is inside ``ws``: a point on the blanket within reach
    can have a pixel that sees what lies behind it.  A pixel with no valid depth around it counts as within
    reach: that is left to the grasp-pull, which refuses it with that reason."""
    try:
        return ws.contains(grasp_point_from_depth(obs, u, v))
    except InvalidTarget:
        return True


def nearest_reachable_blanket(obs: Observation, point: np.ndarray, ws: Workspace, bed: BedGeometry,
                              min_height: float) -> tuple[float, float, float] | None:
    """``(u, v, d)``: the blanket pixel within reach of ``ws`` whose bed-frame point lies nearest in plan to
    ``point`` (``d``, m), or ``None`` if no blanket is within reach.  Blanket is what stands more than
    ``min_height`` above the bed top, over the bed.  The reach is shrunk by a few centimetres, since the grasp
    point is the mean depth of a window around the pixel."""
    pts = scene_points(obs)
    inner = replace(ws, margin=ws.margin - 0.03, reach_beyond_centre=ws.reach_beyond_centre - 0.04)
    lo, hi = inner.bounds()
    with np.errstate(invalid="ignore"):
        ok = np.all((pts >= lo) & (pts <= hi), axis=-1) & (pts[..., 2] > bed.height + min_height)
        ok &= over_bed(pts, bed, 0.0)
    if not np.any(ok):
        return None
    vs, us = np.nonzero(ok)
    d = np.linalg.norm(pts[vs, us, :2] - np.asarray(point, float)[:2], axis=1)
    i = int(np.argmin(d))
    return float(us[i]), float(vs[i]), float(d[i])
