"""Helpers shared by the geometric strategies (``analytic``, ``harris``): parameter checks and the
deprojected scene.  Private to :mod:`bedtask.pickpoints`; not part of the strategy interface."""

from __future__ import annotations

import math

import numpy as np

from ..geometry import deproject_image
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
    """``value`` as an int >= ``lo`` (and in ``choices`` if given), else ``ValueError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (choices and value not in choices):
        want = f"one of {', '.join(map(str, choices))}" if choices else f"an integer >= {lo}"
        raise ValueError(f"{strategy}: {what} must be {want}, got {value!r}")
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
