"""Joint limits and time parameterisation of every joint trajectory the ROS drivers send.

A path (joint positions, the first of them the *measured* state) is timed with
`ruckig <https://github.com/pantor/ruckig>`_, the jerk-limited trajectory
generator MoveIt 2 uses: one rest-to-rest, phase-synchronised motion per
segment (every joint moves in proportion, so the joint path between two
waypoints is the straight segment a joint_trajectory_controller interpolates),
no shorter than the segment's planned duration.  The result is sampled into
points with positions, velocities and times.

The limits are the URDF's positions and velocities (the robot's
``/robot_description``, else the shipped description), times a speed scale in
(0, 1]; the URDF carries no acceleration or jerk limits, so those are this
module's conservative defaults per joint type (:data:`DEFAULT_ACCELERATION`,
:data:`DEFAULT_JERK`), scaled the same way.  The planar base's virtual joints
(``odom_x``, ``odom_y``, ``odom_t``), absent from a URDF, get
:data:`PLANAR_BASE_LIMITS`.

Pure Python with numpy and ruckig: importable and testable without ROS.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bedtask.errors import ConfigError, TargetUnreachable

#: the speed scale robot labs run new code at: half of every velocity (and acceleration) limit
DEFAULT_SPEED_SCALE = 0.5

#: acceleration limits where the URDF has none (rad/s^2 for revolute joints, m/s^2 for prismatic ones)
DEFAULT_ACCELERATION = {"revolute": 1.5, "continuous": 1.5, "prismatic": 0.3}
#: jerk limits (rad/s^3, m/s^3)
DEFAULT_JERK = {"revolute": 15.0, "continuous": 15.0, "prismatic": 3.0}

#: how far (rad or m) a measured start may lie past a position limit (sensor noise at a joint's stop)
START_TOLERANCE = 0.02
#: trajectories are sampled this often (s), and at each waypoint
SAMPLE_PERIOD = 0.04


@dataclass(frozen=True)
class JointLimit:
    """One joint's limits: positions (``-inf``/``inf`` for a continuous joint), velocity, acceleration, jerk."""

    lower: float
    upper: float
    velocity: float
    acceleration: float
    jerk: float


#: the omni base's virtual joints (no URDF has them): a conservative walking pace for a mobile base in a lab
PLANAR_BASE_LIMITS = {
    "odom_x": JointLimit(-math.inf, math.inf, 0.2, 0.3, 3.0),
    "odom_y": JointLimit(-math.inf, math.inf, 0.2, 0.3, 3.0),
    "odom_t": JointLimit(-math.inf, math.inf, 0.5, 1.0, 10.0),
}


def check_scale(scale, robot: str = "driver") -> float:
    """``scale`` as a float in (0, 1]; anything else is a one-line :class:`ConfigError`."""
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0.0 < float(scale) <= 1.0:
        raise ConfigError(f"driver {robot!r}: speed_scale must be a number in (0, 1], got {scale!r}")
    return float(scale)


def limits_from_urdf(urdf_xml: str) -> dict[str, JointLimit]:
    """``{joint: JointLimit}`` for every revolute, continuous and prismatic joint of ``urdf_xml``, with
    :data:`PLANAR_BASE_LIMITS` for the base's virtual joints."""
    out = dict(PLANAR_BASE_LIMITS)
    for j in ET.fromstring(urdf_xml).iter("joint"):
        kind = j.get("type")
        if kind not in DEFAULT_ACCELERATION:
            continue
        lim = j.find("limit")
        attr = {} if lim is None else lim.attrib
        if kind == "continuous":
            lower, upper = -math.inf, math.inf
        else:
            lower, upper = float(attr.get("lower", 0.0)), float(attr.get("upper", 0.0))
        velocity = float(attr.get("velocity", 0.0))
        if velocity <= 0.0:
            continue  # a joint that cannot move (a bumper, a fixed sensor frame) is never commanded
        out[j.get("name")] = JointLimit(lower, upper, velocity, DEFAULT_ACCELERATION[kind], DEFAULT_JERK[kind])
    return out


