"""The ROS interfaces of the Toyota HSR and the Fetch: topic, action and frame names, and how long things may take.

:class:`RobotInterface` holds everything a robot's ROS API is called.  The
defaults are what the robots ship with (HSR: ``hsrb_common`` controllers;
Fetch: ``fetch_bringup``); a lab with remapped topics overrides any of them
from the run's YAML (``run: drivers: hsr: {camera_rgb: /my/rgb, ...}``).

This module names things only: the kinematics are in :mod:`bedtask_drivers.ros.kinematics`
(the driver's) and :mod:`bedtask_drivers.ros.bridge.fk` (the simulator's).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from bedtask.errors import ConfigError

from .motion import DEFAULT_SPEED_SCALE, check_scale


@dataclass(frozen=True)
class Timeouts:
    """Wall-clock limits (s) after which a silent part of the robot is a :class:`~bedtask.errors.DriverFault`."""

    #: the master, an action server or a service answering at all
    connect: float = 10.0
    #: an image, camera_info, joint_states or tf newer than the request
    sensor: float = 5.0
    #: an action past its planned duration (plus this)
    action_slack: float = 20.0
    #: the operator preparing the bed at reset (no reset service)
    operator: float = 600.0


@dataclass(frozen=True)
class RobotInterface:
    """One robot's ROS names.  Every field can be overridden from YAML (see :meth:`with_overrides`)."""

    name: str
    #: FollowJointTrajectory of the arm (and, for the Fetch, the torso)
    arm_action: str
    arm_joints: tuple[str, ...]
    #: FollowJointTrajectory of the head (pan, tilt)
    head_action: str
    head_joints: tuple[str, ...]
    #: the gripper: ``apply_effort`` (HSR, tmc_control_msgs/GripperApplyEffort) or ``gripper_command``
    #: (Fetch, control_msgs/GripperCommand)
    gripper_kind: str
    gripper_action: str
    #: where the fingers' joint positions appear in joint_states (to tell a held cloth from empty fingers)
    finger_joints: tuple[str, ...]
    #: the finger joint position (rad or m, summed over finger_joints) below which the hand holds nothing
    finger_empty_below: float
    #: each finger joint's position open, closed on cloth, and closed on nothing (what the simulator reports)
    finger_open: float = 1.0
    finger_holding: float = 0.0
    finger_closed: float = 0.0
    #: move_base (``move_base_msgs/MoveBase``) for moves between sides
    move_base_action: str = "/move_base"
    #: a FollowJointTrajectory on the planar base's virtual joints for whole-body grasps (HSR), or ``""``
    base_trajectory_action: str = ""
    base_joints: tuple[str, ...] = ()
    #: the gripper's open/close FollowJointTrajectory (HSR's hand) for opening, or ``""``
    gripper_trajectory_action: str = ""
    #: the head RGB-D camera: registered colour, depth (16UC1 mm or 32FC1 m) and the colour camera_info
    camera_rgb: str = ""
    camera_depth: str = ""
    camera_info: str = ""
    joint_states: str = "/joint_states"
    #: a wrist force-torque sensor (geometry_msgs/WrenchStamped) for stopping a pull on a taut blanket, or ``""``
    wrist_wrench: str = ""
    #: the frames: the fixed world frame the bed's pose is given in, and the robot's base
    map_frame: str = "map"
    base_frame: str = "base_link"
    #: a top-down camera namespace (``<ns>/rgb/image_raw``, ``<ns>/depth/image_raw``, ``<ns>/rgb/camera_info``)
    #: for coverage; ``""`` reads the ``/bedtask/top_camera`` parameter, and none configured means no coverage
    top_camera: str = ""
    #: a ``bedtask_msgs/ResetWorld`` service that resets the bed from a seed (the simulator offers one);
    #: ``""`` reads the ``/bedtask/reset_service`` parameter; none: the operator resets the bed at a prompt
    reset_service: str = ""
    #: a ``std_msgs/Empty`` topic the operator publishes to when the bed is ready (besides Enter on a terminal)
    operator_ready: str = "/bedtask/operator_ready"
    #: every joint trajectory moves within this fraction, in (0, 1], of the URDF's velocity limits (and of
    #: :mod:`bedtask_drivers.ros.motion`'s acceleration limits): well below them by default, as labs run new code
    speed_scale: float = DEFAULT_SPEED_SCALE
    timeouts: Timeouts = field(default_factory=Timeouts)

    def with_overrides(self, params: dict | None) -> RobotInterface:
        """A copy with ``params`` (YAML values) replacing fields; an unknown name is a one-line ConfigError."""
        if not params:
            return self
        names = {f.name: f for f in dataclasses.fields(self)}
        changes = {}
        for key, value in params.items():
            if key not in names or key == "name":
                known = ", ".join(sorted(n for n in names if n != "name"))
                raise ConfigError(f"driver {self.name!r}: unknown ROS setting {key!r} (known: {known})")
            current = getattr(self, key)
            if key == "timeouts":
                if not isinstance(value, dict):
                    raise ConfigError(f"driver {self.name!r}: timeouts must be a mapping, got {value!r}")
                try:
                    value = dataclasses.replace(current, **{k: float(v) for k, v in value.items()})
                except (TypeError, ValueError) as exc:
                    raise ConfigError(f"driver {self.name!r}: timeouts: {exc}") from None
            elif isinstance(current, tuple):
                if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
                    raise ConfigError(f"driver {self.name!r}: {key} must be a list of names, got {value!r}")
                value = tuple(value)
            elif isinstance(current, float):
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ConfigError(f"driver {self.name!r}: {key} must be a number, got {value!r}")
                value = float(value)
            elif not isinstance(value, str):
                raise ConfigError(f"driver {self.name!r}: {key} must be a string, got {value!r}")
            changes[key] = value
        if "speed_scale" in changes:
            check_scale(changes["speed_scale"], self.name)
        if changes.get("gripper_kind", self.gripper_kind) not in ("apply_effort", "gripper_command"):
            raise ConfigError(f"driver {self.name!r}: gripper_kind must be apply_effort or gripper_command")
        return dataclasses.replace(self, **changes)


