"""``oracle``: the simulator's own answer — the free blanket corner nearest the robot.

Simulation only.  :class:`~drivers.sim.robots.SimRobot` puts the truth in every
head observation as ``obs.info["truth"]`` (``uv`` of each free corner,
``visible``, and ``nearest``: the index of the free corner nearest the robot);
the stub driver puts its blanket corner's pixel in ``obs.info["corner_uv"]``.
The oracle returns that pixel when the corner is visible, and otherwise
``none`` with the reason ``"corner hidden"``; without truth, ``"no simulator
truth"``.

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
        if the nearest free corner is hidden, take the other free corner when it
        is visible and on the robot's half of the image's bed (default ``False``:
        the paper's label is the nearest corner, hidden or not).
    """

    name = "oracle"
    needs_depth = False
    sim_only = True

    def __init__(self, fallback: bool = False) -> None:
        super().__init__()
        if not isinstance(fallback, bool):
            raise ValueError(f"oracle: fallback must be true or false, got {fallback!r}")
        self.fallback = fallback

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
                return PickPointResult.found(float(uv[k, 0]), float(uv[k, 1]), corner=k,
                                             fallback=k != nearest)
        return PickPointResult.none("corner hidden", corner=nearest)
