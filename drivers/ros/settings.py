"""The settings of the ``hsr`` and ``fetch`` drivers: how the arm moves (:class:`Motion`) and where the bed is.

Both come from the run's configuration (``run: drivers: hsr: {motion: ..., bed_pose: ...}``), each a
:class:`~bedtask.errors.ConfigError` naming the setting when it is wrong.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from bedtask.errors import ConfigError

from .transport import planar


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


def bed_pose_matrix(value, robot: str) -> np.ndarray:
    """The bed's pose in the map frame (4x4) from ``bed_pose`` ``[x, y, yaw]``; unset or malformed: a
    :class:`~bedtask.errors.ConfigError` saying how to set it."""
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
