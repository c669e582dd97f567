"""The simulated bed: a MuJoCo world with the bed, a pinned blanket, a gripper and cameras.

This module knows nothing of robots or of the Manipulator interface
(``drivers.sim.robots`` presents it as one).  It offers:

* :meth:`BedWorld.toss` — the paper's initialisation: the blanket, fixed at the
  head end, is thrown onto the bed from a seed;
* :meth:`BedWorld.grasp_pull_steps` — grasp a pinch of cloth at a 3-D point, lift,
  pull along a path to a target, lower and release, as a generator of small
  physics steps (so a driver can run it non-blocking);
* :meth:`BedWorld.render` — RGB and ideal depth from any camera pose, and the
  fixed top-down camera;
* ground truth for tests and oracles: cloth vertices and triangles, the free
  corners, the geometric coverage.

Bed frame as in :mod:`bedtask.types`: origin on the floor under the bed centre,
``x`` from head (-L/2) to foot (+L/2), ``y`` from the bottom side to the top side.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

from bedtask.errors import DriverFault, GraspMissed, GraspSlipped  # noqa: E402
from bedtask.geometry import look_at  # noqa: E402
from bedtask.types import BedGeometry, CameraIntrinsics, Pose, Side  # noqa: E402

from .blankets import BlanketPreset, get_blanket  # noqa: E402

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


#: Converts an optical camera frame (x right, y down, z forward) to MuJoCo's (x right, y up, -z forward).
_OPTICAL_TO_MJ = np.diag([1.0, -1.0, -1.0])

#: Colours (RGB 0-255) of the scene.
SHEET_RGB = (22, 32, 92)
FLOOR_RGB = (150, 140, 125)
FRAME_RGB = (120, 85, 55)


@dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings.  ``dt`` and ``iterations`` trade accuracy for speed (docs/performance.md)."""

    dt: float = 0.02
    iterations: int = 25
    solver: str = "CG"
    #: settle time after a toss or a release, simulated seconds
    settle_time: float = 0.4
    #: ... and longer, while the cloth's vertices still move faster than this on average (m/s)
    rest_speed: float = 0.02
    #: pinch: at most this many cloth vertices, within this many grid spacings (rest shape) of the anchor
    pinch_vertices: int = 9
    pinch_radius: float = 1.5
    #: a grasp finds cloth if a vertex lies within this horizontal radius (m) of the gripper ...
    grasp_radius: float = 0.03
    #: ... and no lower than this below the commanded grasp height (m)
    grasp_depth_tolerance: float = 0.04
    #: equality softness of the pinch (MuJoCo solref time constant, s; at least 2 dt)
    pinch_solref: float = 0.04
    #: ... and its impedance (MuJoCo solimp d0, d_width, width): near 1 holds the pinched cloth close to
    #: the fingers under load, as real fingers do (MuJoCo's default 0.9 0.95 let it lag 12 cm; docs/comparison.md)
    pinch_solimp: tuple[float, float, float] = (0.99, 0.999, 0.001)
    #: sliding friction of the bottom sheet (MuJoCo takes the larger of two touching geoms' values, so
    #: cloth on sheet slides with max(this, the blanket's friction), cloth on cloth with the blanket's own)
    sheet_friction: float = 0.5
    #: the mattress's top edges are rounded with this radius (m), like a real mattress's
    mattress_edge_radius: float = 0.02
    #: collision radius (half thickness) of the cloth, m
    cloth_radius: float = 0.004
    #: the fixed top-down coverage camera: height above the bed top (m) and vertical field of view (deg)
    top_camera_height: float = 2.6
    top_camera_fovy: float = 19.0


