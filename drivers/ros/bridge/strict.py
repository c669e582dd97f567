"""What the simulated controllers refuse and what they report: goal checks and contact with the bed (no ROS here).

``check_trajectory`` is the check a FollowJointTrajectory goal passes before
:class:`~bedtask_drivers.ros.bridge.node.SimBridge`
runs it, in this order, with the ``control_msgs/FollowJointTrajectoryResult`` codes:

- real-controller behaviour (ROS 1 ``joint_trajectory_controller``, ``goalCB`` / ``updateTrajectoryCommand``): joint
  names that are not a permutation of the controller's own joints are ``INVALID_JOINTS`` (-2); points whose
  positions (or non-empty velocities) do not have one entry per joint, or whose ``time_from_start`` does not
  increase, are ``INVALID_GOAL`` (-1).  (An empty trajectory is "stop": the bridge holds, as the controller does.)
- bridge strictness, where a real robot would silently do something else:

  - a start (``header.stamp``; 0 is "now") more than ``late_tolerance`` in the past is ``OLD_HEADER_TIMESTAMP``
    (-3): the real controller drops the points already due and hurries to the next one (and rejects a goal whose
    points are all past, with INVALID_GOAL in ROS 1);
  - a point past the URDF's position limits, a declared velocity past the URDF's velocity limit, or a speed
    implied by consecutive points (the first from the joint's position when the goal arrives, over the time to
    its first point from the start) past it, is ``INVALID_GOAL`` (-1).  The real ROS 1 controller does not check
    limits at all: joint_limits_interface or the servo saturates the command and the motion differs from the
    plan.  Slack: ``VELOCITY_TOLERANCE`` (relative) on speeds, ``POSITION_SLACK`` (rad or m) on positions and on
    each segment's travel.

  Joints without URDF limits go unchecked: continuous joints' positions, and the HSR omni base's virtual joints
  ``odom_x``/``odom_y``/``odom_t``.  The HSR's omni base controller (hsrb_base_controllers) limits its wheels'
  and steering axis's speeds (8.5 rad/s and 1.8 rad/s by default) and scales a faster command down; it states no
  limits on the virtual joints, so neither does the bridge.

``BedContact`` is the bridge's own coarse model of the robot against the bed (not the drivers' collision model):
spheres at link frames from the bridge's forward kinematics (:mod:`bedtask_drivers.ros.bridge.fk`) and the base as an
upright cylinder, against the mattress box (``[-length/2, length/2] x [-width/2, width/2] x [0, height]`` in the
bed frame).  A probe is in contact when it reaches more than ``tolerance`` into the box: the blanket's thickness
in the simulated world (twice the cloth's collision radius), so that fingers pinching the blanket down through its
own layer at a grasp are not contact with the bed, and fingers (or a wrist, or the base) pressing into the
mattress past it are.  Self-contact is not modelled.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .fk import JointLimit

#: FollowJointTrajectoryResult error codes (ROS 1 control_msgs)
INVALID_GOAL, INVALID_JOINTS, OLD_HEADER_TIMESTAMP = -1, -2, -3
PATH_TOLERANCE_VIOLATED, GOAL_TOLERANCE_VIOLATED = -4, -5
#: relative slack on a velocity limit (clock rounding, a time parameterisation at the limit)
VELOCITY_TOLERANCE = 0.02
#: slack on a position limit and on a segment's travel (rad or m): float rounding, a joint state a step old
POSITION_SLACK = 2e-3


def check_trajectory(names: Sequence[str], own: Sequence[str], times: Sequence[float],
                     positions: Sequence[Sequence[float]], velocities: Sequence[Sequence[float]],
                     begin: Mapping[str, float], start: float, now: float, limits: Mapping[str, JointLimit],
                     late_tolerance: float) -> tuple[int, str] | None:
    """``(error_code, error_string)`` for a goal the controller on joints ``own`` must refuse, or ``None``.

    ``begin``: the joints' positions when the goal arrives; ``start``: the trajectory's start (the stamp, or
    ``now`` for stamp 0); ``now``: the controller's clock.  See the module docstring for what is checked."""
    names = list(names)
    if sorted(names) != sorted(own):
        return INVALID_JOINTS, f"joints {names} are not this controller's {list(own)}"
    n = len(names)
    if not len(positions):
        return None  # an empty trajectory: "stop", which the caller does
    for i, p in enumerate(positions):
        if len(p) != n:
            return INVALID_GOAL, f"point {i} has {len(p)} positions for {n} joints"
        if velocities[i] and len(velocities[i]) != n:
            return INVALID_GOAL, f"point {i} has {len(velocities[i])} velocities for {n} joints"
    t = np.asarray(times, float)
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        return INVALID_GOAL, f"time_from_start does not increase: {[round(float(x), 4) for x in t]}"
    late = now - start
    if late > late_tolerance:
        due = int(np.sum(t <= late + 1e-9))
        return OLD_HEADER_TIMESTAMP, (f"the trajectory starts {late:.3f} s in the past ({due} of its {len(t)} "
                                      "point(s) already due): a joint_trajectory_controller would skip what is due "
                                      "and hurry to the next point")
    q = np.asarray(positions, float)
    for k, name in enumerate(names):
        lim = limits.get(name)
        if lim is None:
            continue
        if lim.lower is not None and lim.upper is not None:
            for i, x in enumerate(q[:, k]):
                if x < lim.lower - POSITION_SLACK or x > lim.upper + POSITION_SLACK:
                    bound = "lower" if x < lim.lower else "upper"
                    return INVALID_GOAL, (f"{name} at point {i}: {x:.4f} past its {bound} position limit "
                                          f"{getattr(lim, bound):g} (URDF [{lim.lower:g}, {lim.upper:g}])")
        if not lim.velocity:
            continue
        vmax = lim.velocity * (1 + VELOCITY_TOLERANCE)
        for i, v in enumerate(velocities):
            if v and abs(v[k]) > vmax:
                return INVALID_GOAL, (f"{name} at point {i}: declared velocity {v[k]:.4f} past its velocity limit "
                                      f"{lim.velocity:g} (URDF)")
        # the speed the points imply: from where the joint is, from the start (or from now, if it started), to
        # the first point, then from point to point
        prev_q, prev_t = float(begin.get(name, q[0, k])), max(start, now)
        for i in range(len(t)):
            x, ti = float(q[i, k]), start + float(t[i])
            travel, dt = abs(x - prev_q), ti - prev_t
            if travel > vmax * max(dt, 0.0) + POSITION_SLACK:
                speed = travel / dt if dt > 1e-9 else math.inf
                where = "from the current position to point 0" if i == 0 else f"from point {i - 1} to point {i}"
                return INVALID_GOAL, (f"{name} {where}: {prev_q:.4f} -> {x:.4f} in {max(dt, 0.0):.3f} s is "
                                      f"{speed:.3f}/s, past its velocity limit {lim.velocity:g} (URDF)")
            prev_q, prev_t = x, ti
    return None


