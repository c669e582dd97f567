"""Typed failures.  Drivers never fail silently: every failure is one of these.

The hierarchy lets a behaviour tell an outcome of the task (the grasp missed,
the cloth slipped, the target is out of reach) from a fault of the robot.
"""

from __future__ import annotations


def clip(text: str, limit: int = 40) -> str:
    """``text`` cut to ``limit`` characters (an ellipsis marks the cut), for quoting values in one-line errors."""
    return text if len(text) <= limit else text[:limit - 1] + "…"


class BedtaskError(Exception):
    """Base of every error bedtask raises on purpose."""


class ConfigError(BedtaskError, ValueError):
    """A configuration value (YAML field, CLI option, preset name) is wrong."""


class DriverError(BedtaskError):
    """Base of the failures a driver reports for an action."""

    #: short machine-readable reason, recorded per attempt
    reason = "driver_error"


class InvalidTarget(DriverError, ValueError):
    """A point handed to the driver is not a finite 3-vector in the bed frame."""

    reason = "invalid_target"


class TargetUnreachable(DriverError):
    """The pick point or pull target lies outside the robot's workspace."""

    reason = "unreachable"


class UnsafeMotion(DriverError):
    """A planned motion would bring the robot into contact with the bed or with itself: it is not sent."""

    reason = "unsafe_motion"


class GraspMissed(DriverError):
    """The gripper closed on no cloth."""

    reason = "grasp_missed"


class GraspSlipped(DriverError):
    """The cloth slipped out of the gripper during the pull."""

    reason = "grasp_slipped"


class DriverFault(DriverError):
    """The robot itself failed (controller error, lost connection, ...)."""

    reason = "driver_fault"


class DriverTimeout(DriverFault):
    """An action did not finish within its time limit."""

    reason = "timeout"


class NoTopCamera(DriverError):
    """The robot has no top-down camera configured: coverage is not measured (the task goes on without it)."""

    reason = "no_top_camera"


class DriverConformanceError(BedtaskError, AssertionError):
    """``check_driver`` found the driver breaking the Manipulator contract."""
