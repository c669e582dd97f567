"""Helpers shared by the strategies: parameter checks and declarations, the deprojected scene, and what lies
within the arm's reach (``oracle`` and ``learned``).  Private to :mod:`bedtask.pickpoints`; not part of the
strategy interface.

A strategy declares its parameters in ``PARAMS`` with :func:`number`, :func:`integer`, :func:`flag` and
:func:`choice` (:class:`~bedtask.nodespec.Param` specs), so that ``bedtask validate`` checks a task file's
values, each at its line, without building the strategy; its constructor checks them with the
``check_*`` functions, which share the rules (:func:`number_problem`, :func:`int_problem`) and so the
messages.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import replace

import numpy as np

from ..errors import InvalidTarget
from ..geometry import Workspace, deproject_image, grasp_point_from_depth
from ..nodespec import Param, described
from ..types import BedGeometry, Observation, Side

_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60


def number_problem(value, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> str | None:
    """Why ``value`` is not a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), or ``None``."""
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    try:
        ok = ok and math.isfinite(value)
    except OverflowError:  # an integer past the float range
        ok = False
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if ok:
        return None
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    bracket = "(" if lo_open or lo is None else "["
    return f"must be a number in {bracket}{lo_s}, {hi_s}], got {_REPR.repr(value)}"


def int_problem(value, lo: int = 0, choices: tuple[int, ...] | None = None, hi: int | None = None) -> str | None:
    """Why ``value`` is not an int in ``[lo, hi]`` (and in ``choices`` if given), or ``None``."""
    if (isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi)
            or (choices and value not in choices)):
        want = (f"one of {', '.join(map(str, choices))}" if choices else f"an integer >= {lo}"
                + (f" and <= {hi}" if hi is not None else ""))
        return f"must be {want}, got {_REPR.repr(value)}"
    return None


def check_number(strategy: str, what: str, value, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), else ``ValueError`` naming it."""
    problem = number_problem(value, lo, hi, lo_open)
    if problem:
        raise ValueError(f"{strategy}: {what} {problem}")
    return float(value)


def check_int(strategy: str, what: str, value, lo: int = 0, choices: tuple[int, ...] | None = None) -> int:
    """``value`` as an int >= ``lo`` (and in ``choices`` if given), else ``ValueError`` naming it (prefixed with
    ``strategy``, unless that is empty: a caller that names the owner itself, as ``make_checker`` does)."""
    problem = int_problem(value, lo, choices)
    if problem:
        raise ValueError(f"{strategy + ': ' if strategy else ''}{what} {problem}")
    return value


# -- declarations (PARAMS), checked by `bedtask validate` with the same rules --------------------------------
def number(default, doc: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           nullable: bool = False) -> Param:
    """A number parameter in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), the rule of :func:`check_number`."""
    return Param("float", default, doc, check=described(lambda v: number_problem(v, lo, hi, lo_open),
                                                        _range_words(lo, hi, lo_open)), nullable=nullable)


def integer(default, doc: str, lo: int = 0, choices: tuple[int, ...] | None = None, hi: int | None = None) -> Param:
    """An integer parameter ``>= lo`` (``<= hi``, in ``choices``), the rule of :func:`check_int`."""
    return Param("int", default, doc, check=described(lambda v: int_problem(v, lo, choices, hi), _range_words(lo, hi)),
                 accepts=f"one of {', '.join(map(str, choices))}" if choices else "")


def _range_words(lo: float | None, hi: float | None, lo_open: bool = False) -> str:
    """``">= 0"``, ``"in (0, 1]"``, ``"<= 5"`` or ``""``: the range :func:`number_problem` checks, in words."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    return f"<= {hi:g}" if hi is not None else ""


def flag(default: bool | None, doc: str, nullable: bool = False) -> Param:
    """A true/false parameter, the rule of :func:`check_bool`."""
    return Param("bool", default, doc, nullable=nullable)


def choice(default: str, doc: str, choices: tuple[str, ...]) -> Param:
    """One of ``choices``, the rule of :func:`check_choice`."""
    return Param("str", default, doc, choices=choices)


def text(default: str | None, doc: str, nullable: bool = False, non_empty: bool = False, check=None) -> Param:
    """A string parameter (``non_empty``: not ``""``; ``check``: as :class:`~bedtask.nodespec.Param`'s)."""
    return Param("str", default, doc, nullable=nullable, check=_non_empty if non_empty else check)


def _non_empty(value: str) -> str | None:
    return None if value else "must not be empty"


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
