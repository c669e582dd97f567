"""Camera geometry and the robot's workspace, independent of any driver.

* :func:`project` / :func:`deproject_pixel` convert between bed-frame points and
  pixels for a pinhole camera whose pose is given in the bed frame.
* :func:`grasp_point_from_depth` is the paper's rule for turning a pick point
  into a 3-D grasp point: the mean valid depth in a window of +-10 px around it
  (of the surface seen at the pixel).
* :class:`Workspace` is the reachable region of a robot standing at one side:
  the half of the bed nearest to it (the paper's assumption), grown by a margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InvalidTarget, TargetUnreachable
from .types import BedGeometry, CameraIntrinsics, Observation, Pose, Side


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> Pose:
    """Pose of an optical-frame camera (x right, y down, z forward) at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    if np.linalg.norm(z) < 1e-12:
        raise ValueError(f"look_at: eye and target are the same point {eye.tolist()}")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    for alt in ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0]):  # looking straight along ``up``: pick any right vector
        if np.linalg.norm(x) >= 1e-9:
            break
        x = np.cross(z, alt)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Pose(eye, np.stack([x, y, z], axis=1))


def project(points: np.ndarray, intrinsics: CameraIntrinsics, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Project bed-frame points (..., 3) to pixels.

    Returns ``(uv, z)``: pixel coordinates (..., 2) and the depth along the
    optical axis (..., ); points behind the camera get ``z <= 0``.
    """
    pc = pose.inverse_transform(np.asarray(points, float))
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * pc[..., 0] / z + intrinsics.cx
        v = intrinsics.fy * pc[..., 1] / z + intrinsics.cy
    return np.stack([u, v], axis=-1), z


def deproject_pixel(u: float, v: float, depth: float, intrinsics: CameraIntrinsics, pose: Pose) -> np.ndarray:
    """The bed-frame point seen at pixel ``(u, v)`` at optical-axis ``depth`` metres."""
    x = (u - intrinsics.cx) / intrinsics.fx * depth
    y = (v - intrinsics.cy) / intrinsics.fy * depth
    return pose.transform(np.array([x, y, depth]))


def deproject_image(depth: np.ndarray, intrinsics: CameraIntrinsics, pose: Pose) -> np.ndarray:
    """Every pixel of a depth image as a bed-frame point, shape (H, W, 3); NaN where depth is 0."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    d = np.where(depth > 0, depth, np.nan).astype(np.float32)
    pc = np.stack([(u - intrinsics.cx) / intrinsics.fx * d, (v - intrinsics.cy) / intrinsics.fy * d, d], -1)
    return pc @ pose.rotation.T.astype(np.float32) + pose.position.astype(np.float32)


def grasp_point_from_depth(obs: Observation, u: float, v: float, window: int = 10,
                           surface_tol: float | None = 0.03) -> np.ndarray:
    """The paper's grasp point: the mean valid depth in a (2*window+1)² box around
    ``(u, v)``, deprojected through that pixel.

    With ``surface_tol`` (metres, the default), only the window's pixels on the
    surface seen at the pick point count: those within ``surface_tol`` of the
    median depth of the 5 valid pixels nearest ``(u, v)`` (the lower median when
    fewer than 5 are valid, so the reference is a real pixel's depth).  A window straddling a
    depth edge (a blanket corner over the bed or the floor, often with sensor
    holes on the corner itself) would otherwise average the cloth with what lies
    behind it and give a point in mid-air, past the cloth, often out of reach.
    ``surface_tol=None`` is the plain rule.

    Raises :class:`InvalidTarget` if the pixel is outside the image, not finite,
    or has no valid depth in its window.
    """
    if not (np.isfinite(u) and np.isfinite(v)):
        raise InvalidTarget(f"pick point ({u}, {v}) is not finite")
    h, w = obs.depth.shape
    if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
        raise InvalidTarget(f"pick point ({u:.1f}, {v:.1f}) lies outside the {w}x{h} image")
    iu, iv = int(round(u)), int(round(v))
    v0, u0 = max(0, iv - window), max(0, iu - window)
    patch = obs.depth[v0: iv + window + 1, u0: iu + window + 1]
    ok = np.isfinite(patch) & (patch > 0)
    if not np.any(ok):
        raise InvalidTarget(f"no valid depth within {window} px of pick point ({u:.1f}, {v:.1f})")
    valid = patch[ok]
    if surface_tol is not None:
        rows, cols = np.nonzero(ok)
        near = np.argsort((rows + v0 - iv) ** 2 + (cols + u0 - iu) ** 2, kind="stable")[:5]
        ref = float(np.sort(valid[near])[(near.size - 1) // 2])  # a median that is a pixel's own depth
        valid = valid[np.abs(valid - ref) <= surface_tol]  # never empty: the reference pixel itself stays
    return deproject_pixel(u, v, float(valid.mean()), obs.intrinsics, obs.camera_pose)


def as_point(p, what: str = "point") -> np.ndarray:
    """``p`` as a finite float 3-vector, else :class:`InvalidTarget` naming ``what``."""
    try:
        a = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidTarget(f"{what} {p!r} is not a 3-vector of numbers") from None
    if a.shape != (3,):
        raise InvalidTarget(f"{what} must have 3 coordinates, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise InvalidTarget(f"{what} {a.tolist()} is not finite")
    return a


@dataclass(frozen=True)
class Workspace:
    """The box a robot standing at ``side`` can reach with its gripper.

    By default, the half of the bed top nearest to the robot (the paper's
    assumption), grown by ``margin`` metres in the plane, between ``z_min`` and
    ``z_max`` above the floor.  ``reach_beyond_centre`` lets the arm reach a
    little past the bed's centre line.
    """

    bed: BedGeometry
    side: Side
    margin: float = 0.10
    reach_beyond_centre: float = 0.05
    z_min: float = 0.30
    z_max: float = 1.00

    def __post_init__(self) -> None:
        object.__setattr__(self, "side", Side.parse(self.side))  # "bottom" must not silently mean TOP

    def bounds(self) -> np.ndarray:
        """``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` in the bed frame."""
        hx, hy = self.bed.length / 2 + self.margin, self.bed.width / 2 + self.margin
        if self.side is Side.BOTTOM:
            y0, y1 = -hy, self.reach_beyond_centre
        else:
            y0, y1 = -self.reach_beyond_centre, hy
        return np.array([[-hx, y0, self.z_min], [hx, y1, self.z_max]])

    def contains(self, point: np.ndarray) -> bool:
        """Whether the point is inside the workspace."""
        lo, hi = self.bounds()
        p = np.asarray(point, float)
        return bool(np.all(p >= lo) and np.all(p <= hi))

    def check(self, point, what: str = "target") -> np.ndarray:
        """Validate ``point``; raise :class:`InvalidTarget` or :class:`TargetUnreachable` with the reason."""
        p = as_point(point, what)
        if not self.contains(p):
            lo, hi = self.bounds()
            raise TargetUnreachable(
                f"{what} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside the workspace from the "
                f"{self.side.value} side: x in [{lo[0]:.2f}, {hi[0]:.2f}], y in [{lo[1]:.2f}, {hi[1]:.2f}], "
                f"z in [{lo[2]:.2f}, {hi[2]:.2f}]"
            )
        return p


def half_top_corners(bed: BedGeometry, side: Side) -> np.ndarray:
    """The half of the bed top nearest to a robot at ``side``, as a (4, 3) polygon in the bed frame:
    head corner and foot corner on ``side``'s edge, then foot and head on the centre line (cyclic order)."""
    side = Side.parse(side)
    hx, z = bed.length / 2, bed.height
    y = side.sign * bed.width / 2
    return np.array([[-hx, y, z], [hx, y, z], [hx, 0.0, z], [-hx, 0.0, z]])
