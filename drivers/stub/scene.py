"""The stub's synthetic scene: the floor, the bed as a box and the blanket as a slab, ray-cast per pixel
(:func:`render_scene`), and where its cameras stand."""

from __future__ import annotations

import functools

import numpy as np

from bedtask.types import BedGeometry, CameraIntrinsics, Pose

#: Colours (RGB) of the synthetic scene.
SHEET_RGB = (30, 40, 110)
BED_SIDE_RGB = (20, 27, 75)
BLANKET_RGB = (235, 235, 225)
FLOOR_RGB = (128, 128, 128)

#: Thickness of the blanket slab above the bed top, metres.
BLANKET_THICKNESS = 0.01

#: Head camera: this far back from the robot's long edge, at this height, looking at the bed top's centre.
#: (The near half of the bed top lies inside the frame, so the image checker can read it.)
HEAD_CAMERA_BACK = 0.6
HEAD_CAMERA_HEIGHT = 1.2
#: Top-down camera: this far above the bed top's centre, looking straight down.
TOP_CAMERA_ABOVE = 2.0
CAMERA_FOVY_DEG = 45.0

_LABEL_FLOOR, _LABEL_SHEET, _LABEL_BED_SIDE, _LABEL_BLANKET = 0, 1, 2, 3
_COLOURS = np.array([FLOOR_RGB, SHEET_RGB, BED_SIDE_RGB, BLANKET_RGB], dtype=np.uint8)


def _ray_box(origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ray parameter where rays ``origin + t * dirs`` (..., 3) enter the box [lo, hi]; ``inf`` on a miss."""
    tmin = np.full(dirs.shape[:-1], -np.inf)
    tmax = np.full(dirs.shape[:-1], np.inf)
    for i in range(3):
        d = dirs[..., i]
        parallel = np.abs(d) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo[i] - origin[i]) / d
            t2 = (hi[i] - origin[i]) / d
        inside = bool(lo[i] <= origin[i] <= hi[i])
        ta = np.where(parallel, -np.inf if inside else np.inf, np.minimum(t1, t2))
        tb = np.where(parallel, np.inf if inside else -np.inf, np.maximum(t1, t2))
        tmin = np.maximum(tmin, ta)
        tmax = np.minimum(tmax, tb)
    hit = (tmax >= tmin) & (tmin > 0)
    return np.where(hit, tmin, np.inf)


def render_scene(bed: BedGeometry, coverage: float, intrinsics: CameraIntrinsics,
                 pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the stub's scene: ``(rgb uint8 HxWx3, depth float32 HxW)``.

    Depth is the distance along the optical axis (0 where a ray hits nothing).
    The scene is the floor ``z = 0``, the bed box ``[-L/2, L/2] x [-W/2, W/2] x
    [0, H]`` and a blanket slab of :data:`BLANKET_THICKNESS` on its top from the
    head ``x = -L/2`` to ``x = -L/2 + coverage * L``.
    """
    h, w = intrinsics.height, intrinsics.width
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays_cam = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                         np.ones_like(u)], axis=-1)
    dirs = rays_cam @ pose.rotation.T  # optical z = 1, so the ray parameter is the depth
    eye = np.asarray(pose.position, float)

    hx, hy, top = bed.length / 2, bed.width / 2, bed.height
    dz = dirs[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dz < -1e-12, -eye[2] / dz, np.inf) if eye[2] > 0 else np.full(dz.shape, np.inf)
    t_bed = _ray_box(eye, dirs, np.array([-hx, -hy, 0.0]), np.array([hx, hy, top]))
    if coverage > 0:
        x_edge = -hx + coverage * bed.length
        t_blanket = _ray_box(eye, dirs, np.array([-hx, -hy, top]), np.array([x_edge, hy, top + BLANKET_THICKNESS]))
    else:
        t_blanket = np.full(dz.shape, np.inf)

    t = np.stack([t_floor, t_bed, t_blanket])
    which = np.argmin(t, axis=0)
    depth = np.min(t, axis=0)
    hit_z = eye[2] + depth * dz
    label = np.select(
        [which == 2, (which == 1) & (hit_z >= top - 1e-6), which == 1],
        [_LABEL_BLANKET, _LABEL_SHEET, _LABEL_BED_SIDE], default=_LABEL_FLOOR)
    rgb = _COLOURS[label]
    missed = ~np.isfinite(depth)
    rgb[missed] = 0
    depth = np.where(missed, 0.0, depth).astype(np.float32)
    return np.ascontiguousarray(rgb), depth


@functools.lru_cache(maxsize=64)
def cached_render(bed: BedGeometry, coverage: float, intrinsics: CameraIntrinsics, position: tuple,
                   rotation: tuple) -> tuple[np.ndarray, np.ndarray]:
    """:func:`render_scene`, shared by all stub drivers (its arrays are read-only: callers copy them)."""
    pose = Pose(np.array(position), np.array(rotation).reshape(3, 3))
    rgb, depth = render_scene(bed, coverage, intrinsics, pose)
    rgb.flags.writeable = False
    depth.flags.writeable = False
    return rgb, depth
