"""The simulated bed: a MuJoCo world with the bed, a pinned blanket, a gripper and cameras.

This module knows nothing of robots or of the Manipulator interface
(``bedtask_drivers.sim.robots`` presents it as one).  :class:`BedWorld` is assembled
from one part per concept, each in its own module:

* :mod:`~bedtask_drivers.sim.scene` — the MJCF model it compiles;
* :mod:`~bedtask_drivers.sim.cloth` — ground truth for tests and oracles (cloth
  vertices and triangles, the free corners, the geometric coverage), state
  snapshots, stepping and settling;
* :mod:`~bedtask_drivers.sim.toss` — :meth:`BedWorld.toss`, the paper's initialisation:
  the blanket, fixed at the head end, is thrown onto the bed from a seed;
* :mod:`~bedtask_drivers.sim.grasping` — :meth:`BedWorld.grasp_pull_steps`: grasp a pinch
  of cloth at a 3-D point, lift, pull along a path to a target, lower and
  release, as a generator of small physics steps (so a driver can run it
  non-blocking);
* :mod:`~bedtask_drivers.sim.cameras` — :meth:`BedWorld.render`: RGB and ideal depth from
  any camera pose, and the fixed top-down camera; the white sheet under the teal
  blanket (:class:`~bedtask_drivers.sim.cameras.UndersideLayer`, render only).

Bed frame as in :mod:`bedtask.types`: origin on the floor under the bed centre,
``x`` from head (-L/2) to foot (+L/2), ``y`` from the bottom side to the top side.
"""

from __future__ import annotations

import warnings

import numpy as np

from bedtask.types import BedGeometry

from .blankets import BlanketPreset, get_blanket
from .cameras import Cameras, UndersideLayer, head_camera_pose
from .cloth import ClothPhysics
from .config import GraspModel, PhysicsConfig
from .grasping import Grasping, PullTrace
from .mujoco_gl import mujoco
from .scene import FLOOR_RGB, FRAME_RGB, SHEET_RGB, UNDERSIDE_MATERIAL, scene_assets, scene_xml
from .toss import Toss

#: The MuJoCo the world was calibrated with and every dataset collected with (pinned in pyproject.toml).
#: Another version steps the cloth differently: 4.1.0 tosses the blanket elsewhere from the same seed.
CALIBRATED_MUJOCO = "4.0.1"


def check_mujoco_version(version: str | None = None) -> bool:
    """Warn (once per call site) when the running MuJoCo is not :data:`CALIBRATED_MUJOCO`; True when it is."""
    version = mujoco.__version__ if version is None else version
    if version == CALIBRATED_MUJOCO:
        return True
    warnings.warn(f"MuJoCo {version} is not the {CALIBRATED_MUJOCO} bedtask's simulation was calibrated with: "
                  "the same seeds will toss and pull the blanket differently, so coverages, datasets and the "
                  "figures in docs/ will not reproduce (bash scripts/setup.sh installs the pinned version)",
                  RuntimeWarning, stacklevel=3)
    return False


class BedWorld(ClothPhysics, Toss, Grasping, Cameras):
    """The MuJoCo bed-making world.  Deterministic: the same calls give the same states.

    Parameters
    ----------
    blanket:
        a preset name (``white``, ``yb``, ``teal``) or a :class:`BlanketPreset`.
    bed:
        the bed's size (default: the paper's quarter-scale bed).
    physics, grasp:
        simulation and grasp-failure settings.
    """

    def __init__(self, blanket: str | BlanketPreset = "white", bed: BedGeometry | None = None,
                 physics: PhysicsConfig | None = None, grasp: GraspModel | None = None,
                 width: int = 640, height: int = 480) -> None:
        check_mujoco_version()
        self.blanket = get_blanket(blanket)
        self.bed = bed or BedGeometry()
        self.physics = physics or PhysicsConfig()
        self.grasp = grasp or GraspModel()
        self.width, self.height = width, height
        self._build()
        self._renderer: mujoco.Renderer | None = None
        self._scene_option = mujoco.MjvOption()

    def _xml(self) -> str:
        """The MJCF model of this world (:func:`bedtask_drivers.sim.scene.scene_xml`)."""
        return scene_xml(self.blanket, self.bed, self.physics, self.width, self.height)

    def _build(self) -> None:
        """Compile the model and look up what the parts use: the cloth's grid, pinch, gripper and cameras."""
        self.model = mujoco.MjModel.from_xml_string(self._xml(), scene_assets(self.blanket))
        self.data = mujoco.MjData(self.model)
        m = self.model
        nx, ny = self.blanket.count
        self.nx, self.ny = nx, ny
        vb = m.flex_vertbodyid[m.flex_vertadr[0]: m.flex_vertadr[0] + m.flex_vertnum[0]]
        self.vert_body = vb.copy()
        self.pinned = vb == 0
        idx = np.arange(nx * ny)
        self.grid_ix, self.grid_iy = idx // ny, idx % ny
        elem = m.flex_elem[m.flex_elemdataadr[0]: m.flex_elemdataadr[0] + 3 * m.flex_elemnum[0]]
        self.triangles = elem.reshape(-1, 3).copy()
        self.free_corners = (int((nx - 1) * ny), int((nx - 1) * ny + ny - 1))  # (bottom-side, top-side)
        self.pinch_eq = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"pinch{k}")
                         for k in range(self.physics.pinch_vertices)]
        self.gripper_mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "gripper")]
        self.head_cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "head")
        self.top_cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top")
        self.park = np.array([0.0, -3.0, 1.5])
        mujoco.mj_forward(m, self.data)
        self.rest = self.vertices().copy()
        #: the sheet beneath the blanket, drawn on its underside (None: the blanket has none)
        self.underside = None
        if self.blanket.underside_rgb is not None:
            mat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, UNDERSIDE_MATERIAL)
            self.underside = UndersideLayer(m, self.data, mat)


__all__ = [
    "CALIBRATED_MUJOCO", "FLOOR_RGB", "FRAME_RGB", "SHEET_RGB", "BedWorld", "GraspModel", "PhysicsConfig",
    "PullTrace", "check_mujoco_version", "head_camera_pose",
]
