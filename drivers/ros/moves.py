"""The motions of the ``hsr`` and ``fetch`` drivers between grasps and under them: planned, timed and checked.

:class:`Moves` is a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`: every motion is a joint path
timed by ruckig within the URDF's limits (:mod:`bedtask_drivers.ros.motion`), checked against the bed and the
robot itself (:mod:`bedtask_drivers.ros.collision`), free-space moves planned collision-free
(:mod:`bedtask_drivers.ros.planning`), whole-body ones sent to the arm and the omni base together; the stand
poses at the bed's sides; moving to a side (tuck the arm, drive, look at the bed).
"""

from __future__ import annotations

import math

import numpy as np

from bedtask.manipulator import ActionHandle
from bedtask.types import Side

from .motion import parameterise
from .transport import matrix_quat, planar


class Moves:
    """Planned, timed and checked motions (a part of :class:`~bedtask_drivers.ros.driver.RosManipulator`)."""

    def _timed_path(self, joints: list[str], qs, min_times=None):
        """The joint path ``qs`` (rows in the order of ``joints``, the first where the joints are, measured)
        timed by ruckig within the URDF's limits at the speed scale, each segment no faster than ``min_times``
        (its planned duration) allows (:func:`bedtask_drivers.ros.motion.parameterise`)."""
        return parameterise(joints, qs, self.limits, self.iface.speed_scale, min_times)

    def _check_motion(self, joints: list[str], positions, T_map_root: np.ndarray | None, phase: str,
                      fixed: dict | None = None, touch=()) -> None:
        """Refuse a motion that would touch the bed or the robot itself: the timed path ``positions`` (rows in the
        order of ``joints``, as they will be sent) in the frame ``T_map_root`` (``None``: the base's pose now), the
        other joints at ``fixed`` (default: as last heard); the fingers may touch the blanket near the bed-frame
        points ``touch``.  Raises :class:`~bedtask.errors.UnsafeMotion` naming the contact, point and phase."""
        if fixed is None:
            fixed = self._joints(fresh=False)
        fixed = {k: v for k, v in fixed.items() if k not in joints}
        self.collision.check(joints, positions, self._root_bed(T_map_root), f"{self.robot} {phase}",
                             fixed=fixed, touch_allowed=touch)

    def _root_bed(self, T_map_root: np.ndarray | None) -> np.ndarray:
        """The bed's pose in the frame ``T_map_root`` (``None``: the base's pose now)."""
        if T_map_root is None:
            T_map_root = self.t.transform(self.iface.map_frame, self.iface.base_frame, None, self.iface.timeouts.sensor)
        return np.linalg.inv(T_map_root) @ self.T_map_bed

    def _free_route(self, a: dict, b: dict, T_map_root: np.ndarray | None, phase: str, touch=(),
                    joints: list[str] | None = None) -> tuple[list[dict], list[float]]:
        """A collision-free free-space move from the joints ``a`` to ``b`` (:mod:`bedtask_drivers.ros.planning`: the
        straight path, else via postures, else RRTConnect), in the frame ``T_map_root``: its waypoints (joint
        dicts, ``a`` first, ``b`` last) and their least times from the start.  None found: UnsafeMotion."""
        if joints is None:
            joints = list(self.iface.arm_joints) + (list(self.facts.base_joints) if self.base is not None else [])
        fixed, T_root_bed = {k: v for k, v in a.items() if k not in joints}, self._root_bed(T_map_root)

        def timed(rows):
            qs = [{**a, **dict(zip(joints, (float(x) for x in r), strict=True))} for r in rows]
            qs[-1] = {**a, **b}
            times = [0.0]
            for q0, q1 in zip(qs, qs[1:], strict=False):
                times.append(times[-1] + self._free_time(q0, q1))
            return qs, times

        def accept(rows):  # the route timed as it will be sent (ruckig may stray from a straight segment)
            qs, times = timed(rows)
            path = self._timed_path(joints, [[q.get(j, 0.0) for j in joints] for q in qs], list(np.diff(times)))
            return self.collision.free(joints, path.positions, T_root_bed, fixed, touch)

        rows = self.planner.route(joints, [a.get(j, b.get(j, 0.0)) for j in joints], [b.get(j, 0.0) for j in joints],
                                  T_root_bed, f"{self.robot} {phase}", fixed=fixed, touch=touch, accept=accept)
        return timed(rows)

    def _send_motion(self, qs: list[dict], times: list[float], T_map_root: np.ndarray | None = None,
                     phase: str = "motion", touch=()):
        """Send the joint path ``qs`` to the arm (and to a planar base, its joints being the base's pose in the
        frame ``T_map_root``), from the measured joints (which replace ``qs[0]``), timed by ruckig within the
        limits with ``times`` as each segment's least duration, checked against collisions (:meth:`_check_motion`;
        the fingers may touch the blanket near the bed-frame points ``touch``), stamped to start together
        :attr:`Motion.start_lead` from now (both goals are built before either is sent, the base's first, so that
        the arm's is never sent alone); returns the clients, their names and the duration."""
        arm_joints = list(self.iface.arm_joints)
        sends = []
        use_base = self.base is not None and T_map_root is not None
        joints = arm_joints + (list(self.facts.base_joints) if use_base else [])
        here = self._q_in(T_map_root, fresh=False) if use_base else self._joints(fresh=False)
        rows = [[here.get(j, qs[0].get(j, 0.0)) for j in joints]] + [[q.get(j, 0.0) for j in joints] for q in qs[1:]]
        path = self._timed_path(joints, rows, list(np.diff(np.asarray(times, float))))
        self._check_motion(joints, path.positions, T_map_root if use_base else None, phase, fixed=here, touch=touch)
        n_arm = len(arm_joints)
        if use_base:
            T_map_odom = self.t.transform(self.iface.map_frame, "odom", None, self.iface.timeouts.sensor)
            self._T_odom_root = np.linalg.inv(T_map_odom) @ T_map_root
            T_odom_base = np.linalg.inv(T_map_odom) @ self._T_map_base()
            self._last_yaw = math.atan2(T_odom_base[1, 0], T_odom_base[0, 0])
            base_odom = [self._odom_target(dict(zip(joints, row, strict=True))) for row in path.positions]
            # the base's velocities in the odom frame: the root frame's planar ones turned into it
            R = self._T_odom_root[:2, :2]
            vb = path.velocities[:, n_arm:]
            base_vel = np.column_stack([vb[:, :2] @ R.T, vb[:, 2]])
        start = self.t.now() + self.motion.start_lead
        self._motion_start = start
        sends.append((self.arm, self._trajectory_goal(arm_joints, path.positions[:, :n_arm], path.times, start,
                                                      path.velocities[:, :n_arm]), self.iface.arm_action))
        if use_base:
            sends.insert(0, (self.base, self._trajectory_goal(list(self.iface.base_joints), base_odom, path.times,
                                                              start, base_vel), self.iface.base_trajectory_action))
        clients = [self._send(client, goal, name) for client, goal, name in sends]
        return clients, [name for _, _, name in sends], path.duration + 0.05

    def _odom_target(self, q: dict) -> list[float]:
        """The omni base's absolute ``odom_x, odom_y, odom_t`` for the planar joints of ``q`` (the base's pose in
        the grasp stand frame of the plan)."""
        T = self._T_odom_root @ planar(q.get("odom_x", 0.0), q.get("odom_y", 0.0), q.get("odom_t", 0.0))
        yaw = math.atan2(T[1, 0], T[0, 0])
        # continuous in yaw along a path: unwrap against the previous target
        prev = getattr(self, "_last_yaw", None)
        if prev is not None:
            yaw = prev + math.atan2(math.sin(yaw - prev), math.cos(yaw - prev))
        self._last_yaw = yaw
        return [float(T[0, 3]), float(T[1, 3]), yaw]

    def _stand_pose(self, side: Side, standoff: float, lateral: float = 0.0, yaw: float = 0.0) -> np.ndarray:
        """A base pose (map frame) at ``side``: ``standoff`` outside the long edge's middle, ``lateral`` to the
        left of a robot facing the bed, turned ``yaw`` from facing it (the stand frame of
        :mod:`bedtask_drivers.ros.kinematics`)."""
        s = side.sign
        return self.T_map_bed @ planar(s * lateral, s * (self.bed.width / 2 + standoff), -s * math.pi / 2 + yaw)

    def _side_pose_map(self, side: Side) -> np.ndarray:
        """Where the base stands to look at the bed from ``side``."""
        f = self.facts
        return self._stand_pose(side, self.standoff, f.observe_lateral, f.observe_yaw)

    def _grasp_stand(self, side: Side) -> np.ndarray:
        """The frame grasps are planned in: facing the bed at the grasp standoff (the base's planar joints,
        for a robot that moves it while grasping, are relative to it)."""
        return self._stand_pose(side, self.facts.grasp_standoff)

    def _free_time(self, a: dict, b: dict) -> float:
        delta = max((abs(b[j] - a.get(j, b[j])) for j in b), default=0.0)
        return max(1.0, delta / self.motion.joint_speed)

    def _drive(self, T_map_goal: np.ndarray, phase: str, progress):
        """Drive the base to ``T_map_goal`` with move_base."""
        m = self._msgs
        goal = m.MoveBaseGoal()
        goal.target_pose.header.frame_id = self.iface.map_frame
        goal.target_pose.header.stamp = m.rospy.Time.from_sec(self.t.now())
        pos, q = goal.target_pose.pose.position, goal.target_pose.pose.orientation
        pos.x, pos.y, pos.z = (float(v) for v in T_map_goal[:3, 3])
        q.x, q.y, q.z, q.w = matrix_quat(T_map_goal[:3, :3])
        self._send(self.move_base, goal, self.iface.move_base_action)
        yield from self._await([self.move_base], [self.iface.move_base_action], 60.0, phase, progress)

    def start_move_to_side(self, side: Side) -> ActionHandle:
        side = Side.parse(side)
        goal_pose = self._side_pose_map(side)

        def steps():
            self._side = None
            yield from self._tuck("tuck")
            yield from self._drive(goal_pose, "drive", (0.1, 0.9))
            yield from self._look("look")
            self._side = side
            self._settled = self._now()
            return None

        return self._timed(f"move_to_side({side.value})", steps(), self._abort)

    def _posture(self, side: Side):
        yield from self._tuck("tuck")
        yield from self._look("look")
        self._side = side
        self._settled = self._now()

    def _tuck(self, phase: str):
        """Move the arm to its travel/observe posture (out of the camera's view of the bed)."""
        posture = dict(self.facts.observe_posture)
        q_now = self._joints()
        joints = list(self.iface.arm_joints)
        delta = max(abs(posture[j] - q_now.get(j, posture[j])) for j in joints)
        if delta < 1e-3:
            return
        qs, times = self._free_route(q_now, posture, None, phase, joints=joints)
        path = self._timed_path(joints, [[q.get(j, posture[j]) for j in joints] for q in qs], list(np.diff(times)))
        self._check_motion(joints, path.positions, None, phase, fixed=q_now)
        duration = path.duration
        goal = self._trajectory_goal(joints, path.positions, path.times, None, path.velocities)  # start now
        self._send(self.arm, goal, self.iface.arm_action)
        yield from self._await([self.arm], [self.iface.arm_action], duration, phase, (0.0, 0.1))

    def _look(self, phase: str):
        """Point the head at the bed's centre line (the simulated robots' view)."""
        T_base_bed = self._T_base_bed()
        target = (T_base_bed @ np.array([0.0, self.look_at_y * self._look_sign(), self.bed.height, 1.0]))[:3]
        here = self._joints()
        q = {**here, **dict(self.facts.observe_posture)}
        head = self.kin.look_at(q, target, self.facts.camera_frame)
        joints = list(self.iface.head_joints)
        # from where the head is (measured), not from the observe posture's head; round the raised arm
        qs, times = self._free_route({**here, **{j: here.get(j, head[j]) for j in joints}}, head, None, phase,
                                     joints=joints)
        path = self._timed_path(joints, [[q[j] for j in joints] for q in qs], list(np.diff(times)))
        self._check_motion(joints, path.positions, None, phase, fixed=here)
        duration = path.duration
        goal = self._trajectory_goal(joints, path.positions, path.times, None, path.velocities)  # start now
        self._send(self.head, goal, self.iface.head_action)
        yield from self._await([self.head], [self.iface.head_action], duration, phase, (0.9, 1.0))

    def _look_sign(self) -> float:
        # look_at_y is measured from the centre line towards the robot (as the simulated robots' look_at_y)
        T_bed_base = np.linalg.inv(self._T_base_bed())
        return -1.0 if T_bed_base[1, 3] > 0 else 1.0
