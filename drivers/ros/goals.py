"""Goal sending and bookkeeping of the ``hsr`` and ``fetch`` drivers: every controller goal goes out, is waited
for and cancelled here.

:class:`Goals` is a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`: it sends a goal (or hands it to
the dry run, :mod:`bedtask_drivers.ros.dryrun`), keeps the goals still running so that any failure cancels them,
polls a whole-body motion's goals once per tick (their acceptance, the driver's path tolerance, the master) and
builds ``FollowJointTrajectory`` goals.
"""

from __future__ import annotations

import time

import numpy as np

from bedtask.errors import DriverFault, DriverTimeout

from .following import Following
from .transport import wait_until

#: actionlib's goal states (actionlib_msgs/GoalStatus)
PENDING, ACTIVE, PREEMPTED, SUCCEEDED, ABORTED, REJECTED, PREEMPTING, RECALLING, RECALLED, LOST = range(10)
#: the states that end a goal unsuccessfully, by name (a fault's message)
STATE_NAMES = {PREEMPTED: "preempted", ABORTED: "aborted", REJECTED: "rejected", RECALLED: "recalled",
               LOST: "lost"}


class Deadline:
    """When a goal that should take ``duration`` s is overdue: ``duration + slack`` s of ROS time after it was
    sent, counted on the robot's clock (a simulator that runs slower than real time, as one does on a busy
    machine, is not a silent controller), or a ROS clock that stands still for ``slack`` s of wall time (a
    simulator that stopped: under ``/use_sim_time`` its clock stops with it).  On a robot ROS time is the wall
    clock, and this is the wall-clock limit."""

    def __init__(self, duration: float, slack: float, ros_now: float, wall_now: float) -> None:
        self.limit, self.slack = duration + slack, slack
        self.t0 = ros_now
        self._last_ros, self._last_moved = ros_now, wall_now

    def overdue(self, ros_now: float, wall_now: float) -> str | None:
        """Why the goal is overdue now (the end of a DriverTimeout's message), or ``None``."""
        if ros_now > self._last_ros:
            self._last_ros, self._last_moved = ros_now, wall_now
        if ros_now - self.t0 > self.limit:
            return f"no result within {self.limit:.0f} s"
        if wall_now - self._last_moved > self.slack:
            return (f"no result, and the ROS clock has stood still for {wall_now - self._last_moved:.0f} s "
                    "(the simulator stopped?)")
        return None


def error_text(result) -> str:
    """`` (error_code N, text)`` of an action's result, for a fault's message; ``""`` when it says nothing."""
    if result is None:
        return ""
    code = getattr(result, "error_code", None)
    text = getattr(result, "error_string", "") or ""
    parts = []
    if code is not None:
        parts.append(f"error_code {code}")
    if text:
        parts.append(text)
    return f" ({', '.join(parts)})" if parts else ""


