"""Synthetic and simulated observations for the pick-point strategy tests.

* :func:`render` ray-casts a scene analytically — the floor, the bed box, and
  optional raised boxes ("flaps") and smooth Gaussian bumps on the bed top —
  for any camera, so each test knows exactly where the highest point or a
  corner is.  Optionally with the simulated PrimeSense noise.
* :func:`sim_observations` gives a few seeded :class:`~bedtask_drivers.sim.SimHSR`
  head observations (computed once per test session: each toss costs ~2-5 s).
"""

from __future__ import annotations

import functools

import numpy as np

from bedtask.geometry import look_at, project
from bedtask.types import BedGeometry, CameraIntrinsics, Observation, Pose, Side

BED = BedGeometry()
INTR = CameraIntrinsics.from_fovy(640, 480, 45.0, depth_range=(0.5, 3.5))
FLOOR_RGB, SHEET_RGB, SIDE_RGB, BLANKET_RGB = (128, 128, 128), (30, 40, 110), (20, 27, 75), (235, 235, 225)


def hsr_pose(side: Side, bed: BedGeometry = BED) -> Pose:
    """The simulated HSR's nominal head camera at ``side`` (1.2 m high, 0.6 m out, looking at the centre line)."""
    s = Side.parse(side).sign
    return look_at([0.0, s * (bed.width / 2 + 0.60), 1.20], [0.0, 0.0, bed.height])


def _ray_box(eye, dirs, lo, hi):
    tmin = np.full(dirs.shape[:-1], -np.inf)
    tmax = np.full(dirs.shape[:-1], np.inf)
    for i in range(3):
        d = dirs[..., i]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo[i] - eye[i]) / d, (hi[i] - eye[i]) / d
        par = np.abs(d) < 1e-12
        inside = lo[i] <= eye[i] <= hi[i]
        tmin = np.maximum(tmin, np.where(par, -np.inf if inside else np.inf, np.minimum(t1, t2)))
        tmax = np.minimum(tmax, np.where(par, np.inf if inside else -np.inf, np.maximum(t1, t2)))
    return np.where((tmax >= tmin) & (tmin > 0), tmin, np.inf)


def render(side: Side = Side.BOTTOM, flaps=(), bumps=(), pose: Pose | None = None, noise_seed: int | None = None,
           bed: BedGeometry = BED, intr: CameraIntrinsics = INTR) -> Observation:
    """An observation of the bed from ``side``.

    ``flaps``: boxes ``(x0, x1, y0, y1, height)`` standing on the bed top (white).
    ``bumps``: Gaussian hills ``(x, y, height, sigma)`` of the bed-top surface (white where > 5 mm).
    ``noise_seed``: apply the simulated PrimeSense depth model with that seed.
    """
    side = Side.parse(side)
    pose = pose or hsr_pose(side, bed)
    h, w = intr.height, intr.width
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1) @ pose.rotation.T
    eye = np.asarray(pose.position, float)
    hx, hy, top = bed.length / 2, bed.width / 2, bed.height
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(rays[..., 2] < -1e-12, -eye[2] / rays[..., 2], np.inf)
    t_bed = _ray_box(eye, rays, np.array([-hx, -hy, 0.0]), np.array([hx, hy, top]))
    ts, labels = [t_floor, t_bed], [0, 1]
    for x0, x1, y0, y1, hz in flaps:
        ts.append(_ray_box(eye, rays, np.array([x0, y0, top]), np.array([x1, y1, top + hz])))
        labels.append(3)
    t = np.stack(ts)
    which = np.argmin(t, 0)
    depth = np.min(t, 0)
    hit = eye + depth[..., None] * rays
    label = np.asarray(labels)[which]
    label = np.where((label == 1) & (hit[..., 2] < top - 1e-6), 2, label)
    if bumps:
        # rays that reach the bed top: march from where they cross the bumps' top height down to the bed top,
        # then bisect the first step that goes below the surface z = top + b(x, y)
        def bump(p):
            return sum(hz * np.exp(-((p[..., 0] - bx) ** 2 + (p[..., 1] - by) ** 2) / (2 * s * s))
                       for bx, by, hz, s in bumps)

        on_top = (label == 1) & (rays[..., 2] < 0)
        r, t_top = rays[on_top], depth[on_top]
        t_hi = (top + max(b[2] for b in bumps) - eye[2]) / r[:, 2]
        below = lambda t: eye[2] + t[:, None] * r[:, 2:3] <= top + bump(eye + t[:, None] * r)[:, None]  # noqa: E731
        lo_t, hit_t = t_hi.copy(), t_top.copy()
        found = np.zeros(len(r), bool)
        for k in range(1, 129):
            t_k = t_hi + (t_top - t_hi) * k / 128
            now = below(t_k)[:, 0] & ~found
            hit_t[now] = t_k[now]
            found |= now
            lo_t[~found] = t_k[~found]
        for _ in range(30):
            mid = (lo_t + hit_t) / 2
            inside = below(mid)[:, 0]
            hit_t = np.where(inside, mid, hit_t)
            lo_t = np.where(inside, lo_t, mid)
        depth = depth.copy()
        depth[on_top] = hit_t
        hb = bump(eye + depth[..., None] * rays)
        label = np.where(on_top & (hb > 0.005), 3, label)
    colours = np.array([FLOOR_RGB, SHEET_RGB, SIDE_RGB, BLANKET_RGB], np.uint8)
    rgb = colours[label]
    missed = ~np.isfinite(depth)
    rgb[missed] = 0
    depth = np.where(missed, 0.0, depth).astype(np.float32)
    if noise_seed is not None:
        from bedtask_drivers.sim.sensor import DepthSensorModel

        depth = DepthSensorModel().apply(depth, np.random.default_rng(noise_seed))
    return Observation(rgb=np.ascontiguousarray(rgb), depth=depth, intrinsics=intr, camera_pose=pose,
                       robot="synthetic", side=side, timestamp=0.0)