HSR_INTERFACE = RobotInterface(
    name="hsr",
    arm_action="/hsrb/arm_trajectory_controller/follow_joint_trajectory",
    arm_joints=("arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"),
    head_action="/hsrb/head_trajectory_controller/follow_joint_trajectory",
    head_joints=("head_pan_joint", "head_tilt_joint"),
    gripper_kind="apply_effort",
    gripper_action="/hsrb/gripper_controller/grasp",
    gripper_trajectory_action="/hsrb/gripper_controller/follow_joint_trajectory",
    finger_joints=("hand_motor_joint",),
    finger_empty_below=-0.1,
    finger_open=1.2,
    finger_holding=0.0,
    finger_closed=-0.3,
    base_trajectory_action="/hsrb/omni_base_controller/follow_joint_trajectory",
    base_joints=("odom_x", "odom_y", "odom_t"),
    move_base_action="/move_base/move",
    camera_rgb="/hsrb/head_rgbd_sensor/rgb/image_rect_color",
    camera_depth="/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw",
    camera_info="/hsrb/head_rgbd_sensor/rgb/camera_info",
    joint_states="/hsrb/joint_states",
    wrist_wrench="/hsrb/wrist_wrench/compensated",
    base_frame="base_footprint",
)

FETCH_INTERFACE = RobotInterface(
    name="fetch",
    arm_action="/arm_with_torso_controller/follow_joint_trajectory",
    arm_joints=("torso_lift_joint", "shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint",
                "elbow_flex_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"),
    head_action="/head_controller/follow_joint_trajectory",
    head_joints=("head_pan_joint", "head_tilt_joint"),
    gripper_kind="gripper_command",
    gripper_action="/gripper_controller/gripper_action",
    finger_joints=("l_gripper_finger_joint", "r_gripper_finger_joint"),
    finger_empty_below=0.003,
    finger_open=0.05,
    finger_holding=0.004,
    finger_closed=0.0,
    move_base_action="/move_base",
    camera_rgb="/head_camera/rgb/image_raw",
    camera_depth="/head_camera/depth_registered/image_raw",
    camera_info="/head_camera/rgb/camera_info",
    joint_states="/joint_states",
    base_frame="base_link",
)

INTERFACES = {"hsr": HSR_INTERFACE, "fetch": FETCH_INTERFACE}