class Goals:
    """Sending, awaiting and cancelling controller goals (a part of
    :class:`~bedtask_drivers.ros.driver.RosManipulator`, over its transport ``t``, interface ``iface`` and
    ``motion`` settings)."""

    def _send(self, client, goal, name: str):
        if self._dry is not None:  # written down, not sent: a PlannedGoal stands in for the client
            return self._dry.send(client, goal, name)
        # a lost master is a fault before anything more moves: topics still flow without it, so a driver that
        # looked only between waits would go on sending goals for up to a second
        self.t.check_master()
        client.send_goal(goal)
        self._sent[id(client)] = (goal, self.t.now())
        self._goals.append(client)
        return client

    def _await(self, clients: list, names: list[str], duration: float, phase: str, progress=(0.0, 1.0),
               start: float | None = None):
        """Yield until every goal of ``clients`` ends; a failed one is a DriverFault naming it and its error, every
        other goal cancelled at once.  ``start``: the ROS time the goals are stamped to start together at (a
        whole-body motion): one still not accepted :attr:`Motion.accept_margin` after it is a DriverFault, every
        goal cancelled (a rejected one is at once).  The margin is past the start, in ROS time, so that a healthy
        but slow master (its acceptance heard late) never trips it."""
        if self._dry is not None:  # the planned goals end now, the virtual state at their end
            return (yield from self._dry.await_(clients, names, duration, phase))
        t0_wall, t0 = time.monotonic(), self.t.now()
        deadline = Deadline(duration, self.iface.timeouts.action_slack, t0, t0_wall)
        next_check = t0_wall + 1.0
        lo, hi = progress
        mo = self.motion
        follow = Following(mo.follow_tolerance, mo.follow_tolerance_m, mo.follow_time, self._prismatic)
        watched = [(n, *self._sent[id(c)]) for c, n in zip(clients, names, strict=True)
                   if c is not self.grip_open and id(c) in self._sent and hasattr(self._sent[id(c)][0], "trajectory")]
        while True:
            states = [c.get_state() for c in clients]
            for c, s, n in zip(clients, states, names, strict=True):
                if s in STATE_NAMES:
                    self._cancel_all(clients, c)
                    raise DriverFault(f"{n}: goal {STATE_NAMES[s]}{error_text(c.get_result())}"
                                      + (" (the motion's other parts cancelled)" if len(clients) > 1 else ""))
            if start is not None and PENDING in states and self.t.now() >= start + self.motion.accept_margin:
                late = [n for s, n in zip(states, names, strict=True) if s == PENDING]
                self._cancel_all(clients)
                raise DriverFault(f"{', '.join(late)}: goal not accepted {self.motion.accept_margin:g} s after its "
                                  "start (the motion's other parts cancelled)")
            if start is not None and PENDING not in states:
                start = None
            if all(s == SUCCEEDED for s in states):
                for c in clients:
                    if c in self._goals:
                        self._goals.remove(c)
                self._mark_state()
                return [c.get_result() for c in clients]
            now = time.monotonic()
            late = deadline.overdue(self.t.now(), now)
            if late is not None:
                for c in clients:
                    c.cancel_goal()
                raise DriverTimeout(f"{', '.join(names)}: {late}")
            if now >= next_check:
                self.t.check_master()
                next_check = now + 1.0
            if watched:
                try:
                    follow.check(watched, self._joints(fresh=False), self.t.now())
                except DriverFault:
                    self._cancel_all(clients)
                    raise
            frac = min(1.0, (self.t.now() - t0) / max(duration, 1e-6))
            yield phase, lo + (hi - lo) * frac, self.robot_time

    def _cancel_all(self, clients: list, failed=None) -> None:
        """Cancel every goal of ``clients`` but the ``failed`` one's, at once (best effort)."""
        for c in clients:
            if c is not failed:
                try:
                    c.cancel_goal()
                except Exception:  # noqa: BLE001 - best effort on the way to a fault
                    pass

    def _cancel_goals(self) -> None:
        """Cancel every goal still running (the controllers then hold where they are)."""
        for c in set(self._goals):
            try:
                if c.get_state() in (PENDING, ACTIVE):
                    c.cancel_goal()
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
        self._goals.clear()

    def _trajectory_goal(self, joints: list[str], points: list[np.ndarray], times: list[float],
                         start: float | None, velocities=None):
        """A FollowJointTrajectory goal through ``points`` at ``times`` from ROS time ``start``; ``None``: stamp 0,
        which a joint_trajectory_controller takes as "start now" (when the goal arrives), so it never starts in
        the past.  A set ``start`` must lie in the future by more than a goal's delivery time
        (:attr:`Motion.start_lead`)."""
        m = self._msgs
        traj = m.JointTrajectory()
        traj.header.stamp = m.rospy.Time() if start is None else m.rospy.Time.from_sec(start)
        traj.joint_names = list(joints)
        pts = np.asarray(points, float)
        ts = np.asarray(times, float)
        vel = np.zeros_like(pts) if velocities is None else np.asarray(velocities, float)
        if velocities is None and len(pts) > 2:
            vel[1:-1] = (pts[2:] - pts[:-2]) / np.maximum(ts[2:] - ts[:-2], 1e-6)[:, None]
        for q, v, t in zip(pts, vel, ts, strict=True):
            p = m.JointTrajectoryPoint()
            p.positions = [float(x) for x in q]
            p.velocities = [float(x) for x in v]
            p.time_from_start = m.rospy.Duration.from_sec(float(t))
            traj.points.append(p)
        goal = m.FollowJointTrajectoryGoal()
        goal.trajectory = traj
        return goal

    def _stopped(self, clients: list, names: list[str]) -> None:
        """Wait until the cancelled goals of ``clients`` have ended (the controllers hold), then for the joint state
        after that; a controller that does not end its goal within ``timeouts.sensor`` is a fault."""
        if self._dry is not None:
            return
        wait_until(lambda: all(c.get_state() not in (PENDING, ACTIVE, PREEMPTING, RECALLING) for c in clients),
              self.iface.timeouts.sensor, f"{', '.join(names)}: the cancelled goal did not end", self.t)
        self._mark_state()