@dataclass(frozen=True)
class TimedPath:
    """A sampled trajectory: ``times`` (N,) from 0, ``positions`` and ``velocities`` (N, len(joints))."""

    joints: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def parameterise(joints: Sequence[str], waypoints, limits: Mapping[str, JointLimit],
                 scale: float = DEFAULT_SPEED_SCALE, min_durations: Sequence[float] | None = None,
                 sample_period: float = SAMPLE_PERIOD) -> TimedPath:
    """Time the joint path ``waypoints`` (rows in the order of ``joints``; the first row is where the robot is,
    measured) with ruckig, within ``limits`` at ``scale``: one rest-to-rest, phase-synchronised segment per pair
    of waypoints, each taking at least ``min_durations[k]`` (the plan's own timing; default: as fast as the
    limits allow).  A waypoint after the first outside the position limits raises :class:`TargetUnreachable`;
    the first may lie up to :data:`START_TOLERANCE` past them (a joint resting at its stop)."""
    from ruckig import Ruckig

    scale = check_scale(scale)
    joints = tuple(joints)
    qs = np.atleast_2d(np.asarray(waypoints, float))
    if qs.shape[1] != len(joints):
        raise ValueError(f"waypoints have {qs.shape[1]} columns for {len(joints)} joints")
    missing = [j for j in joints if j not in limits]
    if missing:
        raise ConfigError(f"no limits for joint(s) {', '.join(missing)} in the robot's description")
    lim = [limits[j] for j in joints]
    lo = np.array([x.lower for x in lim])
    hi = np.array([x.upper for x in lim])
    _check_positions(joints, qs, lo, hi)
    if min_durations is None:
        min_durations = [0.0] * (len(qs) - 1)
    if len(min_durations) != len(qs) - 1:
        raise ValueError(f"{len(min_durations)} segment durations for {len(qs) - 1} segments")
    dofs = len(joints)
    otg = Ruckig(dofs)
    inp = _ruckig_limits(lim, scale)
    times, pos, vel = [0.0], [qs[0]], [np.zeros(dofs)]
    t0 = 0.0
    for k in range(1, len(qs)):
        a, b = qs[k - 1], qs[k]
        if np.max(np.abs(b - a), initial=0.0) < 1e-9:
            if min_durations[k - 1] > 0:  # a planned pause
                t0 += float(min_durations[k - 1])
                times.append(t0), pos.append(b), vel.append(np.zeros(dofs))
            continue
        ts, seg = _segment(otg, inp, a, b, min_durations[k - 1], sample_period, k)
        for t, (p, v) in zip(ts, seg, strict=True):
            times.append(t0 + float(t))
            pos.append(np.asarray(p, float))
            vel.append(np.asarray(v, float))
        traj_duration = float(ts[-1])
        pos[-1], vel[-1] = b.copy(), np.zeros(dofs)  # exactly the waypoint, at rest
        t0 += traj_duration
    positions = np.array(pos)
    # a sample may not stray past a limit by rounding (the segments are straight between waypoints in limits)
    positions[1:] = np.clip(positions[1:], lo, hi)
    return TimedPath(joints, np.array(times), positions, np.array(vel))


