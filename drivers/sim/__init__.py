"""The simulated world (MuJoCo bed, blanket, cameras) and the simulated HSR and Fetch.

``world`` is pure MuJoCo; ``robots`` presents it as a :class:`bedtask.manipulator.Manipulator`.
"""

from .blankets import BLANKETS, BlanketPreset, get_blanket
from .robots import FETCH, HSR, RobotSpec, SimFetch, SimHSR, SimRobot, TimeModel
from .sensor import DepthSensorModel
from .world import BedWorld, GraspModel, PhysicsConfig

__all__ = [
    "BLANKETS", "FETCH", "HSR", "BedWorld", "BlanketPreset", "DepthSensorModel", "GraspModel", "PhysicsConfig",
    "RobotSpec", "SimFetch", "SimHSR", "SimRobot", "TimeModel", "get_blanket",
]