@dataclass(frozen=True)
class GraspModel:
    """How grasps fail.  Probabilities are per grasp; forces in newtons.

    Defaults are set to be realistic for a parallel-jaw gripper pinching a
    blanket from above (the HSR's own rate was not published; the authors'
    code re-grasped after misses detected by image similarity).
    """

    #: chance that the fingers close on cloth but fail to hold it
    miss_prob: float = 0.04
    #: chance that the cloth slips out at a random moment of the pull
    slip_prob: float = 0.06
    #: the pinch slips when the pull force exceeds this (friction limit of the fingers)
    max_hold_force: float = 12.0
    #: like the HSR, stop pulling early when the force exceeds this (blanket taut) ...
    stop_force: float = 9.0
    #: ... lift height above the grasp point during the pull (m) and pull speed (m/s)
    lift_height: float = 0.07
    pull_speed: float = 0.45
    enabled: bool = True


@dataclass
class PullTrace:
    """What happened during one grasp-pull (for results and debugging)."""

    grasp_point: np.ndarray
    target: np.ndarray
    pinched: list[int] = field(default_factory=list)
    release_point: np.ndarray | None = None
    max_force: float = 0.0
    slipped: bool = False
    stopped_by_force: bool = False
    sim_time: float = 0.0


def _texture_png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


