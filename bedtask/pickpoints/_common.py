"""Helpers shared by the strategies: parameter checks, the deprojected scene, and what lies within the
arm's reach (``oracle`` and ``learned``).  Private to :mod:`bedtask.pickpoints`; not part of the strategy
interface."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import InvalidTarget
from ..geometry import Workspace, deproject_image, grasp_point_from_depth
from ..types import BedGeometry, Observation, Side


def check_number(strategy: str, what: str, value, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), else ``ValueError`` naming it."""
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        bracket = "(" if lo_open or lo is None else "["
        raise ValueError(f"{strategy}: {what} must be a number in {bracket}{lo_s}, {hi_s}], got {value!r}")
    return float(value)


def check_int(strategy: str, what: str, value, lo: int = 0, choices: tuple[int, ...] | None = None) -> int:
    """``value`` as an int >= ``lo`` (and in ``choices`` if given), else ``ValueError`` naming it (prefixed with
    ``strategy``, unless that is empty: a caller that names the owner itself, as ``make_checker`` does)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (choices and value not in choices):
        want = f"one of {', '.join(map(str, choices))}" if choices else f"an integer >= {lo}"
        raise ValueError(f"{strategy + ': ' if strategy else ''}{what} must be {want}, got {value!r}")
    return value


def check_bool(strategy: str, what: str, value) -> bool:
    """``value`` if it is a bool, else ``ValueError`` naming it."""
    if not isinstance(value, bool):
        raise ValueError(f"{strategy}: {what} must be true or false, got {value!r}")
    return value


def check_choice(strategy: str, what: str, value, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``, else ``ValueError`` listing them."""
    if value not in choices:
        raise ValueError(f"{strategy}: {what} must be one of {', '.join(choices)}, got {value!r}")
    return value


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
