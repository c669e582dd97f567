"""The MuJoCo scene of the simulated bed, as MJCF: the bed, the pinned blanket, a gripper, lights, cameras.

:func:`scene_xml` writes the model that :class:`~bedtask_drivers.sim.world.BedWorld`
compiles, with the textures of :func:`scene_assets`.  Bed frame as in
:mod:`bedtask.types`: origin on the floor under the bed centre, ``x`` from head
(-L/2) to foot (+L/2), ``y`` from the bottom side to the top side.
"""

from __future__ import annotations

import numpy as np

from bedtask.types import BedGeometry

from .blankets import BlanketPreset
from .config import PhysicsConfig

#: Colours (RGB 0-255) of the scene.
SHEET_RGB = (22, 32, 92)
FLOOR_RGB = (150, 140, 125)
FRAME_RGB = (120, 85, 55)

#: The material of the sheet beneath the blanket (a preset's ``underside_rgb``), when it has one.
UNDERSIDE_MATERIAL = "blanket_underside_mat"


def texture_png(img: np.ndarray) -> bytes:
    """An RGB image as PNG bytes (a MuJoCo texture asset)."""
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def scene_assets(blanket: BlanketPreset) -> dict[str, bytes]:
    """The files :func:`scene_xml` names: the blanket's texture (and its underside's, if it has one)."""
    assets = {"blanket.png": texture_png(blanket.texture())}
    under = blanket.underside_texture()
    if under is not None:
        assets["blanket_underside.png"] = texture_png(under)
    return assets


def _rgb(rgb: tuple[int, int, int]) -> str:
    return " ".join(f"{c / 255:.3f}" for c in rgb)


def _underside_xml(blanket: BlanketPreset) -> str:
    """The underside sheet's texture and material (render only:
    :class:`~bedtask_drivers.sim.cameras.UndersideLayer`)."""
    if blanket.underside_rgb is None:
        return ""
    return f"""    <texture name="blanket_underside_tex" type="2d" file="blanket_underside.png"/>
    <material name="{UNDERSIDE_MATERIAL}" texture="blanket_underside_tex" specular="0.05" shininess="0.1"/>
"""


def _header_xml(blanket: BlanketPreset, physics: PhysicsConfig, width: int, height: int) -> str:
    """Compiler, solver options, rendering settings, textures and materials."""
    p = physics
    mu = f"{p.sheet_friction} 0.005 0.0001"
    return f"""
<mujoco model="bedtask-bed">
  <compiler autolimits="true"/>
  <option timestep="{p.dt}" integrator="discrete" solver="{p.solver}" iterations="{p.iterations}"
          tolerance="1e-6" gravity="0 0 -9.81"/>
  <statistic extent="1" center="0 0 0.45"/>
  <visual>
    <map znear="0.1" zfar="6"/>
    <global offwidth="{width}" offheight="{height}"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="blanket_tex" type="2d" file="blanket.png"/>
    <material name="blanket_mat" texture="blanket_tex" specular="0.05" shininess="0.1"/>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="{_rgb(FLOOR_RGB)}" rgb2="{_rgb(FLOOR_RGB)}" mark="none"
             width="64" height="64"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="8 8" rgba="1 1 1 1" specular="0"/>
    <material name="sheet_mat" rgba="{_rgb(SHEET_RGB)} 1" specular="0.02" shininess="0.05"/>
    <material name="frame_mat" rgba="{_rgb(FRAME_RGB)} 1" specular="0.1"/>
{_underside_xml(blanket)}  </asset>
  <default>
    <default class="sheet"><geom material="sheet_mat" friction="{mu}"/></default>
  </default>
"""


