"""Drivers ``hsr`` and ``fetch``: :class:`bedtask.Manipulator` over a real robot's ROS 1 interfaces.

One class, :class:`RosManipulator`, drives both robots through what they
ship: joint-trajectory controllers for the arm, head and (HSR) omni base,
``move_base`` between the sides of the bed, the robot's own gripper action,
the head RGB-D camera with its ``camera_info``, ``joint_states`` and tf.
What differs is data: the names (:mod:`bedtask_drivers.ros.robots`) and the
kinematics over the robot's URDF (:mod:`bedtask_drivers.ros.kinematics`).

Geometry comes from the robot: the camera's pose is tf's at the image's
stamp, joint goals come from inverse kinematics of the URDF the robot
publishes as ``/robot_description`` (the shipped description of the model
where it publishes none), and the bed's pose in the map frame comes from the
run's configuration (``bed_pose``) or the ``/bedtask/bed_pose`` parameter.

Every action is non-blocking, as the interface requires: a grasp-pull is a
sequence of controller goals, each sent and then polled once per tick;
cancelling it, or any failure, cancels the goals (the controllers hold where
they are) and opens the gripper.  Every wait is bounded on the wall clock and
a silent topic, controller or tf is a :class:`~bedtask.errors.DriverFault`
naming it.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import select
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bedtask.errors import (
    ConfigError,
    DriverError,
    DriverFault,
    DriverTimeout,
    GraspMissed,
    GraspSlipped,
    NoTopCamera,
    TargetUnreachable,
    UnsafeMotion,
)
from bedtask.learning.bags import intrinsics_from_info
from bedtask.manipulator import OPERATOR, ActionHandle, Manipulator
from bedtask.types import BedGeometry, GraspResult, Observation, Pose, Side

from .following import Following, prismatic_joints
from .motion import limits_from_urdf, parameterise
from .robots import FETCH_INTERFACE, HSR_INTERFACE, RobotInterface
from .transport import Transport, matrix_quat, planar

#: actionlib's goal states (actionlib_msgs/GoalStatus)
PENDING, ACTIVE, PREEMPTED, SUCCEEDED, ABORTED, REJECTED, PREEMPTING, RECALLING, RECALLED, LOST = range(10)
_STATE_NAMES = {PREEMPTED: "preempted", ABORTED: "aborted", REJECTED: "rejected", RECALLED: "recalled",
                LOST: "lost"}


@dataclass(frozen=True)
class Motion:
    """How the arm moves through a grasp-pull (m, m/s, s, N).  The pull's own speeds are the simulated
    robots' (so that a pull through ROS moves the cloth as a direct one does)."""

    #: the gripper comes down onto the pick point from this far above it, at this speed
    approach_height: float = 0.10
    descend_speed: float = 0.10
    #: lift this far above the higher of the pick point and the target, at this speed; pull at this speed
    lift_height: float = 0.07
    lift_speed: float = 0.25
    pull_speed: float = 0.45
    #: lowering onto the target takes this long
    lower_time: float = 0.2
    #: after releasing, the gripper rises this far
    retreat_height: float = 0.15
    #: free-space moves: the fastest joint moves at this speed (rad/s or m/s)
    joint_speed: float = 0.6
    #: a Cartesian path samples inverse kinematics this often (m)
    path_step: float = 0.02
    #: the force (N) on the wrist at which a pull stops early (the blanket is taut); 0: never.  Below the
    #: simulated robots' 9 N by what the force grows in the ~40 ms a stop takes through ROS
    stop_force: float = 8.0
    #: the gripper's closing effort, in the unit of the robot's gripper action; unset: the robot's default
    #: (:attr:`RosManipulator.default_grasp_effort`).  HSR: ``GripperApplyEffort.effort``, N·m on the hand motor
    #: (hsrb_interface turns a fingertip force into it over a 0.07 m moment arm).  Fetch:
    #: ``GripperCommand.max_effort``, the fingers' squeeze in newtons (0 would mean the gripper's full effort)
    grasp_effort: float | None = None
    #: where a straight-down grasp is out of reach, tilt the hand towards the bed by up to this much (deg), in
    #: steps of ``tilt_step``: a tilted pinch reaches further over the bed
    max_tilt: float = 30.0
    tilt_step: float = 15.0
    #: a gripper without a start time (GripperCommand) is sent its opening this long before the pull ends
    #: (s): what a command takes to reach it through ROS, so the cloth is let go as the hand arrives
    open_lead: float = 0.04
    #: every motion that must start at a set time (arm and base together, the HSR's hand opening at the end of
    #: a pull) is stamped to start this long after it is sent (s): longer than a goal takes to reach the
    #: controllers over a loaded network, so none starts in the past (a joint_trajectory_controller skips the
    #: points already due and jumps to the next).  A goal that moves one controller at once is stamped 0,
    #: which joint_trajectory_controller takes as "start now"
    start_lead: float = 0.3
    #: the collision check (:mod:`bedtask_drivers.ros.collision`): the fingers may go this far (m) into the bed's top
    #: within ``touch_radius`` (m, in the plane) of the pick point and the pull's target (the blanket they pinch);
    #: every other link, and the fingers elsewhere, must clear the top
    blanket: float = 0.03
    touch_radius: float = 0.06
    #: a part of a whole-body motion still not accepted this long (s) after the parts' common start is a fault
    #: (every part cancelled).  Past the start, not before it: the acceptance of a healthy goal can be heard late
    #: on a loaded master; a part that did start meanwhile has moved little (the jerk-limited start from rest)
    accept_margin: float = 0.2
    #: the driver's own path tolerance (:mod:`bedtask_drivers.ros.following`): a joint off its trajectory by more than
    #: this (rad; ``_m``: m, a prismatic joint) for ``follow_time`` s is a fault, the motion stopped; 0: unchecked
    follow_tolerance: float = 0.15
    follow_tolerance_m: float = 0.04
    follow_time: float = 0.5

    @classmethod
    def from_params(cls, robot: str, params: dict | None) -> Motion:
        if not params:
            return cls()
        names = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(params) - names)
        if bad:
            known = ", ".join(sorted(names))
            raise ConfigError(f"driver {robot!r}: unknown motion setting {bad[0]!r} (known: {known})")
        try:
            values = {k: float(v) for k, v in params.items()}
        except (TypeError, ValueError):
            raise ConfigError(f"driver {robot!r}: motion settings must be numbers, got {params!r}") from None
        return cls(**values)


