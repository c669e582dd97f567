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

This module holds the class, its construction, its robot time and the robot's
measured state; its parts, one concept each, are mixed in: sending and awaiting
goals (:mod:`~bedtask_drivers.ros.goals`), planned and checked motions
(:mod:`~bedtask_drivers.ros.moves`), the grasp-pull and its
:class:`~bedtask_drivers.ros.grasp.GraspPlan` (:mod:`~bedtask_drivers.ros.grasp`),
the gripper (:mod:`~bedtask_drivers.ros.gripper`), the cameras
(:mod:`~bedtask_drivers.ros.perception`), resets and the operator
(:mod:`~bedtask_drivers.ros.episode`).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from bedtask.errors import ConfigError, DriverError
from bedtask.learning.bags import intrinsics_from_info
from bedtask.manipulator import OPERATOR, ActionHandle, Manipulator
from bedtask.types import BedGeometry, Side

from .episode import Episode
from .following import prismatic_joints
from .goals import Goals
from .grasp import GraspPullAction
from .gripper import Gripper
from .messages import Messages
from .motion import limits_from_urdf
from .moves import Moves
from .perception import Perception, decode_image
from .robots import FETCH_INTERFACE, HSR_INTERFACE, RobotInterface
from .settings import Motion, bed_pose_matrix
from .transport import Transport, wait_until


class RosManipulator(Perception, Episode, Moves, GraspPullAction, Gripper, Goals, Manipulator):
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
        from .bodies import ROBOT_KINEMATICS

        self.name = self.robot
        self.iface = self.interface.with_overrides(ros)
        self.motion = Motion.from_params(self.robot, motion)
        self.grasp_effort = float(self.motion.grasp_effort if self.motion.grasp_effort is not None
                                  else self.default_grasp_effort)
        self.facts = ROBOT_KINEMATICS[self.robot]
        self.standoff = float(standoff if standoff is not None else self.facts.observe_standoff)
        self.t = Transport(f"driver {self.robot!r}", node_name, self.iface.timeouts.connect)
        self.T_map_bed = bed_pose_matrix(bed_pose if bed_pose is not None else self.t.param("/bedtask/bed_pose"),
                                         self.robot)
        self.urdf_source, urdf_xml = self._urdf(urdf)
        self._build_models(urdf_xml)
        self._msgs = Messages()
        self._init_state(urdf_xml)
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
        self._connect()
        self._subscribe()

    def _build_models(self, urdf_xml: str) -> None:
        """The robot's models from its description: kinematics, joint limits, the collision check and the
        free-space planner."""
        from .collision import CollisionChecker  # Pinocchio, coal and OMPL: imported once a driver is built
        from .planning import VIAS, FreeSpacePlanner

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

    def _init_state(self, urdf_xml: str) -> None:
        """The driver's bookkeeping before its first action: no side, no robot time, no goal running."""
        self._side: Side | None = None
        self._robot_time = 0.0
        self._action_start: float | None = None
        self._settled = 0.0
        self._fresh = 0.0
        self._motion_start = 0.0
        self._scheduled_open = None
        self._open_due: float | None = None
        self._released = False  # a release has been sent since the hand last closed (Gripper.release)
        self._goals: list = []
        #: the last goal sent on each client, and the ROS time it was sent at (for the path tolerance)
        self._sent: dict[int, tuple[object, float]] = {}
        self._prismatic = prismatic_joints(urdf_xml)
        self._closed = False

    def _connect(self) -> None:
        """The action clients of the arm, head, base, ``move_base`` and gripper, each connected (a controller
        that does not answer within ``timeouts.connect`` is a fault)."""
        m, i, connect = self._msgs, self.iface, self.iface.timeouts.connect
        self.arm = self.t.action_client(i.arm_action, m.FollowJointTrajectoryAction, connect)
        self.head = self.t.action_client(i.head_action, m.FollowJointTrajectoryAction, connect)
        self.move_base = self.t.action_client(i.move_base_action, m.MoveBaseAction, connect)
        self.base = (self.t.action_client(i.base_trajectory_action, m.FollowJointTrajectoryAction, connect)
                     if self.facts.planar_base and i.base_trajectory_action else None)
        if i.gripper_kind == "apply_effort":
            self.grip = self.t.action_client(i.gripper_action, m.GripperApplyEffortAction, connect)
            self.grip_open = self.t.action_client(i.gripper_trajectory_action, m.FollowJointTrajectoryAction, connect)
        else:
            self.grip = self.t.action_client(i.gripper_action, m.GripperCommandAction, connect)
            self.grip_open = None

    def _subscribe(self) -> None:
        """Subscribe to the joint states, cameras, wrist wrench and operator topics now, and read the robot
        side's offers (the reset service, the top camera) once."""
        m = self._msgs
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

    def _mark_state(self) -> None:
        """After an action: wait for the next joint_states message, and take its stamp as the earliest time the
        robot's state may be read at (a simulator's clock runs ahead of this node's while it moves fast)."""
        cache = self.t.latest(self.iface.joint_states, self._msgs.JointState, keep=2)
        seen = cache.count
        wait_until(lambda: cache.count > seen, self.iface.timeouts.sensor,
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



__all__ = ["FETCH_INTERFACE", "HSR", "HSR_INTERFACE", "Fetch", "Motion", "RosManipulator",
           "decode_image", "intrinsics_from_info"]
