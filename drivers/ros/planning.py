"""Collision-free free-space moves of the ROS drivers: the move from where the arm is (tucked, or lifted after a
pull) to a posture planned by inverse kinematics (the pre-grasp, the tucked posture).

:class:`FreeSpacePlanner` does what robot labs do before they reach over a bed:

1. the straight joint-space path, if the collision check (:class:`~bedtask_drivers.ros.collision.CollisionChecker`)
   finds it free;
2. else through each of a short list of via postures, in order (the robot's own untuck: torso up, arm raised
   above the bed before reaching over): start, start with the via's joints, goal with the via's joints, goal;
3. else a sampling planner from a kept library: OMPL's RRTConnect (``pip install ompl``) in the joints' space
   within the URDF's limits, the collision check as its state validity checker (states along each edge dense
   enough that no shape moves more than the checker's ``step`` between two, by the checker's lever bound),
   a fixed seed (the same problems in the same order, in a fresh process, give the same plans), a time limit,
   then OMPL's path simplification; with a clearance (``margin``, then twice it) where one can be kept, as
   the timed path may stray from the straight segments, then without.

Every segment of the result has been found free by the same check, and each candidate is accepted only when
the driver's test (``accept``: the waypoints timed with ruckig, :mod:`bedtask_drivers.ros.motion`, as they will be sent)
passes too; the driver checks the timed path once more before anything is sent.  Where no free path is found,
:class:`~bedtask.errors.UnsafeMotion`, naming the straight path's contact.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from bedtask.errors import UnsafeMotion

from .collision import CollisionChecker

try:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou
except ImportError:  # pragma: no cover - the extra 'ros' without ompl: straight paths and via postures only
    ob = og = ou = None

#: OMPL's random seed, set once per process (its Python bindings reach no per-planner seed)
SEED = 1
_seeded = False


def _seed() -> None:
    global _seeded
    if not _seeded:
        ou.setLogLevel(ou.LOG_ERROR)
        ou.RNG.setSeed(SEED)
        _seeded = True


class FreeSpacePlanner:
    """Plans free-space moves of ``checker``'s robot.

    Parameters
    ----------
    checker:
        the collision check (its :meth:`~CollisionChecker.prepare` is called by :meth:`route`).
    limits:
        ``{joint: (lower, upper)}`` position limits (the URDF's; ``+-inf`` for a continuous joint).
    vias:
        partial postures (joint dicts) to try, in order, when the straight path is not free.
    time_limit:
        seconds the sampling planner may search (and as much again to simplify).
    margin:
        the clearance (m) the sampling planner keeps from the bed and between links where it can (its
        simplified paths run close to obstacles, and the timed path between waypoints strays a little from
        the straight segments); without it where no path keeps it.
    """

    def __init__(self, checker: CollisionChecker, limits: Mapping[str, tuple[float, float]],
                 vias: Sequence[Mapping[str, float]] = (), time_limit: float = 2.0, margin: float = 0.03) -> None:
        self.checker, self.limits, self.vias, self.time_limit = checker, dict(limits), list(vias), time_limit
        self.margin = margin
        #: how the last route was found: "straight", "via N", "RRTConnect" (for logs and tests)
        self.last = ""

    def free(self, rows) -> bool:
        """Whether the joint path ``rows`` (after :meth:`CollisionChecker.prepare`) is free."""
        return self.checker.first_contact(self.checker.samples(rows)[0]) is None

    def route(self, joints: Sequence[str], start, goal, T_root_bed: np.ndarray, phase: str,
              fixed: Mapping[str, float] | None = None, touch: Sequence[Sequence[float]] = (),
              accept: Callable[[list[np.ndarray]], bool] | None = None) -> list[np.ndarray]:
        """Waypoints (rows in the order of ``joints``, ``start`` first, ``goal`` last) of a free path; the other
        joints at ``fixed``, the bed at ``T_root_bed``, the fingers allowed into the blanket near ``touch``;
        ``accept``: a last test of a free candidate (the driver's check of it timed as it will be sent)."""
        a, b = np.asarray(start, float), np.asarray(goal, float)
        self.checker.prepare(joints, T_root_bed, fixed, touch)
        for how, rows in self._candidates(joints, a, b):
            self.checker.prepare(joints, T_root_bed, fixed, touch)  # ``accept`` may have checked another path
            if rows is not None and (accept is None or accept(rows)):
                self.last = how
                return rows
        # the straight path's contact, in the check's own words
        self.checker.check(joints, [a, b], T_root_bed, phase, fixed, touch)
        raise UnsafeMotion(f"{phase}: no collision-free path found, and the timed straight path is not free either")

    def _candidates(self, joints: Sequence[str], a: np.ndarray, b: np.ndarray):
        """``(how, rows or None)``: the straight path, the via postures, RRTConnect with a clearance (the margin,
        twice it) and without, each as found free by the check (``None``: not found)."""
        yield "straight", [a, b] if self.free([a, b]) else None
        for n, via in enumerate(self.vias, start=1):
            rows = [a, self._with(joints, a, via), self._with(joints, b, via), b]
            rows = [r for i, r in enumerate(rows) if i == 0 or not np.allclose(r, rows[i - 1])]
            yield f"via {n}", rows if all(self.free(rows[i:i + 2]) for i in range(len(rows) - 1)) else None
        for margin in (self.margin, 2 * self.margin, 0.0) if og is not None else ():
            self.checker.set_margin(margin)
            try:
                rows = self._sample(joints, a, b)
            finally:
                self.checker.set_margin(0.0)
            yield "RRTConnect", rows

    def _with(self, joints: Sequence[str], row: np.ndarray, via: Mapping[str, float]) -> np.ndarray:
        out = row.copy()
        for i, j in enumerate(joints):
            if j in via:
                out[i] = via[j]
        return out

    def _bounds(self, joints: Sequence[str], a: np.ndarray, b: np.ndarray) -> list[tuple[float, float]]:
        out = []
        for i, j in enumerate(joints):
            lo, hi = self.limits.get(j, (-math.inf, math.inf))
            if not (math.isfinite(lo) and math.isfinite(hi)):  # continuous (or the base): a turn either way
                lo, hi = min(a[i], b[i]) - math.pi, max(a[i], b[i]) + math.pi
            out.append((min(lo, a[i], b[i]), max(hi, a[i], b[i])))
        return out

    def _sample(self, joints: Sequence[str], a: np.ndarray, b: np.ndarray) -> list[np.ndarray] | None:
        """RRTConnect and simplification (OMPL) from ``a`` to ``b``; ``None`` when no exact solution is found."""
        n = len(joints)
        if self.checker.first_contact([a]) is not None or self.checker.first_contact([b]) is not None:
            return None  # the start or the goal itself not free (at this margin): nothing to search
        _seed()
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i, (lo, hi) in enumerate(self._bounds(joints, a, b)):
            bounds.setLow(i, lo)
            bounds.setHigh(i, hi)
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: self.checker.first_contact([[s[i] for i in range(n)]]) is None)
        si = ss.getSpaceInformation()
        # edge states dense enough that no shape moves more than the check's step between two (the lever bound
        # over a joint-space distance d is at most d times the levers' norm)
        lever = float(np.linalg.norm(self.checker._col_lever)) or 1.0
        si.setStateValidityCheckingResolution(min(0.05, self.checker.step / lever / space.getMaximumExtent()))
        start, goal = space.allocState(), space.allocState()
        for i in range(n):
            start[i], goal[i] = float(a[i]), float(b[i])
        ss.setStartAndGoalStates(start, goal)
        ss.setPlanner(og.RRTConnect(si))
        solved = ss.solve(self.time_limit)
        if not (solved and ss.haveExactSolutionPath()):
            ss.clear()
            return None
        ss.simplifySolution(self.time_limit)
        path = ss.getSolutionPath()
        rows = [np.array([path.getState(k)[i] for i in range(n)]) for k in range(path.getStateCount())]
        ss.clear()
        rows[0], rows[-1] = a, b
        return rows


#: via postures per robot, tried in order where the straight free-space path is not free: the Fetch's own untuck
#: (fetch_teleop tuck_arm.py raises the torso before it moves the arm), then the torso up with the upper arm
#: raised over the bed's top (shoulder_lift negative lifts the elbow); the HSR's lift raised
VIAS = {
    "fetch": ({"torso_lift_joint": 0.38}, {"torso_lift_joint": 0.38, "shoulder_lift_joint": -1.0}),
    "hsr": ({"arm_lift_joint": 0.5}, {"head_tilt_joint": 0.4}),
}