def _records_grasp(start):
    """Decorator of ``start_grasp_pull``: in a dry run, open the grasp's plan before anything is planned
    (:mod:`bedtask_drivers.ros.dryrun`), and write it when the grasp is refused before its action starts."""
    @functools.wraps(start)
    def wrapper(self, grasp_point, target):
        if self._dry is None:
            return start(self, grasp_point, target)
        self._dry.begin_grasp(grasp_point, target)
        try:
            return start(self, grasp_point, target)
        except DriverError as exc:
            self._dry.end_grasp(exc)
            raise

    return wrapper


def _smoothstep_inverse(y: np.ndarray) -> np.ndarray:
    """The inverse of ``3s^2 - 2s^3`` on [0, 1]: the time fraction at which a smooth segment covers ``y``."""
    y = np.clip(y, 0.0, 1.0)
    return 0.5 - np.sin(np.arcsin(1.0 - 2.0 * y) / 3.0)


def _bed_pose_matrix(value, robot: str) -> np.ndarray:
    if value is None:
        raise ConfigError(
            f"driver {robot!r}: the bed's pose in the map frame is not configured: set run.drivers.{robot}.bed_pose "
            "[x, y, yaw] (m, m, rad: the floor point under the bed's centre, x towards the foot) or the "
            "/bedtask/bed_pose parameter (docs/reference/robots.md)")
    try:
        x, y, yaw = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"driver {robot!r}: bed_pose must be [x, y, yaw], got {value!r}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ConfigError(f"driver {robot!r}: bed_pose must be finite, got {value!r}")
    return planar(x, y, yaw)


def decode_image(msg, what: str) -> np.ndarray:
    """An ``sensor_msgs/Image`` as an array (:func:`bedtask.learning.bags.decode_image`, the one decoder for live
    images and recorded ones): ``rgb8``/``bgr8`` -> HxWx3 uint8 RGB, ``16UC1`` (mm) and ``32FC1`` (m) -> HxW
    float32 metres with 0 for no return.  Another encoding, or a malformed image, is a :class:`DriverFault`."""
    from bedtask.learning.bags import IMAGE_ENCODINGS
    from bedtask.learning.bags import decode_image as decode

    try:
        return decode(msg, what, IMAGE_ENCODINGS)
    except ConfigError as exc:
        raise DriverFault(str(exc)) from None


