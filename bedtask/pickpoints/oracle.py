"""``oracle``: the simulator's own answer — the free blanket corner nearest the robot.

Simulation only.  :class:`~bedtask_drivers.sim.robots.SimRobot` puts the truth in every
head observation as ``obs.info["truth"]`` (``uv`` of each free corner,
``visible``, and ``nearest``: the index of the free corner nearest the robot);
the stub driver puts its blanket corner's pixel in ``obs.info["corner_uv"]``.
The oracle returns that pixel when the corner is visible.  When it is hidden
(folded under), by default (``hidden: edge``) it returns the visible cloth
nearest to the corner *along the cloth* (``truth["edge_uv"]``, the simulator's
rest-shape distance): where a supervisor grasps to unfold it — grasping the
cloth lying *over* the corner only drags the top layer.  ``hidden: pixel``
returns the hidden corner's pixel anyway (the cloth lying over it); both say
so in ``info["hidden"]``.  With ``hidden: none`` it answers ``none`` with the
reason ``"corner hidden"``.
A corner out of the arm's reach (on the far half, e.g. after a pull from the
other side, or hanging off the foot), or one whose pixel the robot's depth rule
would turn into a grasp point out of reach, is replaced by the reachable blanket point nearest to it
(``reach: nearest``), as a supervisor would do.  Without truth: ``"no
simulator truth"``.

It is the upper bound of a corner detector (the paper's labels are exactly
these corners) and the simple strategy for testing the task end to end.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Workspace
from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy
from .params import check_bool, check_choice, check_number, choice, flag, number
from .scene import grasp_within_reach, nearest_reachable_blanket


class OracleStrategy(PickPointStrategy):
    """The nearest free corner's pixel, from simulator truth (registered as ``oracle``).

    Parameters
    ----------
    fallback:
        if the nearest free corner is hidden, take another free corner that is
        visible (default ``False``).
    hidden:
        what to answer when no corner qualifies: ``"edge"`` (default): the
        visible cloth nearest the hidden corner along the cloth, with
        ``info["hidden"] = info["edge"] = True`` and ``info["edge_dist"]`` (m
        along the cloth; falls back to ``"pixel"`` without that truth);
        ``"pixel"``: the nearest corner's pixel anyway, i.e. the cloth lying
        over the hidden corner, with ``info["hidden"] = True``; or ``"none"``:
        ``none`` with reason ``"corner hidden"``.
    reach:
        ``"nearest"`` (default): when the chosen corner lies out of the arm's
        reach (past the near half of the bed, as after a pull from the other
        side), grasp the blanket within reach nearest to it instead, found in
        the depth image (blanket = more than ``min_height`` above the bed top);
        ``info["out_of_reach"] = True``.  ``"ignore"``: the corner's pixel anyway
        (the driver will refuse it as unreachable).
    min_height:
        height above the bed top (m) that separates blanket from sheet for ``reach``.
    """

    name = "oracle"
    needs_depth = False
    sim_only = True
    PARAMS = {
        "fallback": flag(False, "if the nearest free corner is hidden, take another free corner that is visible"),
        "hidden": choice("edge", "what to answer when no corner qualifies", ("edge", "none", "pixel")),
        "reach": choice("nearest", "a corner out of reach: the blanket within reach nearest to it, or the corner",
                        ("nearest", "ignore")),
        "min_height": number(0.008, "height above the bed top that separates blanket from sheet, m", lo=0.0),
    }

    def __init__(self, fallback: bool = False, hidden: str = "edge", reach: str = "nearest",
                 min_height: float = 0.008) -> None:
        super().__init__()
        self.reach = check_choice("oracle", "reach", reach, ("nearest", "ignore"))
        self.min_height = check_number("oracle", "min_height", min_height, 0.0)
        self.fallback = check_bool("oracle", "fallback", fallback)
        if hidden not in ("edge", "none", "pixel"):
            raise ValueError(f"oracle: hidden must be 'edge', 'none' or 'pixel', got {hidden!r}")
        self.hidden = hidden

    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        info = obs.info or {}
        truth = info.get("truth")
        if isinstance(truth, dict):
            return self._from_truth(truth, obs, side)
        if "corner_uv" in info:  # the stub driver
            u, v = (float(c) for c in info["corner_uv"])
            h, w = obs.depth.shape
            if not (np.isfinite(u) and np.isfinite(v) and 0 <= u <= w - 1 and 0 <= v <= h - 1):
                return PickPointResult.none("corner hidden", uv=[u, v])
            return PickPointResult.found(u, v, corner=0)
        return PickPointResult.none("no simulator truth")

    def _from_truth(self, truth: dict, obs: Observation, side: Side) -> PickPointResult:
        result = self._corner(truth, obs, side)
        if self.reach == "ignore" or not result.ok or "corner" not in result.info:
            return result
        try:
            key = "edge_xyz" if result.info.get("edge") else "xyz"
            xyz = np.asarray(truth[key][result.info["corner"]], float).reshape(3)
        except (KeyError, IndexError, TypeError, ValueError):
            return result
        ws = self.workspace(side)
        if ws.contains(xyz) and grasp_within_reach(obs, result.point.u, result.point.v, ws):
            return result
        return self._nearest_reachable(obs, xyz, ws, result)

    def _nearest_reachable(self, obs: Observation, corner: np.ndarray, ws: Workspace,
                           result: PickPointResult) -> PickPointResult:
        """The blanket pixel within reach whose bed-frame point lies nearest (in plan) to ``corner``."""
        near = nearest_reachable_blanket(obs, corner, ws, self.bed, self.min_height)
        if near is None:
            return PickPointResult.none("corner out of reach and no blanket within reach",
                                        **result.info, out_of_reach=True)
        u, v, d = near
        return PickPointResult.found(u, v, **result.info, out_of_reach=True, distance_to_corner=round(d, 4))

    def _corner(self, truth: dict, obs: Observation, side: Side) -> PickPointResult:
        try:
            uv = np.asarray(truth["uv"], float).reshape(-1, 2)
            visible = [bool(x) for x in truth["visible"]]
            nearest = int(truth["nearest"])
        except (KeyError, TypeError, ValueError) as exc:
            return PickPointResult.none(f"no simulator truth (malformed: {exc})")
        if not 0 <= nearest < len(uv) or len(visible) != len(uv):
            return PickPointResult.none("no simulator truth (malformed corner index)")
        order = [nearest] + ([k for k in range(len(uv)) if k != nearest] if self.fallback else [])
        for k in order:
            if visible[k]:
                info = {"corner": k, "fallback": True} if k != nearest else {"corner": k}
                return PickPointResult.found(float(uv[k, 0]), float(uv[k, 1]), **info)
        h, w = obs.depth.shape
        if self.hidden == "edge":
            try:
                eu, ev = (float(c) for c in truth["edge_uv"][nearest])
                dist = float(truth["edge_dist"][nearest])
            except (KeyError, IndexError, TypeError, ValueError):
                eu = ev = float("nan")
            if np.isfinite(eu) and np.isfinite(ev) and 0 <= eu <= w - 1 and 0 <= ev <= h - 1:
                return PickPointResult.found(eu, ev, corner=nearest, hidden=True, edge=True, edge_dist=dist)
        u, v = uv[nearest]
        inside = np.isfinite(u) and np.isfinite(v) and 0 <= u <= w - 1 and 0 <= v <= h - 1
        if self.hidden in ("pixel", "edge") and inside:
            return PickPointResult.found(float(u), float(v), corner=nearest, hidden=True)
        return PickPointResult.none("corner hidden", corner=nearest)