@dataclass(frozen=True)
class Probe:
    """A sphere of ``radius`` at the origin of link ``frame``."""

    frame: str
    radius: float


#: the robots' probes: fingertips (points; the Fetch's gripper_link lies between its fingers), hand, wrist and
#: forearm links; the base as an upright cylinder
#: (radius, height): the HSR-B's body is 43 cm across, the Fetch's base 56 cm
PROBES = {
    "hsr": (Probe("hand_l_finger_tip_frame", 0.0), Probe("hand_r_finger_tip_frame", 0.0),
            Probe("hand_palm_link", 0.03), Probe("wrist_roll_link", 0.04), Probe("wrist_flex_link", 0.04),
            Probe("arm_roll_link", 0.05), Probe("arm_flex_link", 0.05)),
    "fetch": (Probe("l_gripper_finger_link", 0.0), Probe("r_gripper_finger_link", 0.0), Probe("gripper_link", 0.0),
              Probe("wrist_roll_link", 0.04), Probe("wrist_flex_link", 0.05), Probe("forearm_roll_link", 0.05),
              Probe("elbow_flex_link", 0.05), Probe("upperarm_roll_link", 0.05)),
}
BASE = {"hsr": (0.215, 0.35), "fetch": (0.28, 0.38)}


class BedContact:
    """The robot's probes against the mattress box (module docstring).  ``contacts(model, q, T_bed_base)`` lists,
    one line each, the probes in contact: ``"<link> with the bed: <depth> m into it at (x, y, z) in the bed
    frame"``."""

    def __init__(self, robot: str, length: float, width: float, height: float, tolerance: float) -> None:
        self.probes = PROBES[robot]
        self.base_radius, self.base_height = BASE[robot]
        self.half = np.array([length / 2, width / 2])
        self.height = float(height)
        self.tolerance = float(tolerance)
        #: per probe, the most it reached into the box (negative: its least clearance) since the last ``clear()``
        self.deepest: dict[str, float] = {}

    def closest(self) -> str:
        """The closest approach of each probe since the last ``clear()``, one line (m into the box; negative: the
        clearance)."""
        return ", ".join(f"{k} {v:+.3f}" for k, v in sorted(self.deepest.items(), key=lambda kv: -kv[1]))

    def _depth(self, p: np.ndarray, radius: float) -> float:
        """How far a sphere at ``p`` (bed frame) reaches into the box (negative: its clearance)."""
        outside = np.maximum(np.abs(p[:2]) - self.half, 0.0)
        above = max(p[2] - self.height, 0.0)
        dist = math.sqrt(float(outside @ outside) + above * above)
        if dist > 0:
            return radius - dist
        return radius + min(float(np.min(self.half - np.abs(p[:2]))), self.height - p[2], p[2])

    def contacts(self, model, q: Mapping[str, float], T_bed_base: np.ndarray) -> list[str]:
        found = []
        for probe in self.probes:
            p = (T_bed_base @ model.frame_pose(q, probe.frame))[:3, 3]
            d = self._depth(p, probe.radius)
            self.deepest[probe.frame] = max(self.deepest.get(probe.frame, -math.inf), d)
            if d > self.tolerance:
                found.append(f"{probe.frame} with the bed: {d:.3f} m into it at ({p[0]:.3f}, {p[1]:.3f}, "
                             f"{p[2]:.3f}) in the bed frame")
        c = T_bed_base[:3, 3]
        outside = np.maximum(np.abs(c[:2]) - self.half, 0.0)
        d = self.base_radius - float(np.linalg.norm(outside)) if np.any(outside > 0) else \
            self.base_radius + float(np.min(self.half - np.abs(c[:2])))
        self.deepest["base"] = max(self.deepest.get("base", -math.inf), d)
        if d > self.tolerance:
            found.append(f"the base with the bed: {d:.3f} m into it at ({c[0]:.3f}, {c[1]:.3f}) in the bed frame")
        return found
