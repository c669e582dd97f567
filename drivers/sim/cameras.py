"""Cameras and rendering: the movable head camera, the fixed top-down camera, RGB and ideal depth.

Poses are in the bed frame, in the optical convention of :mod:`bedtask.types`
(x right, y down, z forward); :func:`head_camera_pose` places a robot's head
camera at a long side of the bed.  :class:`UndersideLayer` draws the sheet
pinned beneath a blanket (teal's white one) on the blanket's underside.
"""

from __future__ import annotations

import math
import os

import numpy as np

from bedtask.errors import DriverFault
from bedtask.geometry import look_at
from bedtask.types import BedGeometry, CameraIntrinsics, Pose, Side

from .mujoco_gl import mujoco

#: Converts an optical camera frame (x right, y down, z forward) to MuJoCo's (x right, y up, -z forward).
_OPTICAL_TO_MJ = np.diag([1.0, -1.0, -1.0])


class UndersideLayer:
    """The thin sheet pinned beneath a blanket, drawn on the blanket's underside and edge (render only).

    MuJoCo draws a 2-D flex as a shell of thickness ``2 * radius``: per triangle a top face and a bottom
    face, plus side faces along the boundary, all in one material.  After each ``mjv_updateScene`` this
    regroups the shell's faces, top faces first, then bottom and side faces, and draws the first group
    with the blanket's material and the second with the sheet's (:data:`~bedtask_drivers.sim.scene.UNDERSIDE_MATERIAL`)
    as a second "material slice" of the same flex, MuJoCo's mechanism for multi-material flexes.  The
    triangles are the same, so depth and physics are the blanket's alone, and the cost is a copy of
    the face arrays (~0.1 ms).  The faces are classified once, on the flat blanket at rest: bottom
    faces point down, side faces sideways.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, matid: int, flex: int = 0) -> None:
        scn = mujoco.MjvScene(model, maxgeom=model.ngeom + 16)
        mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(),
                               mujoco.mjtCatBit.mjCAT_ALL, scn)
        adr, n = int(scn.flexfaceadr[flex]), int(scn.flexfaceused[flex])
        nz = scn.flexnormal[9 * adr: 9 * (adr + n)].reshape(n, 3, 3)[:, :, 2].mean(axis=1)
        top = np.flatnonzero(nz > 0.5)
        rest = np.flatnonzero(nz <= 0.5)  # bottom (nz ~ -1) and side (nz ~ 0) faces
        if top.size == 0 or top.size * 2 > n:
            raise DriverFault(f"cannot find the blanket's top faces to draw its underside ({top.size} of {n})")
        self.flex, self.nface, self.ntop = flex, n, int(top.size)
        self.order = np.concatenate([top, rest])
        self.matid = matid
        self.texid = int(model.mat_texid[matid, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
        self.rgba = model.mat_rgba[matid].copy()
        self.look = {"emission": float(model.mat_emission[matid]), "specular": float(model.mat_specular[matid]),
                     "shininess": float(model.mat_shininess[matid]),
                     "reflectance": float(model.mat_reflectance[matid]),
                     "texuniform": int(model.mat_texuniform[matid])}
        self.texrepeat = model.mat_texrepeat[matid].copy()

    _GEOM_FIELDS = ("type", "objtype", "objid", "category", "segid", "texcoord", "castshadow", "modelrbound",
                    "camdist", "transparent")
    _GEOM_ARRAYS = ("size", "pos", "mat")

    def apply(self, scn: mujoco.MjvScene) -> None:
        """Split the blanket's flex geom in ``scn`` (just updated) into top faces and underside faces."""
        f = self.flex
        geoms = [i for i in range(scn.ngeom) if scn.geoms[i].objtype == mujoco.mjtObj.mjOBJ_FLEX
                 and scn.geoms[i].objid == f]
        if not geoms:
            return  # the blanket is hidden
        adr, n = int(scn.flexfaceadr[f]), int(scn.flexfaceused[f])
        if n != self.nface or len(geoms) != 1 or scn.ngeom >= scn.maxgeom:
            raise DriverFault(f"the blanket's shell has {n} faces in {len(geoms)} geoms, not the "
                              f"{self.nface} in one that its underside was made for")
        for arr, k in ((scn.flexface, 9), (scn.flexnormal, 9), (scn.flextexcoord, 6)):
            faces = arr[k * adr: k * (adr + n)].reshape(n, k)
            faces[:] = faces[self.order]
        top = scn.geoms[geoms[0]]
        under = scn.geoms[scn.ngeom]
        for name in self._GEOM_FIELDS:
            setattr(under, name, getattr(top, name))
        for name in self._GEOM_ARRAYS:
            getattr(under, name)[:] = getattr(top, name)
        for name, value in self.look.items():
            setattr(under, name, value)
        under.matid, under.texid = self.matid, self.texid
        under.rgba[:], under.texrepeat[:] = self.rgba, self.texrepeat
        under.label = ""
        # material slices of one flex: (radius, first face, face count), numbered by dataid
        top.dataid, top.size[1], top.size[2] = 0, 0, self.ntop
        under.dataid, under.size[1], under.size[2] = 1, self.ntop, n - self.ntop
        scn.ngeom += 1


class Cameras:
    """The world's two cameras and its offscreen renderer (a part of :class:`~bedtask_drivers.sim.world.BedWorld`)."""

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
        if rgb and self.underside is not None:
            self.underside.apply(r.scene)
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