def pixel_of(point, obs: Observation) -> np.ndarray:
    """The pixel ``(u, v)`` where the bed-frame ``point`` appears in ``obs``."""
    uv, _ = project(np.asarray(point, float), obs.intrinsics, obs.camera_pose)
    return uv


def truth_error(result, obs: Observation) -> float:
    """Pixel distance of a found result from the simulator's nearest free corner."""
    t = obs.info["truth"]
    u, v = t["uv"][t["nearest"]]
    return float(np.hypot(result.point.u - u, result.point.v - v))


#: (seed, side) of the simulated observations the tests share.
SIM_CASES = ((0, Side.BOTTOM), (0, Side.TOP), (1, Side.BOTTOM), (2, Side.TOP))


@functools.lru_cache(maxsize=1)
def sim_observations() -> tuple[tuple[Observation, ...], Observation]:
    """``(observations, empty)``: SimHSR head observations for :data:`SIM_CASES`, and one of the bed with
    the blanket hidden from the cameras (an empty bed with the real sensor model and the headboard)."""
    from bedtask_drivers.sim.robots import SimHSR

    robot = SimHSR()
    try:
        out = []
        for seed, side in SIM_CASES:
            robot.reset(seed=seed, side=side)
            out.append(robot.observe())
        empty = None
        opt = getattr(robot.world, "_scene_option", None)
        if opt is not None and hasattr(opt, "flexgroup"):
            opt.flexgroup[:] = 0  # hide the cloth from the renderer
            empty = robot.observe()
            opt.flexgroup[:] = 1
        return tuple(out), empty
    finally:
        robot.close()


def check_on_sim_tosses(strategy, check, record_property) -> list[float]:
    """Run ``strategy`` on every simulated toss: it must find a point, ``check(result, obs)`` asserts what
    else must hold; the pixel errors to the nearest free corner are recorded, printed and returned."""
    observations, _ = sim_observations()
    errors = []
    for obs in observations:
        r = strategy.select(obs, obs.side)
        assert r.ok, r.reason
        check(r, obs)
        errors.append(truth_error(r, obs))
    record_property(f"{strategy.name}_pixel_errors", [round(e, 1) for e in errors])
    print(f"{strategy.name}: pixel error to the nearest free corner {np.round(errors, 1).tolist()} "
          f"(mean {np.mean(errors):.0f} px)")
    return errors


def empty_bed_observation() -> Observation:
    """The simulated bed with the blanket hidden (skips the test if the simulator cannot hide it)."""
    import pytest

    _, empty = sim_observations()
    if empty is None:
        pytest.skip("the simulator offers no way to hide the blanket")
    return empty
