"""The simulated controllers of ``bedtask ros-sim``: trajectory and ``move_base`` goals accepted (or refused, as
strictly as the real controllers, :mod:`bedtask_drivers.ros.bridge.strict`), run one physics step at a time, and
stopped on contact with the bed.

:class:`Controllers` is a part of :class:`~bedtask_drivers.ros.bridge.node.SimBridge`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..transport import quat_matrix
from .strict import PATH_TOLERANCE_VIOLATED, check_trajectory

#: the simulated robot's clock steps this much per loop iteration while something moves (s): the physics step
STEP = 0.02
#: a short move's speed (m/s): the Fetch driving in to grasp and out again
BASE_SPEED = 0.3
#: a trajectory goal may start at most this far in the past when it is accepted (s): one physics step, by which
#: this node's clock can be ahead of the /clock a driver last heard.  A later start is rejected: a
#: joint_trajectory_controller would drop the points already past and jump to the first one still ahead
LATE_START_TOLERANCE = STEP
#: the injected arm_abort lets an arm goal run this long (s) before it aborts
ARM_ABORT_AFTER = 0.3
#: the fingers' pads on cloth: a squeeze of F newtons holds a pull of at most 2 * PINCH_FRICTION * F
PINCH_FRICTION = 0.5


@dataclass
class Trajectory:
    """An accepted joint-trajectory goal being executed."""

    server: object
    joints: list[str]
    times: np.ndarray
    points: np.ndarray
    start: float
    begin: np.ndarray
    kind: str = "joints"
    silent: bool = False
    began: bool = False
    #: the injected arm_abort: the clock at which the goal aborts, mid-motion, as a tripped path tolerance does
    abort_at: float | None = None

    @property
    def end(self) -> float:
        return self.start + float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        """Joint positions at clock ``t``: linear between the points, from the positions at acceptance."""
        tau = t - self.start
        ts = np.concatenate([[0.0], self.times])
        ps = np.vstack([self.begin, self.points])
        if tau <= 0:
            return self.begin.copy()
        if tau >= ts[-1]:
            return ps[-1].copy()
        k = int(np.searchsorted(ts, tau, side="right") - 1)
        s = (tau - ts[k]) / max(ts[k + 1] - ts[k], 1e-9)
        return ps[k] + (ps[k + 1] - ps[k]) * s


@dataclass
class BaseMove:
    """A move_base goal being executed: from one planar pose to another in ``duration``."""

    server: object
    begin: np.ndarray
    goal: np.ndarray
    start: float
    duration: float
    silent: bool = False
    #: a move from one side's stand to the other's: a real move_base plans it around the bed, the bridge
    #: interpolates it straight through (as the direct simulated robots "move to a side"), so it is not checked
    #: for contact
    around_the_bed: bool = False

    @property
    def end(self) -> float:
        return self.start + self.duration

    def at(self, t: float) -> np.ndarray:
        s = float(np.clip((t - self.start) / max(self.duration, 1e-9), 0, 1))
        d = self.goal - self.begin
        d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
        return self.begin + d * s


class Controllers:
    """The robot's controllers (a part of :class:`~bedtask_drivers.ros.bridge.node.SimBridge`)."""

    def _accept_goals(self) -> None:
        for key, server in self.servers.items():
            if server.is_preempt_requested() and server.is_active():
                self._preempt(key, server)
            if server.is_new_goal_available():
                if server.is_active():
                    self._preempt(key, server)
                goal = server.accept_new_goal()
                self._start(key, server, goal)

    def _preempt(self, key: str, server) -> None:
        self.motions = [mo for mo in self.motions if mo.server is not server]
        if server.is_active():
            server.set_preempted()

    def _own_joints(self, key: str) -> tuple[str, ...]:
        i = self.iface
        return {"arm": i.arm_joints, "head": i.head_joints, "base": i.base_joints, "hand": i.finger_joints}[key]

    def _refuse(self, server, code: int, text: str) -> None:
        self.rospy.logwarn(f"bedtask_sim: refused a goal ({code}): {text}")
        server.set_aborted(self.m.FollowJointTrajectoryResult(error_code=code, error_string=text), text)

    def _start(self, key: str, server, goal) -> None:
        fault = self.fault
        if self.contact is not None and key in ("arm", "base", "move_base"):
            text = f"contact: {self.contact} (the robot stays stopped until the next reset)"
            if key == "move_base":
                server.set_aborted(self.m.MoveBaseResult(), text)
            else:
                self._refuse(server, PATH_TOLERANCE_VIOLATED, text)
            return
        if key in ("arm", "head", "base", "hand"):
            self._start_trajectory(key, server, goal, fault)
        elif key == "move_base":
            self._start_move_base(server, goal)
        elif key in ("grasp", "gripper"):
            closing = key == "grasp" or goal.command.position < 0.5 * self.iface.finger_open
            # GripperCommand's max_effort is the squeeze in newtons (0: the gripper's full effort, as the Fetch's
            # controller takes it); the HSR's GripperApplyEffort keeps the simulated fingers' own hold
            squeeze = abs(float(goal.command.max_effort)) if key == "gripper" else 0.0
            self._gripper(server, key, closing, 2 * PINCH_FRICTION * squeeze if squeeze > 0 else None)

    def _start_trajectory(self, key: str, server, goal, fault: str) -> None:
        """A joint-trajectory goal of controller ``key``: refused as the real controller would
        (:func:`~bedtask_drivers.ros.bridge.strict.check_trajectory`), else run from its start (stamp 0: now)."""
        traj = goal.trajectory
        names = list(traj.joint_names)
        own = self._own_joints(key)
        stamp = traj.header.stamp.to_sec()
        # stamp 0 is "start now", as joint_trajectory_controller defines it
        start = stamp if stamp > 0 else self.clock
        times = np.array([p.time_from_start.to_sec() for p in traj.points])
        begin = np.array([self._joint(n) for n in names])
        refused = check_trajectory(names, own, times, [list(p.positions) for p in traj.points],
                                   [list(p.velocities) for p in traj.points], dict(zip(names, begin, strict=True)),
                                   start, self.clock, self.limits, LATE_START_TOLERANCE)
        if refused is not None:
            self._refuse(server, *refused)
            return
        if not traj.points:  # empty: "stop here", as joint_trajectory_controller takes it
            server.set_succeeded(self.m.FollowJointTrajectoryResult(error_code=0))
            return
        if key == "arm" and fault == "arm_silent":
            self._fault_active("arm_silent", ": the arm goal is accepted and never moves nor ends",
                               goal_id=server.current_goal.get_goal_id().id)
        points = np.array([list(p.positions) for p in traj.points], float)
        self.rospy.logdebug(f"bedtask_sim: {key} goal: start {start - self.clock:+.3f} s from now, "
                            f"{len(points)} points over {times[-1]:.2f} s, first point "
                            f"{np.max(np.abs(points[0] - begin)):.3f} from the current positions")
        self.motions.append(Trajectory(server, names, times, points, start, begin,
                                       kind=key, silent=(key == "arm" and fault == "arm_silent"),
                                       abort_at=start + ARM_ABORT_AFTER if key == "arm" and fault == "arm_abort"
                                       else None))

    def _start_move_base(self, server, goal) -> None:
        """A ``move_base`` goal: the base moves straight to the goal (in odom), its time and imperfection drawn
        as the direct simulated robots draw them for a move to a side."""
        p, o = goal.target_pose.pose.position, goal.target_pose.pose.orientation
        T_map_goal = np.eye(4)
        T_map_goal[:3, :3] = quat_matrix((o.x, o.y, o.z, o.w))
        T_map_goal[:3, 3] = (p.x, p.y, p.z)
        T = np.linalg.inv(self.T_map_odom) @ T_map_goal
        target = np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
        spec = self.sim.spec
        far = float(np.linalg.norm(target[:2] - self.base[:2])) > 0.3
        # a move from one side's stand to a side's stand is the direct robots' move to a side: its time and
        # its imperfection are drawn from their stream, in their order; any other move (the Fetch driving
        # in to grasp and out again) from a stream of its own, at the base's speed
        side_move = self._at_stand(self.base) and self._at_stand(target)
        if side_move:
            rng = self.sim._rng
            duration = spec.move_time.sample(rng) if far else 0.5
        else:
            self.other_moves += 1
            rng = np.random.default_rng([max(self.seed, 0), 11, self.other_moves])
            duration = max(0.5, float(np.linalg.norm(target[:2] - self.base[:2])) / BASE_SPEED)
        noise = rng.normal(0.0, 1.0, 3)
        target = target + [noise[0] * spec.base_noise_pos, noise[1] * spec.base_noise_pos,
                           noise[2] * spec.base_noise_yaw]
        self.motions.append(BaseMove(server, self.base.copy(), target, self.clock, duration,
                                     around_the_bed=side_move and far))

    def _joint(self, name: str) -> float:
        if name in self.iface.base_joints:
            return float(self.base[list(self.iface.base_joints).index(name)])
        return float(self.q.get(name, 0.0))

    def _advance(self) -> None:
        """One step of every active motion, the physics if the hand holds cloth, and finished goals."""
        for mo in list(self.motions):
            if getattr(mo, "abort_at", None) is not None and self.clock >= mo.abort_at:
                self.motions.remove(mo)
                self._fault_active("arm_abort", ": the arm goal aborts mid-motion")
                self._refuse(mo.server, PATH_TOLERANCE_VIOLATED, "path tolerance violated (the injected arm_abort)")
                continue
            if mo.start > self.clock or getattr(mo, "silent", False):  # a silent controller moves nothing
                continue
            if isinstance(mo, BaseMove):
                self.base = mo.at(self.clock)
            else:
                if mo.kind == "hand" and not mo.began:
                    self._hand_trajectory_begins(mo)
                values = mo.at(self.clock)
                for n, v in zip(mo.joints, values, strict=True):
                    if n in self.iface.base_joints:
                        self.base[list(self.iface.base_joints).index(n)] = v
                    else:
                        self.q[n] = float(v)
        if self.contact is None and self.motions and not any(getattr(mo, "around_the_bed", False)
                                                             for mo in self.motions):
            found = self.bed_contact.contacts(self.model, self.q, self._bed_from_base(np.eye(4)))
            if found:
                self._on_contact(found[0])
        self._hand_step()
        for mo in list(self.motions):
            if self.clock >= mo.end and not mo.silent:
                self.motions.remove(mo)
                self.motion_count += 1
                if not any(getattr(m, "kind", "") == "base" or isinstance(m, BaseMove) for m in self.motions):
                    self.base[2] = math.atan2(math.sin(self.base[2]), math.cos(self.base[2]))  # odom_t in [-pi, pi]
                self._publish_state(force=True)  # the state at the end goes out before the result
                if getattr(mo, "kind", "") == "head" and self.fault_pending.endswith("@look"):
                    self.fault, self.fault_pending = self.fault_pending.partition("@")[0], "none"
                    self._fault_active(self.fault, ": the head's goal after the grasp ends")
                if mo.server.is_active():
                    if isinstance(mo, BaseMove):
                        mo.server.set_succeeded(self.m.MoveBaseResult())
                    else:
                        mo.server.set_succeeded(self.m.FollowJointTrajectoryResult(error_code=0))

    def _on_contact(self, what: str) -> None:
        """The robot touches the bed: stop it where it is, abort every running motion, latch and report it."""
        self.contact = what
        text = f"contact: {what}"
        self.rospy.logerr(f"bedtask_sim: {text}")
        self.pub_contact.publish(self.m.String(data=text))
        stopped = {id(mo.server) for mo in self.motions}
        self.motions.clear()
        self._publish_state(force=True)
        for key, server in self.servers.items():
            if id(server) in stopped and server.is_active():
                if key == "move_base":
                    server.set_aborted(self.m.MoveBaseResult(), text)
                else:
                    server.set_aborted(self.m.FollowJointTrajectoryResult(error_code=PATH_TOLERANCE_VIOLATED,
                                                                          error_string=text), text)
