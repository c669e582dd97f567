"""``oracle``: the simulator's own answer — the free blanket corner nearest the robot.

Simulation only.  :class:`~drivers.sim.robots.SimRobot` puts the truth in every
head observation as ``obs.info["truth"]`` (``uv`` of each free corner,
``visible``, and ``nearest``: the index of the free corner nearest the robot);
the stub driver puts its blanket corner's pixel in ``obs.info["corner_uv"]``.
The oracle returns that pixel when the corner is visible.  When it is hidden
(under a fold), by default it still returns the corner's pixel — the cloth
lying over the hidden corner, which is where a supervisor who knows where the
corner is would click — and says so in ``info["hidden"]``; with
``hidden: none`` it answers ``none`` with the reason ``"corner hidden"``.
Without truth: ``"no simulator truth"``.

It is the upper bound of a corner detector (the paper's labels are exactly
these corners) and the simple strategy for testing the task end to end.
"""

from __future__ import annotations

import numpy as np

from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy


class OracleStrategy(PickPointStrategy):
    """The nearest free corner's pixel, from simulator truth (registered as ``oracle``).

    Parameters
    ----------
    fallback:
        if the nearest free corner is hidden, take another free corner that is
        visible (default ``False``).
    hidden:
        what to answer when no corner qualifies: ``"pixel"`` (default): the
        nearest corner's pixel anyway, i.e. the cloth lying over the hidden
        corner (what a supervisor who knows where the corner is would click),
        with ``info["hidden"] = True``; or ``"none"``: ``none`` with reason
        ``"corner hidden"``.
    """

    name = "oracle"
    needs_depth = False
    sim_only = True

    def __init__(self, fallback: bool = False, hidden: str = "pixel") -> None:
        super().__init__()
        if not isinstance(fallback, bool):
            raise ValueError(f"oracle: fallback must be true or false, got {fallback!r}")
        if hidden not in ("none", "pixel"):
            raise ValueError(f"oracle: hidden must be 'none' or 'pixel', got {hidden!r}")
        self.fallback = fallback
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
        u, v = uv[nearest]
        if self.hidden == "pixel" and np.isfinite(u) and np.isfinite(v) and 0 <= u <= w - 1 and 0 <= v <= h - 1:
            return PickPointResult.found(float(u), float(v), corner=nearest, hidden=True)
        return PickPointResult.none("corner hidden", corner=nearest)