def _bed_xml(bed: BedGeometry, physics: PhysicsConfig) -> str:
    """Lights, floor, the mattress with rounded top edges, head- and footboard, the two cameras."""
    L, W, H = bed.length, bed.width, bed.height  # noqa: N806
    r = physics.mattress_edge_radius
    return f"""    <light name="key" pos="0.6 -0.8 2.6" dir="-0.25 0.3 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <light name="fill" pos="-0.8 0.9 2.4" dir="0.3 -0.3 -1" diffuse="0.25 0.25 0.25" castshadow="false"/>
    <geom name="floor" type="plane" size="4 4 0.1" material="floor_mat"/>
    <geom name="mattress" type="box" pos="0 0 {(H - r) / 2}" size="{L / 2} {W / 2} {(H - r) / 2}"
          class="sheet"/>
    <geom name="mattress_top" type="box" pos="0 0 {H / 2}" size="{L / 2 - r} {W / 2 - r} {H / 2}"
          class="sheet"/>
    <geom name="rim_bottom" type="capsule" fromto="{-L / 2 + r} {-W / 2 + r} {H - r} {L / 2 - r} {-W / 2 + r} {H - r}"
          size="{r}" class="sheet"/>
    <geom name="rim_top" type="capsule" fromto="{-L / 2 + r} {W / 2 - r} {H - r} {L / 2 - r} {W / 2 - r} {H - r}"
          size="{r}" class="sheet"/>
    <geom name="rim_foot" type="capsule" fromto="{L / 2 - r} {-W / 2 + r} {H - r} {L / 2 - r} {W / 2 - r} {H - r}"
          size="{r}" class="sheet"/>
    <geom name="rim_head" type="capsule" fromto="{-L / 2 + r} {-W / 2 + r} {H - r} {-L / 2 + r} {W / 2 - r} {H - r}"
          size="{r}" class="sheet"/>
    <geom name="headboard" type="box" pos="{-L / 2 - 0.02} 0 {H / 2 + 0.12}"
          size="0.02 {W / 2 + 0.02} {H / 2 + 0.12}" material="frame_mat"/>
    <geom name="footboard" type="box" pos="{L / 2 + 0.02} 0 {H / 2 - 0.05}"
          size="0.02 {W / 2 + 0.02} {H / 2 - 0.05}" material="frame_mat"/>
    <camera name="head" pos="0 -1.2 1.1" xyaxes="1 0 0 0 0.5 0.87" fovy="45"/>
    <camera name="top" pos="0 0 {H + physics.top_camera_height}" xyaxes="1 0 0 0 1 0" fovy="{physics.top_camera_fovy}"/>
"""


#: The gripper: a mocap body (moved by setting its position), invisible to the cloth, in geom group 3.
_GRIPPER_XML = """    <body name="gripper" mocap="true" pos="0 -3 1.5">
      <geom name="palm" type="box" size="0.012 0.035 0.02" pos="0 0 0.05" contype="0" conaffinity="0"
            group="3" rgba="0.25 0.25 0.27 1"/>
      <geom name="finger_l" type="box" size="0.006 0.008 0.03" pos="0 0.022 0.0" contype="0" conaffinity="0"
            group="3" rgba="0.6 0.6 0.62 1"/>
      <geom name="finger_r" type="box" size="0.006 0.008 0.03" pos="0 -0.022 0.0" contype="0" conaffinity="0"
            group="3" rgba="0.6 0.6 0.62 1"/>
    </body>
"""


def _pin_xml(ny: int, physics: PhysicsConfig) -> str:
    """The blanket's pinned head end (:attr:`~bedtask_drivers.sim.config.PhysicsConfig.head_pin`): its whole head row,
    or its two head corners only."""
    if physics.head_pin == "corners":
        return f'<pin id="0 {ny - 1}"/>'
    return f'<pin gridrange="0 0 0 {ny - 1}"/>'


def _cloth_xml(blanket: BlanketPreset, bed: BedGeometry, physics: PhysicsConfig) -> str:
    """The blanket: a flex grid lying flat on the bed, its head row pinned (tucked) just behind the head edge."""
    b = blanket
    nx, ny = b.count
    blen, _ = b.size
    cx = -bed.length / 2 - 0.005 + blen / 2
    spacing = f"{b.spacing} {b.spacing} {b.spacing}"
    return f"""    <flexcomp name="cloth" type="grid" dim="2" count="{nx} {ny} 1" spacing="{spacing}"
              pos="{cx} 0 {bed.height + 0.006}" mass="{b.mass}" radius="{physics.cloth_radius}" material="blanket_mat">
      <contact selfcollide="auto" condim="3" solref="0.01 1" friction="{b.friction}"/>
      <elasticity young="{b.young}" poisson="{b.poisson}" thickness="{b.thickness}" elastic2d="both"
                  damping="{b.damping}"/>
      {_pin_xml(ny, physics)}
    </flexcomp>
"""


def _pinch_xml(blanket: BlanketPreset, physics: PhysicsConfig) -> str:
    """The pinch: ``pinch_vertices`` inactive gripper-to-cloth connections, re-targeted at each grasp."""
    p = physics
    first_free = blanket.count[1]  # vertex ny is the first unpinned one (row ix = 1)
    return "\n".join(
        f'<connect name="pinch{k}" body1="gripper" body2="cloth_{first_free + k}" anchor="0 0 0" '
        f'active="false" solref="{p.pinch_solref} 1" solimp="{" ".join(str(x) for x in p.pinch_solimp)}"/>'
        for k in range(p.pinch_vertices))


def scene_xml(blanket: BlanketPreset, bed: BedGeometry, physics: PhysicsConfig, width: int, height: int) -> str:
    """The whole MJCF model; offscreen rendering at ``width`` x ``height`` pixels."""
    return (_header_xml(blanket, physics, width, height)
            + "  <worldbody>\n"
            + _bed_xml(bed, physics) + _GRIPPER_XML + _cloth_xml(blanket, bed, physics)
            + "  </worldbody>\n"
            + f"  <equality>{_pinch_xml(blanket, physics)}</equality>\n"
            + "</mujoco>")