def _check_positions(joints: tuple[str, ...], qs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """A :class:`TargetUnreachable` naming the first waypoint and joint outside ``[lo, hi]``; the first waypoint
    (the measured start) may lie up to :data:`START_TOLERANCE` past them."""
    for k, q in enumerate(qs):
        tol = START_TOLERANCE if k == 0 else 1e-9
        bad = np.flatnonzero((q < lo - tol) | (q > hi + tol))
        if bad.size:
            i = int(bad[0])
            what = "the measured start" if k == 0 else f"waypoint {k}"
            raise TargetUnreachable(f"{what}: {joints[i]} at {q[i]:.4f} is outside its limits "
                                    f"[{lo[i]:.4f}, {hi[i]:.4f}]")


def _ruckig_limits(lim: list[JointLimit], scale: float):
    """ruckig's input with the joints' velocity and acceleration limits at ``scale`` (jerk unscaled), phase
    synchronised."""
    from ruckig import InputParameter, Synchronization

    inp = InputParameter(len(lim))
    inp.max_velocity = [x.velocity * scale for x in lim]
    inp.max_acceleration = [x.acceleration * scale for x in lim]
    inp.max_jerk = [x.jerk for x in lim]
    inp.synchronization = Synchronization.Phase
    return inp


def _segment(otg, inp, a: np.ndarray, b: np.ndarray, min_duration: float, sample_period: float, k: int):
    """The rest-to-rest segment ``a`` -> ``b`` (segment ``k``) timed by ruckig, no shorter than ``min_duration``
    (0: as fast as the limits allow), sampled every ``sample_period``: ``(times, [(position, velocity)])``."""
    from ruckig import Result, Trajectory

    dofs = len(a)
    inp.current_position, inp.target_position = list(a), list(b)
    inp.current_velocity = inp.current_acceleration = [0.0] * dofs
    inp.target_velocity = inp.target_acceleration = [0.0] * dofs
    inp.minimum_duration = float(min_duration) if min_duration > 0 else None
    traj = Trajectory(dofs)
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise TargetUnreachable(f"ruckig could not time segment {k} of the path ({result})")
    n = max(1, math.ceil(traj.duration / sample_period))
    ts = np.linspace(0.0, traj.duration, n + 1)[1:]
    seg = [traj.at_time(float(t))[:2] for t in ts]
    if not _straight(a, b, [p for p, _ in seg]):
        # ruckig falls back to time synchronisation where it finds no phase-synchronised profile: the joints
        # then leave the straight segment (which the collision check and a controller assume).  Time the
        # segment as one degree of freedom along it instead, each limit divided by the joint's share
        ts, seg = _along(a, b, inp, min_duration, sample_period, k)
    return ts, seg


def _straight(a: np.ndarray, b: np.ndarray, points, tol: float = 1e-6) -> bool:
    """Whether ``points`` lie on the segment from ``a`` to ``b``."""
    d = b - a
    P = np.asarray(points, float) - a
    t = np.clip(P @ d / max(float(d @ d), 1e-18), 0.0, 1.0)
    return float(np.max(np.abs(P - t[:, None] * d), initial=0.0)) <= tol


def _along(a: np.ndarray, b: np.ndarray, inp, min_duration: float, sample_period: float, k: int):
    """The segment ``a`` -> ``b`` (segment ``k``) timed by ruckig as one degree of freedom ``s`` in [0, 1] along
    it (``inp``'s limits divided by each joint's share of the move): ``(times, [(position, velocity)])``, exactly
    straight and within every joint's limits."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    d = b - a
    share = np.abs(d)
    moving = share > 1e-12
    limit = lambda xs: float(np.min(np.asarray(xs, float)[moving] / share[moving]))  # noqa: E731
    one = InputParameter(1)
    one.max_velocity, one.max_acceleration = [limit(inp.max_velocity)], [limit(inp.max_acceleration)]
    one.max_jerk = [limit(inp.max_jerk)]
    one.current_position, one.target_position = [0.0], [1.0]
    one.current_velocity = one.current_acceleration = one.target_velocity = one.target_acceleration = [0.0]
    one.minimum_duration = float(min_duration) if min_duration > 0 else None
    traj = Trajectory(1)
    result = Ruckig(1).calculate(one, traj)
    if result not in (Result.Working, Result.Finished):
        raise TargetUnreachable(f"ruckig could not time segment {k} of the path ({result})")
    ts = np.linspace(0.0, traj.duration, max(1, math.ceil(traj.duration / sample_period)) + 1)[1:]
    out = []
    for t in ts:
        s, v, _ = traj.at_time(float(t))
        out.append((a + s[0] * d, v[0] * d))
    return ts, out


def point_to_point(joints: Sequence[str], start, goal, limits: Mapping[str, JointLimit],
                   scale: float = DEFAULT_SPEED_SCALE, min_duration: float = 0.0) -> TimedPath:
    """From the measured ``start`` to ``goal`` at rest, as fast as the limits at ``scale`` allow (no faster than
    ``min_duration``)."""
    return parameterise(joints, [start, goal], limits, scale, [min_duration])


def check_path(path: TimedPath, limits: Mapping[str, JointLimit], scale: float, tol: float = 1e-6) -> list[str]:
    """What in ``path`` breaks ``limits`` at ``scale``: positions, the points' velocities, and the velocities
    consecutive points imply (Δq/Δt); empty when nothing does."""
    out = []
    vmax = np.array([limits[j].velocity * scale for j in path.joints])
    lo = np.array([limits[j].lower for j in path.joints])
    hi = np.array([limits[j].upper for j in path.joints])
    q = path.positions
    for i in np.flatnonzero(np.any((q[1:] < lo - tol) | (q[1:] > hi + tol), axis=0)):
        out.append(f"{path.joints[i]}: position outside [{lo[i]}, {hi[i]}]")
    for i in np.flatnonzero(np.any(np.abs(path.velocities) > vmax * (1 + tol) + tol, axis=0)):
        out.append(f"{path.joints[i]}: point velocity {np.abs(path.velocities[:, i]).max():.4f} > {vmax[i]:.4f}")
    dt = np.diff(path.times)
    if np.any(dt <= 0):
        out.append("times do not increase")
    else:
        fd = np.abs(np.diff(q, axis=0)) / dt[:, None]
        for i in np.flatnonzero(np.any(fd > vmax * (1 + tol) + tol, axis=0)):
            out.append(f"{path.joints[i]}: Δq/Δt {fd[:, i].max():.4f} > {vmax[i]:.4f}")
    return out
