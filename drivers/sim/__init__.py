"""The simulated world (MuJoCo bed, blanket, cameras) and the simulated HSR and Fetch.

``world`` is pure MuJoCo (:class:`BedWorld`, assembled from ``scene``, ``cloth``, ``toss``, ``grasping`` and
``cameras``; its settings in ``config``); ``robots`` presents it as a :class:`bedtask.manipulator.Manipulator`;
``coverage`` is the simulator's ground-truth coverage from the cloth mesh.  Found by bedtask through the
``bedtask.drivers`` entry points ``sim-hsr`` and ``sim-fetch`` (MuJoCo comes with ``pip install 'bedtask[sim]'``).
"""

from .blankets import BLANKETS, BlanketPreset, get_blanket
from .robots import FETCH, HSR, RobotSpec, SimFetch, SimHSR, SimRobot, TimeModel
from .sensor import DepthSensorModel
from .world import BedWorld, GraspModel, PhysicsConfig

__all__ = [
    "BLANKETS", "FETCH", "HSR", "BedWorld", "BlanketPreset", "DepthSensorModel", "GraspModel", "PhysicsConfig",
    "RobotSpec", "SimFetch", "SimHSR", "SimRobot", "TimeModel", "get_blanket",
]
