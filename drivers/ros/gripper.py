"""The gripper of the ``hsr`` and ``fetch`` drivers: opening (at once, or scheduled for a motion's end), closing
on the cloth, whether it holds, the wrist's force, and the release that is safe at any time.

:class:`Gripper` is a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`.  The HSR's hand opens
through a trajectory controller, which takes a start time; the Fetch's through ``GripperCommand``, which does not.
"""

from __future__ import annotations

import math

import numpy as np


class Gripper:
    """The robot's gripper (a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`)."""

    def _schedule_open(self, at: float) -> None:
        """Send the hand's opening now, to start at ROS time ``at`` (a gripper with a trajectory controller);
        a gripper without one is opened when the motion ends."""
        self._scheduled_open = None
        self._open_due = None
        if self.grip_open is None:
            self._open_due = at - self.motion.open_lead
            return
        self._scheduled_open = self._send(*self._open_goal(at))

    def _force(self) -> float:
        if self.wrench is None:
            return 0.0
        msg = self.wrench.latest()
        if msg is None:
            return 0.0
        f = msg.wrench.force
        return math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z)

    def _holding(self) -> bool:
        """Whether the fingers hold something: their joint positions stay above ``finger_empty_below``."""
        q = self._joints(fresh=False)
        return sum(q.get(j, 0.0) for j in self.iface.finger_joints) > self.iface.finger_empty_below

    def _tool_in_bed(self) -> np.ndarray:
        """Where the tool point is, from the latest joint_states and tf (no wait: the hand is about to open)."""
        q = self._joints(fresh=False)
        T_map_base = self._T_map_base() if self._dry is not None else self.t.transform(
            self.iface.map_frame, self.iface.base_frame, None, self.iface.timeouts.sensor)
        T_bed_base = np.linalg.inv(self.T_map_bed) @ T_map_base
        return (T_bed_base @ np.append(self.kin.fk(q)[:3, 3], 1.0))[:3]

    def _open_goal(self, at: float | None = None):
        """``(client, goal, action name)`` that opens the hand: the HSR's hand trajectory starting at ROS time
        ``at`` (default: stamp 0, now), or the Fetch's GripperCommand (which takes no start time)."""
        if self.grip_open is not None:
            joints = list(self.iface.finger_joints)
            here = self._joints(fresh=False)  # the hand as last heard: it does not move before it opens
            path = self._timed_path(joints, [[here.get(j, self.iface.finger_closed) for j in joints],
                                             [self.iface.finger_open] * len(joints)], [0.5])
            self._open_duration = path.duration
            goal = self._trajectory_goal(joints, path.positions, path.times, at, path.velocities)
            return self.grip_open, goal, self.iface.gripper_trajectory_action
        goal = self._msgs.GripperCommandGoal()
        goal.command.position = 2 * float(self.iface.finger_open)
        goal.command.max_effort = self.grasp_effort
        return self.grip, goal, self.iface.gripper_action

    def _open_gripper(self, phase: str, progress, scheduled=None):
        """Open the hand and wait for it (or only wait, for an opening already ``scheduled``)."""
        if scheduled is None:
            client, goal, name = self._open_goal()
            scheduled = self._send(client, goal, name)
        name = self.iface.gripper_trajectory_action if self.grip_open is not None else self.iface.gripper_action
        duration = getattr(self, "_open_duration", 0.6) if self.grip_open is not None else 0.6
        yield from self._await([scheduled], [name], duration, phase, progress)

    def _close_gripper(self, phase: str, progress):
        """Close the fingers; returns whether they hold something (the gripper stalled on it)."""
        m = self._msgs
        if self.iface.gripper_kind == "apply_effort":
            goal = m.GripperApplyEffortGoal()
            goal.effort = -abs(self.grasp_effort)
        else:
            goal = m.GripperCommandGoal()
            goal.command.position = 0.0
            goal.command.max_effort = self.grasp_effort
        self._released = False
        self._send(self.grip, goal, self.iface.gripper_action)
        (result,) = yield from self._await([self.grip], [self.iface.gripper_action], 1.0, phase, progress)
        return bool(result.stalled) and self._holding()

    def _abort(self) -> None:
        """Cancel every goal (the controllers hold where they are) and open the gripper."""
        self._cancel_goals()
        self.release()

    def release(self) -> None:
        """Open the gripper now (a goal sent without waiting; safe at any time).  Once per closing of the hand: a
        second release (a cancelled action's, then the run's own on the way out) would start from the fingers as
        last heard, while the first opening moves them, and so close them a little again before opening."""
        if self._released:
            return
        try:
            client, goal, name = self._open_goal()
            if self._dry is not None:
                self._dry.send(client, goal, name, now=True)
            else:
                client.send_goal(goal)
            self._released = True
        except Exception:  # noqa: BLE001 - releasing must never raise
            pass
