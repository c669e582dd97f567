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
from .manipulator import ActionHandle, Manipulator, wait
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
from .version import __version__ as __version__

#: The run API (:mod:`bedtask.run.api`), imported when first used (it brings py_trees and the behaviours).
_RUN_API = ("Attempt", "Rollout", "RunReport", "run_tree")


def __getattr__(name: str):
    if name in _RUN_API:
        from .run import api

        return getattr(api, name)
    if name == "check_driver":  # the testing kit's (bedtask.testing.conformance), imported when first used
        from .testing.conformance import check_driver

        return check_driver
    raise AttributeError(f"module 'bedtask' has no attribute {name!r}")


__all__ = [
    "ActionFeedback", "ActionHandle", "Attempt", "Rollout", "RunReport", "run_tree",
    "ActionState", "BedGeometry", "BedtaskError", "CameraIntrinsics",
    "ConfigError", "DriverError", "DriverFault", "DriverTimeout", "GraspMissed", "GraspResult", "GraspSlipped",
    "InvalidTarget", "Manipulator", "Observation", "PickPoint", "Pose", "Side", "TargetUnreachable",
    "check_driver", "wait",
]
