"""The driver's own path tolerance: the measured joints against the trajectory the controller was sent.

A joint_trajectory_controller aborts a goal its joints do not follow, where its path tolerances are set; many
robots ship without them, and a controller that has stopped (a silent one, a servo off) aborts nothing at all.
So while a trajectory runs, the ROS drivers compare the latest ``joint_states`` with where the goal puts each
joint now (its points interpolated at the goal's time, from its stamp, or from when it was sent for a stamp of
0).  A joint off its trajectory by more than the tolerance (``motion.follow_tolerance`` rad for a revolute
joint, ``motion.follow_tolerance_m`` m for a prismatic one) for longer than ``motion.follow_time`` is a
:class:`~bedtask.errors.DriverFault` naming it: the robot is stopped long before a silent controller's
``action_slack`` timeout, and before the next goal of the motion is sent.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping

import numpy as np

from bedtask.errors import DriverFault


def prismatic_joints(urdf_xml: str) -> frozenset[str]:
    """The names of the prismatic joints of ``urdf_xml`` (their tolerance is in metres)."""
    return frozenset(j.get("name") for j in ET.fromstring(urdf_xml).iter("joint") if j.get("type") == "prismatic")


def expected(goal, sent_at: float, now: float) -> dict[str, float]:
    """Where the FollowJointTrajectory ``goal`` puts each of its joints at ROS time ``now``: its points
    interpolated at the time since its start (its stamp, or ``sent_at`` for a stamp of 0), the first point before
    the start, the last after the end."""
    traj = goal.trajectory
    if not traj.points:
        return {}
    stamp = traj.header.stamp.to_sec()
    t = now - (stamp if stamp > 0 else sent_at)
    times = np.array([p.time_from_start.to_sec() for p in traj.points])
    pos = np.array([p.positions for p in traj.points], float)
    return {name: float(np.interp(t, times, pos[:, k])) for k, name in enumerate(traj.joint_names)}


class Following:
    """Watches the trajectories of one motion; :meth:`check` raises when a joint has been off for too long."""

    def __init__(self, tolerance: float, tolerance_m: float, hold: float, prismatic: frozenset[str]) -> None:
        self.tolerance, self.tolerance_m, self.hold, self.prismatic = tolerance, tolerance_m, hold, prismatic
        self._off_since: dict[str, float] = {}

    def check(self, goals: list[tuple[str, object, float]], measured: Mapping[str, float], now: float) -> None:
        """``goals``: ``(action name, goal, ROS time it was sent)`` of the running trajectories; ``measured``: the
        latest joint positions (joints not in it, such as a base's virtual ones, are not checked)."""
        if self.tolerance <= 0:
            return
        for name, goal, sent_at in goals:
            for joint, want in expected(goal, sent_at, now).items():
                if joint not in measured:
                    continue
                tol = self.tolerance_m if joint in self.prismatic else self.tolerance
                off = abs(measured[joint] - want)
                if off <= tol:
                    self._off_since.pop(joint, None)
                    continue
                since = self._off_since.setdefault(joint, now)
                if now - since >= self.hold:
                    unit = "m" if joint in self.prismatic else "rad"
                    raise DriverFault(f"{name}: {joint} is not following its trajectory: {off:.3f} {unit} off it "
                                      f"for {now - since:.1f} s (tolerance {tol:g} {unit})")