class BedWorld:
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

    # ------------------------------------------------------------------ model
    def _xml(self) -> str:
        b, p, bed = self.blanket, self.physics, self.bed
        nx, ny = b.count
        L, W, H = bed.length, bed.width, bed.height  # noqa: N806
        r = p.mattress_edge_radius
        blen, _ = b.size
        # the blanket's head row is pinned (tucked) just behind the head edge of the mattress
        cx = -L / 2 - 0.005 + blen / 2
        n_eq = p.pinch_vertices
        first_free = ny  # vertex ny is the first unpinned one (row ix = 1)
        eqs = "\n".join(
            f'<connect name="pinch{k}" body1="gripper" body2="cloth_{first_free + k}" anchor="0 0 0" '
            f'active="false" solref="{p.pinch_solref} 1" solimp="{" ".join(str(x) for x in p.pinch_solimp)}"/>'
            for k in range(n_eq))
        mu = f"{p.sheet_friction} 0.005 0.0001"
        sheet, floor, frame = (" ".join(f"{c / 255:.3f}" for c in rgb) for rgb in (SHEET_RGB, FLOOR_RGB, FRAME_RGB))
        return f"""
<mujoco model="bedtask-bed">
  <compiler autolimits="true"/>
  <option timestep="{p.dt}" integrator="discrete" solver="{p.solver}" iterations="{p.iterations}"
          tolerance="1e-6" gravity="0 0 -9.81"/>
  <statistic extent="1" center="0 0 0.45"/>
  <visual>
    <map znear="0.1" zfar="6"/>
    <global offwidth="{self.width}" offheight="{self.height}"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="blanket_tex" type="2d" file="blanket.png"/>
    <material name="blanket_mat" texture="blanket_tex" specular="0.05" shininess="0.1"/>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="{floor}" rgb2="{floor}" mark="none"
             width="64" height="64"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="8 8" rgba="1 1 1 1" specular="0"/>
    <material name="sheet_mat" rgba="{sheet} 1" specular="0.02" shininess="0.05"/>
    <material name="frame_mat" rgba="{frame} 1" specular="0.1"/>
  </asset>
  <default>
    <default class="sheet"><geom material="sheet_mat" friction="{mu}"/></default>
  </default>
  <worldbody>
    <light name="key" pos="0.6 -0.8 2.6" dir="-0.25 0.3 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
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
    <camera name="top" pos="0 0 {H + p.top_camera_height}" xyaxes="1 0 0 0 1 0" fovy="{p.top_camera_fovy}"/>
    <body name="gripper" mocap="true" pos="0 -3 1.5">
      <geom name="palm" type="box" size="0.012 0.035 0.02" pos="0 0 0.05" contype="0" conaffinity="0"
            group="3" rgba="0.25 0.25 0.27 1"/>
      <geom name="finger_l" type="box" size="0.006 0.008 0.03" pos="0 0.022 0.0" contype="0" conaffinity="0"
            group="3" rgba="0.6 0.6 0.62 1"/>
      <geom name="finger_r" type="box" size="0.006 0.008 0.03" pos="0 -0.022 0.0" contype="0" conaffinity="0"
            group="3" rgba="0.6 0.6 0.62 1"/>
    </body>
    <flexcomp name="cloth" type="grid" dim="2" count="{nx} {ny} 1" spacing="{b.spacing} {b.spacing} {b.spacing}"
              pos="{cx} 0 {H + 0.006}" mass="{b.mass}" radius="{p.cloth_radius}" material="blanket_mat">
      <contact selfcollide="auto" condim="3" solref="0.01 1" friction="{b.friction}"/>
      <elasticity young="{b.young}" poisson="{b.poisson}" thickness="{b.thickness}" elastic2d="both"
                  damping="{b.damping}"/>
      <pin gridrange="0 0 0 {ny - 1}"/>
    </flexcomp>
  </worldbody>
  <equality>{eqs}</equality>
</mujoco>"""

    def _build(self) -> None:
        assets = {"blanket.png": _texture_png(self.blanket.texture())}
        self.model = mujoco.MjModel.from_xml_string(self._xml(), assets)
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

    # ------------------------------------------------------------- state
    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return float(self.data.time)

    def vertices(self) -> np.ndarray:
        """Cloth vertex positions in the bed frame, shape (N, 3) (a copy)."""
        return self.data.flexvert_xpos.reshape(-1, 3).copy()

    def corner_positions(self) -> np.ndarray:
        """The two free corners, (bottom-side corner, top-side corner), shape (2, 3)."""
        v = self.data.flexvert_xpos.reshape(-1, 3)
        return v[list(self.free_corners)].copy()

    def pinned_positions(self) -> np.ndarray:
        """Positions of the pinned head-row vertices, shape (ny, 3)."""
        return self.data.flexvert_xpos.reshape(-1, 3)[self.pinned].copy()

    def mean_speed(self) -> float:
        """Mean speed of the cloth's free vertices (m/s): near zero when the cloth is at rest."""
        return float(np.linalg.norm(self.data.qvel.reshape(-1, 3), axis=1).mean())

    def coverage(self) -> float:
        """Geometric ground-truth coverage of the bed top by the cloth mesh (0-1)."""
        from bedtask.coverage import mesh_coverage

        return mesh_coverage(self.vertices(), self.triangles, self.bed)

    def coverages(self) -> dict[str, float]:
        """Ground-truth coverage of the whole top and of each half, from one rasterisation:
        ``{"total", "bottom", "top"}``."""
        from bedtask.coverage import coverage_of_sides

        return coverage_of_sides(self.vertices(), self.triangles, self.bed)

    def side_coverage(self, side: Side) -> float:
        """Ground-truth coverage of the half of the bed top on ``side``."""
        from bedtask.coverage import side_coverage

        return side_coverage(self.vertices(), self.triangles, self.bed, side)

    def get_state(self) -> dict:
        """A snapshot that :meth:`set_state` restores exactly."""
        d = self.data
        return {"qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "time": float(d.time),
                "mocap_pos": d.mocap_pos.copy(), "eq_active": d.eq_active.copy(),
                "qacc_warmstart": d.qacc_warmstart.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot from :meth:`get_state`."""
        d = self.data
        d.qpos[:] = state["qpos"]
        d.qvel[:] = state["qvel"]
        d.time = state["time"]
        d.mocap_pos[:] = state["mocap_pos"]
        d.eq_active[:] = state["eq_active"]
        d.qacc_warmstart[:] = state["qacc_warmstart"]
        mujoco.mj_forward(self.model, d)

    def reset_flat(self) -> None:
        """The blanket lying flat over the bed, at rest (full coverage)."""
        mujoco.mj_resetData(self.model, self.data)
        self._release_all()
        self.data.mocap_pos[self.gripper_mocap] = self.park
        mujoco.mj_forward(self.model, self.data)
        self._check_finite("reset")

    # ------------------------------------------------------------- physics
    def _step(self, n: int = 1) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        self._check_finite("step")

    def _check_finite(self, where: str) -> None:
        if not np.all(np.isfinite(self.data.qpos)):
            raise DriverFault(f"simulation diverged during {where} (non-finite state); reset the world")

    def _settle_steps(self, seconds: float | None = None, until_still: bool = True):
        """Step for at least ``seconds`` and, if ``until_still``, on (up to 3x as long) until the
        cloth is still; yields the number of steps taken after each one."""
        seconds = self.physics.settle_time if seconds is None else seconds
        dt = self.model.opt.timestep
        n_min = max(1, int(round(seconds / dt)))
        for i in range(3 * n_min if until_still else n_min):
            self._step()
            yield i + 1
            if i + 1 >= n_min and self.mean_speed() < self.physics.rest_speed:
                return

    def settle(self, seconds: float | None = None, until_still: bool = True) -> None:
        """Let the cloth come to rest: at least ``seconds`` of simulated time, longer while it still moves."""
        for _ in self._settle_steps(seconds, until_still):
            pass

    def _release_all(self) -> None:
        for e in self.pinch_eq:
            self.data.eq_active[e] = 0

    def _pinch(self, anchor: int) -> list[int]:
        """Vertices to hold: the anchor and its material neighbours (rest-shape distance)."""
        p = self.physics
        rest = self.rest
        dist = np.linalg.norm(rest - rest[anchor], axis=1) / self.blanket.spacing
        cand = np.where((dist <= p.pinch_radius + 1e-6) & ~self.pinned)[0]
        cand = cand[np.argsort(dist[cand], kind="stable")][: p.pinch_vertices]
        return [int(c) for c in cand]

    def _attach(self, verts: list[int]) -> None:
        m, d = self.model, self.data
        g = d.mocap_pos[self.gripper_mocap]
        pos = d.flexvert_xpos.reshape(-1, 3)
        for e, v in zip(self.pinch_eq, verts, strict=False):
            m.eq_obj2id[e] = self.vert_body[v]
            m.eq_data[e, :3] = pos[v] - g
            m.eq_data[e, 3:6] = 0.0
            d.eq_active[e] = 1

    def _pinch_force(self) -> float:
        """Magnitude of the net force the gripper exerts on the cloth (the 'wrist force')."""
        d = self.data
        rows = (d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        if not np.any(rows):
            return 0.0
        ids = d.efc_id[rows]
        f = d.efc_force[rows]
        sel = np.isin(ids, self.pinch_eq)
        if not np.any(sel):
            return 0.0
        f = f[sel].reshape(-1, 3)
        return float(np.linalg.norm(f.sum(axis=0)))

    def find_cloth(self, point: np.ndarray) -> int | None:
        """The top-most cloth vertex a gripper descending to ``point`` closes on, or ``None``."""
        p = self.physics
        v = self.data.flexvert_xpos.reshape(-1, 3)
        horiz = np.linalg.norm(v[:, :2] - point[:2], axis=1)
        ok = (horiz <= p.grasp_radius) & (v[:, 2] >= point[2] - p.grasp_depth_tolerance)
        if not np.any(ok):
            return None
        idx = np.where(ok)[0]
        # the fingers meet the top layer first; among near-equal heights prefer the closest
        top = v[idx, 2].max()
        layer = idx[v[idx, 2] >= top - 0.012]
        best = layer[np.argmin(horiz[layer])]
        if self.pinned[best]:
            free = idx[~self.pinned[idx]]
            if free.size == 0:
                return None
            best = free[np.argmin(horiz[free])]
        return int(best)

    def grasp_pull_steps(self, grasp_point: np.ndarray, target: np.ndarray, rng: np.random.Generator,
                         steps_per_yield: int = 5):
        """Grasp at ``grasp_point``, pull to ``target``, release: a generator of physics chunks.

        Yields ``(phase, progress)`` after every ``steps_per_yield`` physics steps
        and returns a :class:`PullTrace`.  Raises :class:`GraspMissed` (no cloth
        under the gripper, or the fingers failed to hold) before moving any
        cloth, and :class:`GraspSlipped` when the cloth leaves the gripper
        during the pull (the cloth then settles where it fell).
        """
        g, d = self.grasp, self.data
        dt = self.model.opt.timestep
        grasp_point = np.asarray(grasp_point, float)
        target = np.asarray(target, float)
        trace = PullTrace(grasp_point.copy(), target.copy())
        t_start = self.time

        # rolls of the dice, drawn up front so the sequence of draws never depends on the outcome
        u_miss, u_slip, u_slip_at = rng.random(3)

        anchor = self.find_cloth(grasp_point)
        if anchor is None:
            raise GraspMissed(
                f"no cloth under the gripper at ({grasp_point[0]:.3f}, {grasp_point[1]:.3f}, "
                f"{grasp_point[2]:.3f}) m")
        if g.enabled and u_miss < g.miss_prob:
            raise GraspMissed("the fingers closed but did not pinch the cloth")
        verts = self._pinch(anchor)
        trace.pinched = verts
        v = d.flexvert_xpos.reshape(-1, 3)
        start = v[verts].mean(axis=0)
        start[2] = max(start[2], grasp_point[2]) + 0.005
        d.mocap_pos[self.gripper_mocap] = start
        mujoco.mj_forward(self.model, d)
        self._attach(verts)

        lift_z = max(start[2], target[2]) + g.lift_height
        up = np.array([start[0], start[1], lift_z])
        over = np.array([target[0], target[1], lift_z])
        down = np.array([target[0], target[1], target[2] + 0.01])
        pull_len = float(np.linalg.norm(over - up))
        segments = [
            ("lift", start, up, max(0.25, (lift_z - start[2]) / 0.25)),
            ("pull", up, over, max(0.3, pull_len / g.pull_speed)),
            ("lower", over, down, 0.2),
        ]
        n_settle = max(1, int(round(self.physics.settle_time / dt)))
        total = sum(s[3] for s in segments) + n_settle * dt
        slip_at = (segments[0][3] + u_slip_at * segments[1][3]) if (g.enabled and u_slip < g.slip_prob) else None
        elapsed, k, slipped = 0.0, 0, False
        for phase, a, b, dur in segments:
            n = max(1, int(round(dur / dt)))
            for i in range(1, n + 1):
                s = i / n
                s = s * s * (3 - 2 * s)  # smooth start and stop
                d.mocap_pos[self.gripper_mocap] = a + (b - a) * s
                self._step()
                elapsed += dt
                force = self._pinch_force()
                trace.max_force = max(trace.max_force, force)
                if g.enabled and (force > g.max_hold_force or (slip_at is not None and elapsed >= slip_at)):
                    slipped = True
                    break
                if g.enabled and phase == "pull" and force > g.stop_force:
                    trace.stopped_by_force = True
                    break
                k += 1
                if k % steps_per_yield == 0:
                    yield phase, min(0.99, elapsed / total)
            if slipped:
                break
            if trace.stopped_by_force and phase == "pull":
                # lower where we stopped
                here = d.mocap_pos[self.gripper_mocap].copy()
                segments[2] = ("lower", here, np.array([here[0], here[1], target[2] + 0.01]), 0.2)
                continue

        trace.release_point = v[verts].mean(axis=0).copy()
        self._release_all()
        d.mocap_pos[self.gripper_mocap] = d.mocap_pos[self.gripper_mocap] + [0, 0, 0.15]
        # settle in chunks so a driver stays responsive
        for i in self._settle_steps():
            if i % steps_per_yield == 0:
                yield "settle", min(0.99, max(elapsed / total, 1.0 - max(0, n_settle - i) * dt / total))
        d.mocap_pos[self.gripper_mocap] = self.park
        mujoco.mj_kinematics(self.model, d)
        trace.sim_time = self.time - t_start
        trace.slipped = slipped
        if slipped:
            raise GraspSlipped(
                f"the cloth slipped out of the gripper {trace.max_force:.1f} N into the pull; released at "
                f"({trace.release_point[0]:.3f}, {trace.release_point[1]:.3f})")
        return trace

    def abort_grasp(self, settle: bool = True) -> None:
        """Open the gripper at once, park it and let the cloth fall (used when an action is cancelled)."""
        held = bool(np.any(self.data.eq_active[self.pinch_eq]))
        self._release_all()
        self.data.mocap_pos[self.gripper_mocap] = self.park
        if held and settle:
            self.settle()
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------- toss
    def toss(self, rng: np.random.Generator) -> None:
        """Throw the blanket onto the bed, like the authors' supervisors did.

        Starting from the blanket lying flat, twice: grab a random point of its
        free (foot) half, lift it, throw it towards the head end with a random
        sideways component, let go; then let it settle.  The coverage this
        leaves spans roughly 20-80 %.
        """
        self.reset_flat()
        d = self.data
        dt = self.model.opt.timestep
        L = self.bed.length  # noqa: N806
        n_throws = 2
        for throw in range(n_throws):
            v = d.flexvert_xpos.reshape(-1, 3)
            free = np.where(~self.pinned & (self.grid_ix >= self.nx // 2))[0]
            anchor = int(rng.choice(free))
            verts = self._pinch(anchor)
            start = v[verts].mean(axis=0)
            d.mocap_pos[self.gripper_mocap] = start
            mujoco.mj_forward(self.model, d)
            self._attach(verts)
            lift = np.array([start[0], start[1], self.bed.height + rng.uniform(0.30, 0.55)])
            reach = rng.uniform(0.25, 0.95) * L if throw == 0 else rng.uniform(0.0, 0.7) * L
            side = rng.uniform(-0.35, 0.35)
            end = np.array([np.clip(start[0] - reach, -L / 2 + 0.05, L / 2),
                            np.clip(start[1] + side, -0.45, 0.45),
                            self.bed.height + rng.uniform(0.05, 0.25)])
            t_lift, t_throw = rng.uniform(0.35, 0.6), rng.uniform(0.3, 0.6)
            for a, b, dur in ((start, lift, t_lift), (lift, end, t_throw)):
                n = max(1, int(round(dur / dt)))
                for i in range(1, n + 1):
                    s = i / n
                    d.mocap_pos[self.gripper_mocap] = a + (b - a) * (s * s * (3 - 2 * s))
                    self._step()
            self._release_all()
            d.mocap_pos[self.gripper_mocap] = self.park
            if throw < n_throws - 1:
                self.settle(0.5, until_still=False)  # the supervisor throws again as it lands
            else:
                self.settle(0.8)
        self._check_finite("toss")

    # ------------------------------------------------------------- cameras
    @property
    def renderer(self) -> mujoco.Renderer:
        """The (lazily created, reused) offscreen renderer."""
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            except Exception as exc:  # noqa: BLE001
                raise DriverFault(
                    f"cannot create a MuJoCo renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}; "
                    "install libegl1 libegl-mesa0 libgl1-mesa-dri (see README)") from exc
        return self._renderer

    def top_camera(self) -> tuple[CameraIntrinsics, Pose]:
        """Intrinsics and pose (bed frame, optical convention) of the fixed top-down camera."""
        m = self.model
        intr = CameraIntrinsics.from_fovy(self.width, self.height, float(m.cam_fovy[self.top_cam]))
        pos = self.data.cam_xpos[self.top_cam].copy()
        rot = self.data.cam_xmat[self.top_cam].reshape(3, 3) @ _OPTICAL_TO_MJ
        return intr, Pose(pos, rot)

    def set_head_camera(self, pose: Pose, fovy_deg: float) -> None:
        """Place the movable head camera (a robot's) at ``pose`` (optical convention)."""
        m = self.model
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (pose.rotation @ _OPTICAL_TO_MJ).reshape(-1))
        m.cam_pos[self.head_cam] = pose.position
        m.cam_quat[self.head_cam] = quat
        m.cam_fovy[self.head_cam] = fovy_deg
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_camlight(m, self.data)

    def render(self, camera: str = "head", depth: bool = True, rgb: bool = True,
               show_gripper: bool = False) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Ideal RGB (uint8) and depth (float32 metres along the optical axis) from ``camera``."""
        r = self.renderer
        opt = self._scene_option
        opt.geomgroup[3] = 1 if show_gripper else 0  # group 3: the gripper (a robot retracts it to look)
        cam = self.head_cam if camera == "head" else self.top_cam
        out_rgb = out_depth = None
        r.update_scene(self.data, camera=cam, scene_option=opt)
        if rgb and depth and self._single_pass_ok(r):
            return self._render_rgbd(r)
        if rgb:
            out_rgb = r.render().copy()
        if depth:
            r.enable_depth_rendering()
            out_depth = r.render().astype(np.float32)
            r.disable_depth_rendering()
        return out_rgb, out_depth

    @staticmethod
    def _single_pass_ok(r) -> bool:
        return all(hasattr(r, a) for a in ("_rect", "_scene", "_mjr_context", "_gl_context"))

    def _render_rgbd(self, r) -> tuple[np.ndarray, np.ndarray]:
        """Colour and depth from one render pass (half the cost of ``Renderer.render`` twice).

        Reads both buffers after one ``mjr_render`` and undoes MuJoCo's reversed-Z
        perspective mapping exactly like ``mujoco.Renderer`` does for depth.
        """
        h, w = self.height, self.width
        rgb = np.empty((h, w, 3), np.uint8)
        zbuf = np.empty((h, w), np.float32)
        if r._gl_context:
            r._gl_context.make_current()
        mujoco.mjr_render(r._rect, r._scene, r._mjr_context)
        mujoco.mjr_readPixels(rgb, zbuf, r._rect, r._mjr_context)
        extent = self.model.stat.extent
        znear = np.float32(self.model.vis.map.znear * extent)
        zfar = np.float32(self.model.vis.map.zfar * extent)
        c = -(zfar + znear) / (zfar - znear)
        dd = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c = np.float32(-0.5) * c - np.float32(0.5)
        dd = np.float32(-0.5) * dd
        depth = (dd / (zbuf.astype(np.float64) + c)).astype(np.float32)
        if r._gl_context:
            rgb, depth = rgb[::-1], depth[::-1]
        return np.ascontiguousarray(rgb), np.ascontiguousarray(depth)

    def close(self) -> None:
        """Free the renderer (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def head_camera_pose(bed: BedGeometry, side: Side, height: float, standoff: float, look_at_y: float = 0.0,
                     offset: np.ndarray | None = None, yaw: float = 0.0) -> Pose:
    """Pose of a head camera standing ``standoff`` m out from ``side``'s long edge at ``height`` m,
    looking at the bed centre line (shifted by ``look_at_y`` towards the robot); ``offset``/``yaw``
    perturb the base (imperfect base motion)."""
    s = side.sign
    eye = np.array([0.0, s * (bed.width / 2 + standoff), height])
    tgt = np.array([0.0, s * look_at_y, bed.height])
    if offset is not None:
        eye = eye + offset
        tgt = tgt + np.array([offset[0], offset[1], 0.0])
    if yaw:
        c, sn = math.cos(yaw), math.sin(yaw)
        rel = tgt - eye
        tgt = eye + np.array([c * rel[0] - sn * rel[1], sn * rel[0] + c * rel[1], rel[2]])
    return look_at(eye, tgt)

