"""bedtask: robot bed-making with pick points on fabric (Seita et al., ISRR 2019)."""

from .errors import (
    BedtaskError,
    ConfigError,
    DriverError,
    DriverFault,
    DriverTimeout,
    GraspMissed,
    GraspSlipped,
    InvalidTarget,
    TargetUnreachable,
)
from .manipulator import ActionHandle, Manipulator, check_driver, wait
from .types import (
    ActionFeedback,
    ActionState,
    BedGeometry,
    CameraIntrinsics,
    GraspResult,
    Observation,
    PickPoint,
    Pose,
    Side,
)

__version__ = "0.1.0"

__all__ = [
    "ActionFeedback", "ActionHandle", "ActionState", "BedGeometry", "BedtaskError", "CameraIntrinsics",
    "ConfigError", "DriverError", "DriverFault", "DriverTimeout", "GraspMissed", "GraspResult", "GraspSlipped",
    "InvalidTarget", "Manipulator", "Observation", "PickPoint", "Pose", "Side", "TargetUnreachable",
    "check_driver", "wait",
]