class RosManipulator(Manipulator):
    """A mobile manipulator with a head RGB-D camera, driven through its ROS 1 interfaces.

    Parameters (all optional, from ``run: drivers: hsr: ...`` in YAML)
    ----------
    bed_pose:
        ``[x, y, yaw]`` of the bed frame in the map frame (else the ``/bedtask/bed_pose`` parameter).
    urdf:
        a URDF file to use instead of ``/robot_description`` (else the shipped description of the model).
    motion:
        :class:`Motion` settings (speeds, heights, the stop force).
    standoff:
        distance (m) from the bed's long edge to the base frame's origin at a side.
    dry_run:
        plan and check every motion but send none (:mod:`bedtask_drivers.ros.dryrun`): ``True`` writes the plans into
        ``plans/`` (``bedtask run --dry-run``: the run's out folder's), a path into that folder.
    any :class:`~bedtask_drivers.ros.robots.RobotInterface` field:
        a topic, action or frame name (``camera_rgb: /my_robot/rgb``), or ``timeouts: {sensor: 3}``.
    """

    tick_period = 0.02
    #: the dry run (:mod:`bedtask_drivers.ros.dryrun`) when ``dry_run`` is set, else ``None``: goals are sent
    _dry = None
    #: an operator beside the robot confirms what it is asked (:meth:`wait_for_operator`)
    capabilities = frozenset({OPERATOR})
    interface: RobotInterface = HSR_INTERFACE
    robot: str = "hsr"
    #: the head looks at the bed top this far from its centre line towards the robot (m), as the simulated robots
    look_at_y: float = 0.0
    #: the gripper's closing effort when ``motion.grasp_effort`` is unset, in the unit of the robot's gripper
    #: action (see :attr:`Motion.grasp_effort`)
    default_grasp_effort: float = 0.6

    def __init__(self, bed: BedGeometry | None = None, bed_pose=None, urdf: str | None = None,
                 motion: dict | None = None, standoff: float | None = None, node_name: str = "bedtask",
                 dry_run: bool | str = False, **ros) -> None:
        super().__init__(bed)
        from .collision import CollisionChecker  # Pinocchio, coal and OMPL: imported once a driver is built
        from .kinematics import ROBOT_KINEMATICS
        from .planning import VIAS, FreeSpacePlanner

        self.name = self.robot
        self.iface = self.interface.with_overrides(ros)
        self.motion = Motion.from_params(self.robot, motion)
        self.grasp_effort = float(self.motion.grasp_effort if self.motion.grasp_effort is not None
                                  else self.default_grasp_effort)
        self.facts = ROBOT_KINEMATICS[self.robot]
        self.standoff = float(standoff if standoff is not None else self.facts.observe_standoff)
        timeouts = self.iface.timeouts
        self.t = Transport(f"driver {self.robot!r}", node_name, timeouts.connect)
        self.T_map_bed = _bed_pose_matrix(bed_pose if bed_pose is not None else self.t.param("/bedtask/bed_pose"),
                                          self.robot)
        self.urdf_source, urdf_xml = self._urdf(urdf)
        self.kin = self.facts.kinematics(urdf_xml)
        #: every trajectory is timed by ruckig within these limits (the description's) at ``iface.speed_scale``
        self.limits = limits_from_urdf(urdf_xml)
        #: every motion is checked against the bed and the robot itself before it is sent (:meth:`_check_motion`)
        self.collision = CollisionChecker(self.kin, urdf_xml, self.robot, self.bed, home=[self.facts.observe_posture],
                                          blanket=self.motion.blanket, touch_radius=self.motion.touch_radius)
        logging.getLogger(__name__).info("driver %r: %s", self.robot, self.collision.describe())
        #: free-space moves (to the pre-grasp, back to the tucked arm) planned collision-free
        self.planner = FreeSpacePlanner(self.collision, self.kin.joint_limits, VIAS[self.robot])
        self._known_joints = set(self.kin.joint_limits) - set(self.facts.base_joints)
        self._msgs = _messages()
        m = self._msgs
        self._side: Side | None = None
        self._robot_time = 0.0
        self._action_start: float | None = None
        self._settled = 0.0
        self._fresh = 0.0
        self._motion_start = 0.0
        self._scheduled_open = None
        self._open_due: float | None = None
        self._goals: list = []
        #: the last goal sent on each client, and the ROS time it was sent at (for the path tolerance)
        self._sent: dict[int, tuple[object, float]] = {}
        self._prismatic = prismatic_joints(urdf_xml)
        self._closed = False
        #: the dry run's goal recorder and virtual state (:mod:`bedtask_drivers.ros.dryrun`), ``None`` in a real run
        self.dry_run = bool(dry_run)
        self._dry = None
        #: where a dry run writes its plans and pictures (``None`` in a real run)
        self.plans_folder: Path | None = None
        if dry_run:
            from .dryrun import DryRun

            self._dry = DryRun(self, "plans" if dry_run is True else dry_run)
            self.plans_folder = self._dry.folder
        # connect everything now, so that a missing controller is found before the robot moves
        connect = timeouts.connect
        self.arm = self.t.action_client(self.iface.arm_action, m.FollowJointTrajectoryAction, connect)
        self.head = self.t.action_client(self.iface.head_action, m.FollowJointTrajectoryAction, connect)
        self.move_base = self.t.action_client(self.iface.move_base_action, m.MoveBaseAction, connect)
        self.base = (self.t.action_client(self.iface.base_trajectory_action, m.FollowJointTrajectoryAction, connect)
                     if self.facts.planar_base and self.iface.base_trajectory_action else None)
        if self.iface.gripper_kind == "apply_effort":
            self.grip = self.t.action_client(self.iface.gripper_action, m.GripperApplyEffortAction, connect)
            self.grip_open = self.t.action_client(self.iface.gripper_trajectory_action,
                                                  m.FollowJointTrajectoryAction, connect)
        else:
            self.grip = self.t.action_client(self.iface.gripper_action, m.GripperCommandAction, connect)
            self.grip_open = None
        self.t.latest(self.iface.joint_states, m.JointState, keep=2)
        self.t.latest(self.iface.camera_rgb, m.Image)
        self.t.latest(self.iface.camera_depth, m.Image)
        self.t.latest(self.iface.camera_info, m.CameraInfo, keep=1)
        wrench = self.iface.wrist_wrench or self.t.param("/bedtask/wrist_wrench", "") or ""
        self.wrench = (self.t.latest(wrench, m.WrenchStamped, keep=2)
                       if wrench and self.motion.stop_force > 0 else None)
        # the robot side's offers, read once: a master that goes away later must not change what a reset does
        self.reset_service = self.iface.reset_service or self.t.param("/bedtask/reset_service", "") or ""
        if self.iface.operator_ready:
            # subscribed now, so that a confirmation right after the first prompt is not lost while connecting
            self.t.latest(self.iface.operator_ready, m.Empty, keep=1)
        top = self.iface.top_camera or self.t.param("/bedtask/top_camera", "") or ""
        self.top_ns = top.rstrip("/")
        if self.top_ns:
            for sub in ("rgb/image_raw", "depth/image_raw"):
                self.t.latest(f"{self.top_ns}/{sub}", m.Image)
            self.t.latest(f"{self.top_ns}/rgb/camera_info", m.CameraInfo, keep=1)

    # -- configuration ------------------------------------------------------------------
    def _urdf(self, path: str | None) -> tuple[str, str]:
        if path:
            p = Path(path)
            if not p.is_file():
                raise ConfigError(f"driver {self.robot!r}: urdf {path!r} is not a file")
            return str(p), p.read_text()
        xml = self.t.param("/robot_description")
        if isinstance(xml, str) and "<robot" in xml:
            return "/robot_description", xml
        shipped = self.facts.urdf_path
        return str(shipped), shipped.read_text()

    # -- time -------------------------------------------------------------------------------
    @property
    def robot_time(self) -> float:
        """Robot seconds spent in actions since the last reset (ROS time: the simulator's clock under sim time)."""
        extra = 0.0 if self._action_start is None else max(0.0, self.t.now() - self._action_start)
        return self._robot_time + extra

    @property
    def side(self) -> Side | None:
        return self._side

    def _timed(self, name: str, steps, on_cancel=None) -> ActionHandle:
        """An :class:`ActionHandle` whose robot time is ROS time from its first poll to its end."""
        if self._dry is not None:
            steps = self._dry.action(name, steps)

        def run():
            self._action_start = self.t.now()
            highest = 0.0
            try:
                gen = steps
                while True:
                    try:
                        phase, progress, robot_time = next(gen)
                    except StopIteration as stop:
                        result = stop.value
                        break
                    highest = max(highest, progress)  # phases overlap a little; reported progress never falls
                    yield phase, highest, robot_time
            except DriverError:
                if on_cancel is not None:
                    on_cancel()  # any failure leaves the robot safe: goals cancelled, gripper open
                raise
            finally:
                steps.close()
                self._robot_time += max(0.0, self.t.now() - self._action_start)
                self._action_start = None
            return result

        return ActionHandle(name, run(), on_cancel, period=self.tick_period)

    def _progress(self, start: float, total: float) -> tuple[float, float]:
        elapsed = max(0.0, self.t.now() - start)
        return min(0.99, elapsed / max(total, 1e-6)), self.robot_time

    # -- goals --------------------------------------------------------------------------------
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
        limit = duration + self.iface.timeouts.action_slack
        next_check = t0_wall + 1.0
        lo, hi = progress
        mo = self.motion
        follow = Following(mo.follow_tolerance, mo.follow_tolerance_m, mo.follow_time, self._prismatic)
        watched = [(n, *self._sent[id(c)]) for c, n in zip(clients, names, strict=True)
                   if c is not self.grip_open and id(c) in self._sent and hasattr(self._sent[id(c)][0], "trajectory")]
        while True:
            states = [c.get_state() for c in clients]
            for c, s, n in zip(clients, states, names, strict=True):
                if s in _STATE_NAMES:
                    self._cancel_all(clients, c)
                    raise DriverFault(f"{n}: goal {_STATE_NAMES[s]}{_error_text(c.get_result())}"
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
            if now - t0_wall > limit:
                for c in clients:
                    c.cancel_goal()
                raise DriverTimeout(f"{', '.join(names)}: no result within {limit:.0f} s")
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

    # -- state -------------------------------------------------------------------------------
    def _mark_state(self) -> None:
        """After an action: wait for the next joint_states message, and take its stamp as the earliest time the
        robot's state may be read at (a simulator's clock runs ahead of this node's while it moves fast)."""
        from .transport import _wait

        cache = self.t.latest(self.iface.joint_states, self._msgs.JointState, keep=2)
        seen = cache.count
        _wait(lambda: cache.count > seen, self.iface.timeouts.sensor,
              f"no message on {self.iface.joint_states} after the action", self.t)
        self._fresh = max(self._fresh, cache.messages()[-1][0])

    def _now(self) -> float:
        """The earliest ROS time the robot's state may be read at: now, or the end of the last action."""
        return max(self.t.now(), self._fresh)

    def _joints(self, fresh: bool = True) -> dict[str, float]:
        """The joint positions: from a joint_states message stamped now or later (``fresh``), or the latest."""
        if self._dry is not None and self._dry.state is not None:
            return dict(self._dry.state.joints)
        msg = self.t.wait_message(self.iface.joint_states, self._msgs.JointState, self._now() if fresh else None,
                                  self.iface.timeouts.sensor, keep=2)
        known = self._known_joints
        return {n: float(v) for n, v in zip(msg.name, msg.position, strict=False) if n in known}

    def _q_in(self, T_map_root: np.ndarray, fresh: bool = True) -> dict[str, float]:
        """The joints now (``fresh``) or as last heard, with the planar base joints (if the model has them) as
        the base's pose in the frame ``T_map_root``."""
        q = self._joints(fresh)
        if self.facts.planar_base:
            T_map_base = self._T_map_base() if fresh or self._dry is not None else self.t.transform(
                self.iface.map_frame, self.iface.base_frame, None, self.iface.timeouts.sensor)
            T = np.linalg.inv(T_map_root) @ T_map_base
            q.update({"odom_x": float(T[0, 3]), "odom_y": float(T[1, 3]), "odom_t": math.atan2(T[1, 0], T[0, 0])})
        return q

    def _T_map_base(self) -> np.ndarray:
        """The base's pose in the map frame now (tf stamped now or later: never the pose before a move)."""
        if self._dry is not None and self._dry.state is not None:
            return self._dry.state.T_map_base.copy()
        return self.t.transform(self.iface.map_frame, self.iface.base_frame, self._now(), self.iface.timeouts.sensor)

    def _T_base_bed(self) -> np.ndarray:
        return np.linalg.inv(self._T_map_base()) @ self.T_map_bed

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

    # -- episode --------------------------------------------------------------------------
    def reset(self, seed: int | None = None, side: Side = Side.BOTTOM) -> None:
        """Reset the bed: through the reset service where the robot side offers one (the simulator does), else
        by the operator (a prompt on the terminal, or a message on ``operator_ready``); then move to ``side``."""
        side = Side.parse(side)
        self.t.check_master()
        self._cancel_goals()
        self._side = None
        service = self.reset_service
        if service:
            self._reset_service(service, seed, side)
        else:
            self._reset_operator(seed, side)
        self._mark_state()
        if self._dry is not None:  # the virtual state starts where the robot really is
            self._dry.begin_rollout(seed)
        from bedtask.manipulator import wait

        if service:
            # the reset put the robot at the side: take up the posture that looks at the bed
            wait(self._timed("look", self._posture(side)))
        else:
            wait(self.start_move_to_side(side))
        self._robot_time = 0.0

    def _reset_service(self, name: str, seed: int | None, side: Side) -> None:
        proxy = self.t.service(name, self._msgs.ResetWorld, self.iface.timeouts.connect)
        box: dict = {}

        def call():
            try:
                box["response"] = proxy(seed=-1 if seed is None else int(seed), side=side.value)
            except Exception as exc:  # noqa: BLE001
                box["error"] = exc

        th = threading.Thread(target=call, daemon=True)
        th.start()
        th.join(self.iface.timeouts.connect + 120.0)
        if th.is_alive():
            raise DriverTimeout(f"reset service {name}: no answer")
        if "error" in box:
            raise DriverFault(f"reset service {name} failed: {box['error']}")
        if not box["response"].success:
            raise DriverFault(f"reset service {name}: {box['response'].message}")

    def _reset_operator(self, seed: int | None, side: Side) -> None:
        self._await_operator(f"reset (seed {seed}): spread the blanket, put the robot near the {side.value} side",
                             "the reset")

    def wait_for_operator(self, prompt: str) -> None:
        """Ask the operator to do ``prompt`` (on stderr) and wait for Enter on a terminal or a message on
        ``operator_ready`` (:meth:`~bedtask.manipulator.Manipulator.wait_for_operator`); the next ``observe`` takes
        a frame newer than the confirmation."""
        self.t.check_master()
        self._await_operator(prompt, "it")
        self._settled = self._now()

    def _await_operator(self, prompt: str, what: str) -> None:
        """Print ``prompt`` with how to confirm it, and wait for the confirmation: Enter on a terminal, or a
        std_msgs/Empty on ``operator_ready`` that arrives after the prompt; within ``timeouts.operator``."""
        topic = self.iface.operator_ready
        cache = self.t.latest(topic, self._msgs.Empty, keep=1) if topic else None
        since = time.time()
        # only a confirmation that arrives after this prompt counts: the arrivals are counted (the cache keeps
        # one message, so its length stops growing after the first), and an earlier one is the last prompt's
        seen = cache.count if cache else 0
        print(f"[{self.robot}] {prompt}, then press Enter" + (f" or publish to {topic}" if topic else ""),
              file=sys.stderr, flush=True)
        deadline = since + self.iface.timeouts.operator
        interactive = sys.stdin is not None and sys.stdin.isatty()
        while time.time() < deadline:
            if cache is not None and cache.count > seen:
                return
            if interactive and select.select([sys.stdin], [], [], 0.1)[0]:
                sys.stdin.readline()
                return
            time.sleep(0.05)
            self.t.check_master()
        raise DriverTimeout(f"the operator did not confirm {what} within {self.iface.timeouts.operator:.0f} s")

    # -- actions -------------------------------------------------------------------------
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

    @_records_grasp
    def start_grasp_pull(self, grasp_point, target) -> ActionHandle:
        ws = self.workspace()
        p = ws.check(grasp_point, "grasp point")
        t = ws.check(target, "pull target")
        side = self._side
        stand = self._grasp_stand(side)
        drive = not self.facts.planar_base  # a robot whose base stays put while grasping drives in first
        # every joint goal from inverse kinematics, refused before anything moves
        # (from the tucked arm, for a robot that drives in) and checked against the bed and the robot itself
        tucked = {k: v for k, v in self.facts.observe_posture.items() if k in self.iface.arm_joints}
        plan = self._plan_grasp(p, t, stand, None if drive else self._q_in(stand),
                                {**(tucked if drive else {}), **self._fingers_open()})
        self._check_plan(plan)
        wall0 = time.perf_counter()

        def steps():
            nonlocal plan
            yield from self._open_gripper("open", (0.0, 0.05))
            if drive:
                yield from self._tuck("tuck")
                yield from self._drive(stand, "drive in", (0.05, 0.15))
                # plan again from where the base really stopped (base motion is imperfect)
                plan = self._plan_grasp(p, t, self._T_map_base(), self._q_in(self._T_map_base()))
            clients, names, dur = self._send_motion(plan["approach_q"], plan["approach_t"], plan["root"], "approach",
                                                    plan["touch"])
            yield from self._await(clients, names, dur, "approach", (0.15, 0.35), start=self._motion_start)
            held = yield from self._close_gripper("close", (0.35, 0.4))
            if not held:
                yield from self._recover(plan, side)
                raise GraspMissed("the fingers closed on nothing: no cloth between them")
            stopped, slipped, release = yield from self._pull(plan)
            if slipped:
                yield from self._recover(plan, side)
                raise GraspSlipped("the cloth slipped out of the gripper during the pull")
            yield from self._open_gripper("release", (0.8, 0.85), scheduled=self._scheduled_open)
            yield from self._recover(plan, side, opened=True)
            return GraspResult(grasp_point=p, target=t, release_point=release,
                               pulled=float(np.linalg.norm(release[:2] - p[:2])), robot_time=self.robot_time,
                               wall_time=time.perf_counter() - wall0, slipped=False,
                               info={"stopped_by_force": stopped, "tilt_deg": plan["tilt_deg"]})

        return self._timed("grasp_pull", steps(), self._abort)

    def _plan_grasp(self, p: np.ndarray, t: np.ndarray, T_map_root: np.ndarray, q_now: dict | None,
                    start: dict | None = None) -> dict:
        """Every joint goal of a grasp-pull, planned in the frame ``T_map_root`` from the joints ``q_now``
        (``None``: from the grasp posture, for a base that will drive to ``T_map_root`` first; ``start``: joints
        that replace them where the free-space move to the pre-grasp begins, e.g. the tucked arm)."""
        mo, f = self.motion, self.facts
        to_root = lambda x: (np.linalg.inv(T_map_root) @ self.T_map_bed @ np.append(x, 1.0))[:3]  # noqa: E731
        seed = dict(f.grasp_posture)
        seed = {k: v for k, v in seed.items() if k in self._known_joints or k in f.base_joints}
        if q_now is None:
            q_now = dict(seed)
        bounds = dict(f.base_bounds) if f.planar_base else None
        pre = p + [0.0, 0.0, mo.approach_height]
        lift_z = max(p[2], t[2]) + mo.lift_height
        lift, over, down = (np.array([p[0], p[1], lift_z]), np.array([t[0], t[1], lift_z]),
                            np.array([t[0], t[1], t[2] + 0.01]))
        # the hand tilts towards the bed (the root frame's x: the base faces the bed when it grasps) where a
        # straight-down grasp does not reach
        tilts = np.arange(0.0, mo.max_tilt + 1e-9, mo.tilt_step) if mo.tilt_step > 0 else np.array([0.0])
        error = None
        for tilt in np.radians(tilts):
            approach = (math.sin(tilt), 0.0, -math.cos(tilt))
            try:
                q_pre = self.kin.ik(to_root(pre), {**q_now, **{k: v for k, v in seed.items()
                                                              if k not in f.base_joints}},
                                    approach=approach, bounds=bounds)
                descend = self.kin.cartesian_path(q_pre, [to_root(p)], step=mo.path_step, approach=approach,
                                                  bounds=bounds)
                hold = self.kin.cartesian_path(descend[-1], [to_root(lift), to_root(over), to_root(down)],
                                               step=mo.path_step, approach=approach, bounds=bounds)
                break
            except TargetUnreachable as exc:
                error = exc
        else:
            raise TargetUnreachable(f"{self.robot}: cannot grasp at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) and pull "
                                    f"to ({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}): {error}") from None
        free, t_free = self._free_route({**q_now, **(start or {})}, q_pre, T_map_root, "approach", (p, t))
        return {"root": T_map_root, "touch": (p, t), "bounds": bounds, "down_z": float(to_root(down)[2]),
                "approach": approach, "tilt_deg": round(math.degrees(tilt), 1), "approach_q": free + descend,
                "approach_t": t_free + list(t_free[-1] + self._segment_times([q_pre] + descend,
                                                                             mo.descend_speed, 0.3)[1:]),
                "hold_q": [descend[-1]] + hold,
                "hold_t": self._hold_times([descend[-1]] + hold, lift, over, down, p)}

    def _check_plan(self, plan: dict) -> None:
        """Check a grasp's approach and pull as :meth:`_send_motion` will time them, before anything moves: an
        unsafe one is an :class:`UnsafeMotion`."""
        joints = list(self.iface.arm_joints) + (list(self.facts.base_joints) if self.base is not None else [])
        for phase, qs, times in (("approach", plan["approach_q"], plan["approach_t"]),
                                 ("pull", plan["hold_q"], plan["hold_t"])):
            rows = [[q.get(j, 0.0) for j in joints] for q in qs]
            path = self._timed_path(joints, rows, list(np.diff(np.asarray(times, float))))
            self._check_motion(joints, path.positions, plan["root"], f"planned {phase}", fixed=qs[0],
                               touch=plan["touch"])

    def _fingers_open(self) -> dict[str, float]:
        """The finger joints open (a free-space move is planned with the gripper as it will be)."""
        return {g: self.iface.finger_open for g in self.facts.gripper_joints}

    def _free_time(self, a: dict, b: dict) -> float:
        delta = max((abs(b[j] - a.get(j, b[j])) for j in b), default=0.0)
        return max(1.0, delta / self.motion.joint_speed)

    def _segment_times(self, qs: list[dict], speed: float, min_time: float) -> np.ndarray:
        """Times along a Cartesian path ``qs`` moving at ``speed`` with a smooth start and stop."""
        pos = np.array([self.kin.fk(q)[:3, 3] for q in qs])
        d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        total = max(min_time, d[-1] / speed)
        times = total * _smoothstep_inverse(d / max(d[-1], 1e-9))
        times[1:] = np.maximum(times[1:], np.maximum.accumulate(times)[:-1] + 1e-3)
        return times

    def _hold_times(self, hold: list[dict], lift, over, down, p) -> list[float]:
        """The simulated robots' pull timing over the held path: lift, pull and lower, each with a smooth start
        and stop (:meth:`bedtask_drivers.sim.grasping.Grasping._pull_path`)."""
        mo = self.motion
        pos = np.array([self.kin.fk(q)[:3, 3] for q in hold])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        legs = np.array([np.linalg.norm(lift - p), np.linalg.norm(over - lift), np.linalg.norm(down - over)])
        legs = legs * (cum[-1] / max(legs.sum(), 1e-9))  # the sampled path's length, split as the legs
        durations = [max(0.25, legs[0] / mo.lift_speed), max(0.3, legs[1] / mo.pull_speed), mo.lower_time]
        edges = np.concatenate([[0.0], np.cumsum(legs)])
        times = []
        for c in cum:
            k = int(min(2, max(0, np.searchsorted(edges, c, side="right") - 1)))
            frac = (c - edges[k]) / max(legs[k], 1e-9)
            times.append(sum(durations[:k]) + durations[k] * float(_smoothstep_inverse(np.array(frac))))
        times = np.asarray(times)
        for i in range(1, len(times)):
            times[i] = max(times[i], times[i - 1] + 1e-3)
        return list(times)

    def _pull(self, plan: dict):
        """Lift, pull and lower while holding; stop the pull early on a taut blanket (the wrist's force), and
        lower from there.  The hand's opening is scheduled for the end of the motion where the gripper takes
        a start time (the HSR's hand trajectory), so the cloth is let go the moment the hand arrives.  Returns
        ``(stopped early, slipped, release point)``."""
        clients, names, dur = self._at_bed(plan["hold_q"], plan["hold_t"], plan, "pull")
        self._schedule_open(self._motion_start + dur - 0.05)
        gen = self._await(clients, names, dur, "pull", (0.4, 0.8), start=self._motion_start)
        stopped = False
        while True:
            try:
                step = next(gen)
            except StopIteration:
                break
            if not self._holding():
                gen.close()
                self._cancel_goals()
                return stopped, True, None
            if self._open_due is not None and self.t.now() >= self._open_due:
                # a gripper without a start time opens the moment the motion ends
                self._open_due = None
                self._scheduled_open = self._send(*self._open_goal())
            if not stopped and self._force() > self.motion.stop_force > 0:
                # stop at once (the taut blanket pulls harder while the hand moves on): cancel the pull, so the
                # controllers hold where they are, then lower from there, arm and base starting together
                gen.close()
                self._cancel_goals()
                stopped = True
                # the lowering starts where the arm holds: the joint state after the controllers have stopped, not
                # one heard while it still moved (a first point off the arm's position at time 0 is a jump)
                self._stopped(clients, names)
                q = self._q_in(plan["root"], fresh=False)
                here = self.kin.fk(q)[:3, 3]
                try:
                    path = self.kin.cartesian_path(q, [[here[0], here[1], plan["down_z"]]], step=0.04,
                                                   approach=plan["approach"], bounds=plan["bounds"])
                except TargetUnreachable:
                    self._cancel_goals()
                    break
                times = self._segment_times([q] + path, 1e3, self.motion.lower_time)  # as the simulated robots
                # the cloth is laid down here: the fingers may touch the blanket here too (and lift off it after)
                at = (np.linalg.inv(self.T_map_bed) @ plan["root"] @ np.append(here, 1.0))[:3]
                plan["touch"] = (*plan["touch"], at)
                clients, names, dur = self._at_bed([q] + path, list(times), plan, "lower")
                self._schedule_open(self._motion_start + dur - 0.05)
                gen = self._await(clients, names, dur, "lower", (0.75, 0.8), start=self._motion_start)
                continue
            yield step
        if not self._holding():
            return stopped, True, None
        return stopped, False, self._tool_in_bed()

    def _at_bed(self, qs: list[dict], times: list[float], plan: dict, phase: str):
        """:meth:`_send_motion` for a motion of the hand at the bed (holding the cloth, or just let go of it): an
        unsafe one is a :class:`DriverFault`, the robot stopped where it is (nothing is sent; the goals are
        cancelled and the gripper opened on the way out): no motion is known safe from there, so the operator
        takes over."""
        try:
            return self._send_motion(qs, times, plan["root"], phase, plan["touch"])
        except UnsafeMotion as exc:
            raise DriverFault(f"{exc} (the hand is at the bed: the robot is stopped there)") from None

    def _stopped(self, clients: list, names: list[str]) -> None:
        """Wait until the cancelled goals of ``clients`` have ended (the controllers hold), then for the joint state
        after that; a controller that does not end its goal within ``timeouts.sensor`` is a fault."""
        if self._dry is not None:
            return
        from .transport import _wait

        _wait(lambda: all(c.get_state() not in (PENDING, ACTIVE, PREEMPTING, RECALLING) for c in clients),
              self.iface.timeouts.sensor, f"{', '.join(names)}: the cancelled goal did not end", self.t)
        self._mark_state()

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
        self._send(self.grip, goal, self.iface.gripper_action)
        (result,) = yield from self._await([self.grip], [self.iface.gripper_action], 1.0, phase, progress)
        return bool(result.stalled) and self._holding()

    def _recover(self, plan: dict, side: Side, opened: bool = False):
        """Open the gripper (unless ``opened``), raise the hand, and take the arm (and the base) back to where
        the robot looks at the bed from ``side``."""
        mo, f = self.motion, self.facts
        if not opened:
            yield from self._open_gripper("open", (0.8, 0.85))
        root = plan["root"]
        q = self._q_in(root)
        up_pos = self.kin.fk(q)[:3, 3] + [0.0, 0.0, mo.retreat_height]
        try:
            up = self.kin.cartesian_path(q, [up_pos], step=0.05, approach=plan["approach"], bounds=plan["bounds"])
        except TargetUnreachable:
            up = []
        home = dict(up[-1] if up else q)
        home.update({k: v for k, v in f.observe_posture.items() if k in self.iface.arm_joints})
        if f.planar_base:
            T = np.linalg.inv(root) @ self._side_pose_map(side)
            home.update({"odom_x": float(T[0, 3]), "odom_y": float(T[1, 3]), "odom_t": math.atan2(T[1, 0], T[0, 0])})
        times = list(self._segment_times([q] + up, 0.25, 0.3)) if up else [0.0]
        try:  # (the fingers as they will be: open)
            free, t_free = self._free_route({**(up[-1] if up else q), **self._fingers_open()}, home, root, "retreat",
                                            plan["touch"])
        except UnsafeMotion as exc:
            raise DriverFault(f"{exc} (the hand is at the bed: the robot is stopped there)") from None
        times += [times[-1] + t for t in t_free[1:]]
        clients, names, dur = self._at_bed([q] + up + free[1:], times, plan, "retreat")
        yield from self._await(clients, names, dur, "retreat", (0.85, 0.95), start=self._motion_start)
        if not f.planar_base:
            yield from self._drive(self._side_pose_map(side), "drive out", (0.95, 0.98))
        yield from self._look("look")
        self._side = side
        self._settled = self._now()

    def _abort(self) -> None:
        """Cancel every goal (the controllers hold where they are) and open the gripper."""
        self._cancel_goals()
        self.release()

    def release(self) -> None:
        """Open the gripper now (a goal sent without waiting; safe at any time)."""
        try:
            client, goal, name = self._open_goal()
            if self._dry is not None:
                self._dry.send(client, goal, name, now=True)
            else:
                client.send_goal(goal)
        except Exception:  # noqa: BLE001 - releasing must never raise
            pass

    # -- sensing -------------------------------------------------------------------------------
    def _capture(self, rgb_topic: str, depth_topic: str, info_topic: str, newer_than: float | None):
        """A registered RGB-D pair newer than ``newer_than``: the newest colour image and the depth image whose
        stamp is nearest to it (within 50 ms), with intrinsics and the camera's frame."""
        m, to = self._msgs, self.iface.timeouts.sensor
        rgb_msg = self.t.wait_message(rgb_topic, m.Image, newer_than, to)
        stamp = rgb_msg.header.stamp.to_sec()
        depth_cache = self.t.latest(depth_topic, m.Image)

        def paired():
            best = min(depth_cache.messages(), key=lambda sm: abs(sm[0] - stamp), default=None)
            return best[1] if best is not None and abs(best[0] - stamp) <= 0.05 else None

        from .transport import _wait

        depth_msg = _wait(paired, to, f"no message on {depth_topic} stamped with the colour image", self.t)
        info = self.t.wait_message(info_topic, m.CameraInfo, None, to, keep=1)
        rgb = decode_image(rgb_msg, rgb_topic)
        depth = decode_image(depth_msg, depth_topic)
        intr = intrinsics_from_info(info)
        if rgb.shape[:2] != (intr.height, intr.width) or depth.shape != rgb.shape[:2]:
            raise DriverFault(f"{rgb_topic}: image {rgb.shape[1]}x{rgb.shape[0]} and depth {depth.shape[1]}x"
                              f"{depth.shape[0]} do not match {info_topic} ({intr.width}x{intr.height})")
        frame = rgb_msg.header.frame_id
        T_map_cam = self.t.transform(self.iface.map_frame, frame, stamp, to)
        T_bed_cam = np.linalg.inv(self.T_map_bed) @ T_map_cam
        pose = Pose(T_bed_cam[:3, 3].copy(), T_bed_cam[:3, :3].copy())
        return rgb, depth, intr, pose, {"stamp": stamp, "frame_id": frame}

    def observe(self) -> Observation:
        if self._side is None:
            raise DriverFault("the head camera is pointed at the bed only when the robot stands at a side")
        i = self.iface
        rgb, depth, intr, pose, info = self._capture(i.camera_rgb, i.camera_depth, i.camera_info, self._settled)
        obs = Observation(rgb=rgb, depth=depth, intrinsics=intr, camera_pose=pose, robot=self.name,
                          side=self._side, timestamp=self.robot_time, info=info)
        if self._dry is not None:
            self._dry.observed(obs)  # the picture of the next grasp's plan is drawn over it
        return obs

    def observe_top(self) -> Observation:
        if not self.top_ns:
            raise NoTopCamera(f"{self.robot}: no top-down camera configured (set run.drivers.{self.robot}.top_camera "
                              "or the /bedtask/top_camera parameter): coverage is not measured")
        ns = self.top_ns
        rgb, depth, intr, pose, info = self._capture(f"{ns}/rgb/image_raw", f"{ns}/depth/image_raw",
                                                     f"{ns}/rgb/camera_info", self._settled)
        info["camera"] = "top"
        return Observation(rgb=rgb, depth=depth, intrinsics=intr, camera_pose=pose, robot=self.name, side=None,
                           timestamp=self.robot_time, info=info)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._cancel_goals()
        self.t.close()


class HSR(RosManipulator):
    """The Toyota HSR over ROS 1 (driver ``hsr``)."""

    interface = HSR_INTERFACE
    robot = "hsr"
    reach_beyond_centre = 0.05
    #: GripperApplyEffort effort (N·m on the hand motor): about 8.6 N at the fingertips over hsrb_interface's
    #: 0.07 m moment arm
    default_grasp_effort = 0.6


class Fetch(RosManipulator):
    """The Fetch over ROS 1 (driver ``fetch``)."""

    interface = FETCH_INTERFACE
    robot = "fetch"
    reach_beyond_centre = 0.08
    look_at_y = -0.03
    #: GripperCommand max_effort (N): the fingers' squeeze.  Fleece between two finger pads (friction about 0.5
    #: each) holds about the squeeze itself, so 40 N holds a corner against five times the pull's ``stop_force``
    #: (8 N), at the low end of what code for the real Fetch commands (35-100 N): the stalled fingers are not
    #: driven at their full effort through the pull
    default_grasp_effort = 40.0


def _error_text(result) -> str:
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


class _Messages:
    """The message classes the drivers use, imported once ROS is importable."""

    def __init__(self) -> None:
        import bedtask_msgs.srv as bedtask_srv
        import control_msgs.msg as control
        import geometry_msgs.msg as geometry
        import move_base_msgs.msg as move_base
        import rospy
        import sensor_msgs.msg as sensor
        import std_msgs.msg as std
        import tmc_control_msgs.msg as tmc
        import trajectory_msgs.msg as trajectory

        self.rospy = rospy
        self.FollowJointTrajectoryAction = control.FollowJointTrajectoryAction
        self.FollowJointTrajectoryGoal = control.FollowJointTrajectoryGoal
        self.GripperCommandAction = control.GripperCommandAction
        self.GripperCommandGoal = control.GripperCommandGoal
        self.GripperApplyEffortAction = tmc.GripperApplyEffortAction
        self.GripperApplyEffortGoal = tmc.GripperApplyEffortGoal
        self.WrenchStamped = geometry.WrenchStamped
        self.MoveBaseAction = move_base.MoveBaseAction
        self.MoveBaseGoal = move_base.MoveBaseGoal
        self.CameraInfo, self.Image, self.JointState = sensor.CameraInfo, sensor.Image, sensor.JointState
        self.Empty = std.Empty
        self.JointTrajectory, self.JointTrajectoryPoint = trajectory.JointTrajectory, trajectory.JointTrajectoryPoint
        self.ResetWorld = bedtask_srv.ResetWorld


def _messages() -> _Messages:
    return _Messages()


__all__ = ["FETCH_INTERFACE", "HSR", "HSR_INTERFACE", "Fetch", "Motion", "RosManipulator",
           "decode_image", "intrinsics_from_info"]
