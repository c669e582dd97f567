"""The robots' bodies as the ROS drivers need them: frames, joints, tool point, postures and stand-off distances.

:data:`ROBOT_KINEMATICS` holds one :class:`RobotKinematics` per robot (``hsr``, ``fetch``); the numbers in it come
from the URDFs and from the feasibility study recorded in its docstrings.  :meth:`RobotKinematics.kinematics`
builds the robot's :class:`~bedtask_drivers.ros.kinematics.Kinematics` (Pinocchio) over its URDF.
:func:`stand_to_bed` and :func:`bed_to_stand` map points between a side's stand frame and the bed frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .kinematics import PLANAR_JOINTS, URDF_DIR, Kinematics


@dataclass(frozen=True)
class RobotKinematics:
    """What the drivers need to know about one robot's body (from its URDF unless said otherwise).

    Distances and poses are given in the *stand frame* of a side of the bed: origin on the floor at the
    middle of that long edge, x into the bed (perpendicular to the edge), y to the left of a robot
    facing the bed, z up.  For the bottom side (y = -0.335 in the bed frame) a stand-frame point
    (u, v, z) is the bed-frame point (-v, u - 0.335, z).  A base pose is (-standoff, lateral, yaw):
    the base frame's origin ``standoff`` m out from the edge, ``lateral`` m to the left, yawed ``yaw``
    from facing the bed.  The planar base joints odom_x/odom_y/odom_t (HSR) are relative to the grasp
    stand: odom frame = the base at (-grasp_standoff, 0, 0) facing the bed."""

    name: str
    urdf_file: str
    base_frame: str
    tool_frame: str
    #: the tool point in ``tool_frame``: between the fingertips, where the cloth is pinched (m)
    tool_offset: tuple[float, float, float]
    #: the axis of ``tool_frame`` pointing out of the gripper; a top-down grasp puts it along ``approach``
    tool_axis: tuple[float, float, float]
    approach: tuple[float, float, float]
    arm_joints: tuple[str, ...]
    head_joints: tuple[str, ...]
    #: the optical frame of the head RGB-D camera (z forward, x right, y down) and the images' frame_id
    camera_frame: str
    image_frame: str
    gripper_joints: tuple[str, ...]
    planar_base: bool
    base_joints: tuple[str, ...]
    #: radius of the base's footprint (m) and the clearance kept to the bed (m)
    base_radius: float
    base_clearance: float
    #: observation stand: base pose (standoff, lateral, yaw) and joint values (head, lift, arm out of
    #: the head camera's view of the bed)
    observe_standoff: float
    observe_lateral: float
    observe_yaw: float
    observe_posture: Mapping[str, float]
    #: grasp stand (lateral 0, facing the bed) and the IK seed for grasps from it
    grasp_standoff: float
    grasp_posture: Mapping[str, float]
    #: bounds of the planar base joints during a grasp (odom frame = the grasp stand)
    base_bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    #: measured reach from the grasp stand: the largest distance past the bed's centre line (m; negative:
    #: short of it) where :meth:`Kinematics.ik` succeeds (5 mm, 10 deg) at every x along the bed, and
    #: at every |x| <= 0.30 m
    reach_beyond_centre: float = float("nan")
    reach_beyond_centre_middle: float = float("nan")
    notes: str = ""

    @property
    def urdf_path(self) -> Path:
        return URDF_DIR / self.urdf_file

    def urdf_xml(self) -> str:
        return self.urdf_path.read_text()

    @property
    def ik_joints(self) -> tuple[str, ...]:
        """The joints a grasp IK moves: the planar base (HSR) and the arm."""
        return tuple(self.base_joints) + tuple(self.arm_joints)

    def kinematics(self, urdf_xml: str | None = None) -> Kinematics:
        """A :class:`Kinematics` for this robot, over ``urdf_xml`` (e.g. ``/robot_description``) or the
        description shipped in ``drivers/ros/urdf``."""
        return Kinematics(urdf_xml if urdf_xml is not None else self.urdf_xml(), self.tool_frame,
                          self.tool_offset, self.ik_joints, planar_base=self.planar_base,
                          tool_axis=self.tool_axis)


HSR_KINEMATICS = RobotKinematics(
    name="hsr",
    urdf_file="hsrb.urdf",
    base_frame="base_footprint",
    tool_frame="hand_palm_link",
    # midpoint of hand_l/r_finger_tip_frame in hand_palm_link with the hand closed (hand_motor_joint 0,
    # fingertips 4 mm apart); open (hand_motor_joint 1.2) the midpoint is at z 0.049
    tool_offset=(0.0, 0.0, 0.0936),
    tool_axis=(0.0, 0.0, 1.0),          # hand_palm_link z points out of the palm, between the fingers
    approach=(0.0, 0.0, -1.0),
    arm_joints=("arm_lift_joint", "arm_flex_joint", "arm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"),
    head_joints=("head_pan_joint", "head_tilt_joint"),
    # head_rgbd_sensor_link is the URDF's Xtion frame, already in the optical convention;
    # head_rgbd_sensor_rgb_frame (the images' frame_id) is its identity child added in hsrb.urdf
    camera_frame="head_rgbd_sensor_rgb_frame",
    image_frame="head_rgbd_sensor_rgb_frame",
    gripper_joints=("hand_motor_joint",),
    planar_base=True,
    base_joints=PLANAR_JOINTS,
    base_radius=0.215,    # HSR-B body diameter 430 mm (Yamamoto et al., ROBOMECH J. 2019); not in the URDF
    base_clearance=0.02,
    # camera at 1.200 m, 0.600 m out from the edge, optical axis through the bed centre line on the top
    # (the simulated HSR's camera).  torso_lift = 0.5 * arm_lift puts the head; the base is turned 90 deg
    # to the left with the head panned back, so the arm (in front of the body, 0.078 m left of it) is
    # out of the camera's view of the bed; facing the bed, the raised arm stands in the image.
    observe_standoff=0.6924,
    observe_lateral=-0.0220,
    observe_yaw=math.pi / 2,
    observe_posture={"arm_lift_joint": 0.4604, "arm_flex_joint": 0.0, "arm_roll_joint": 0.0,
                     "wrist_flex_joint": -1.57, "wrist_roll_joint": 0.0,
                     "head_pan_joint": -math.pi / 2, "head_tilt_joint": -0.6760},
    grasp_standoff=0.6924,
    grasp_posture={"odom_x": 0.0, "odom_y": 0.0, "odom_t": 0.0, "arm_lift_joint": 0.3,
                   "arm_flex_joint": -1.57, "arm_roll_joint": 0.0, "wrist_flex_joint": -1.57,
                   "wrist_roll_joint": 0.0, "head_pan_joint": 0.0, "head_tilt_joint": -0.676},
    # odom_x <= standoff - (radius + clearance) keeps the base 0.235 m from the edge
    base_bounds={"odom_x": (-0.30, 0.6924 - 0.235), "odom_y": (-0.80, 0.80), "odom_t": (-math.pi / 2, math.pi / 2)},
    reach_beyond_centre=-0.065,
    reach_beyond_centre_middle=-0.065,
    notes="Top-down, the hand reaches ~0.50 m from the base centre (arm horizontal, 0.141 + 0.345 m), so with "
          "the base 0.235 m from the edge it reaches 0.255-0.275 m into the bed: up to 6-8 cm SHORT of the "
          "centre line, not 5 cm past it.  Every reachable grasp's pull to the foot corner is feasible.",
)

FETCH_KINEMATICS = RobotKinematics(
    name="fetch",
    urdf_file="fetch.urdf",
    base_frame="base_link",
    tool_frame="gripper_link",
    # gripper_link lies between the two finger pads (the fingers slide along its y axis from
    # y = +-0.015425 m); its x axis points out of the gripper
    tool_offset=(0.0, 0.0, 0.0),
    tool_axis=(1.0, 0.0, 0.0),
    approach=(0.0, 0.0, -1.0),
    arm_joints=("torso_lift_joint", "shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint",
                "elbow_flex_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint"),
    head_joints=("head_pan_joint", "head_tilt_joint"),
    camera_frame="head_camera_rgb_optical_frame",
    image_frame="head_camera_rgb_optical_frame",
    gripper_joints=("l_gripper_finger_joint", "r_gripper_finger_joint"),
    planar_base=False,
    base_joints=(),
    base_radius=0.30,     # fetch_navigation/config/costmap_common.yaml robot_radius; not in the URDF
    base_clearance=0.02,
    # camera at 1.300 m, 0.700 m out from the edge, looking at 0.03 m past the centre line (what the
    # simulated Fetch does on either side: look_at_y -0.03 times the side's sign); the arm tucked
    # (fetch_teleop tuck_arm.py's posture) is out of view
    observe_standoff=0.8658,
    observe_lateral=-0.0200,
    observe_yaw=0.0,
    observe_posture={"torso_lift_joint": 0.2783, "shoulder_pan_joint": 1.32, "shoulder_lift_joint": 1.40,
                     "upperarm_roll_joint": -0.2, "elbow_flex_joint": 1.72, "forearm_roll_joint": 0.0,
                     "wrist_flex_joint": 1.66, "wrist_roll_joint": 0.0,
                     "head_pan_joint": 0.0, "head_tilt_joint": 0.6736},
    # the base's edge 2 cm from the bed; the arm reaches over the bed, elbow up, gripper down
    grasp_standoff=0.32,
    grasp_posture={"torso_lift_joint": 0.0863, "shoulder_pan_joint": 0.0, "shoulder_lift_joint": -0.7953,
                   "upperarm_roll_joint": 0.0, "elbow_flex_joint": 1.9872, "forearm_roll_joint": 0.0,
                   "wrist_flex_joint": 0.3789, "wrist_roll_joint": 0.0,
                   "head_pan_joint": 0.0, "head_tilt_joint": 0.6736},
    reach_beyond_centre=0.025,
    reach_beyond_centre_middle=0.110,
    notes="From the grasp stand the near half is reachable top-down to 0.15 m past the centre line in the "
          "middle, 0.11 at |x| = 0.30, 0.065 at 0.40 and 0.03 at the bed's ends (|x| = 0.455): the 8 cm "
          "band past the centre line is reachable except within ~0.07 m of the head and foot ends.  "
          "Pulls to the foot corner: all but those from the near edge at z 0.60 with |x| in 0.26..0.33 "
          "towards the head (the arm folds and forearm_roll flips).  The observation stand (0.866 m) is "
          "0.55 m further out than the grasp stand: the base drives in to grasp.",
)

ROBOT_KINEMATICS: dict[str, RobotKinematics] = {"hsr": HSR_KINEMATICS, "fetch": FETCH_KINEMATICS}


def stand_to_bed(p_stand, side_sign: float, half_width: float = 0.335) -> np.ndarray:
    """A stand-frame point of the side with ``side_sign`` (-1 bottom, +1 top) in the bed frame."""
    u, v, z = np.asarray(p_stand, float)
    s = float(side_sign)
    return np.array([s * v, s * (half_width - u), z])


def bed_to_stand(p_bed, side_sign: float, half_width: float = 0.335) -> np.ndarray:
    """A bed-frame point in the stand frame of the side with ``side_sign`` (-1 bottom, +1 top)."""
    x, y, z = np.asarray(p_bed, float)
    s = float(side_sign)
    return np.array([half_width - s * y, s * x, z])
