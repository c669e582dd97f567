"""Issue 33, finding 1: every joint trajectory a full rollout sends, as the robot's controllers receive it, lies
within the URDF's position and velocity limits at the driver's speed scale (and within the accelerations
:mod:`bedtask_drivers.ros.motion` allows, where the goal's points carry velocities).

The goals are read where the controllers would read them: conftest's goal recorder (a separate ROS node)
subscribes to every FollowJointTrajectory action's goal topic (arm, head, the HSR's omni base and hand) and to
joint_states, and writes down each goal with the joint positions at its arrival, so that the speed from where the
joints are to the first point counts too.  The base's virtual joints (odom_x, odom_y, odom_t) have no URDF limits
and are not checked here.

The rollout checked is test_ros_drivers' shared run of the paper's tree on each robot
(``test_every_trajectory_of_the_paper_tree_is_within_the_urdf_limits_at_the_speed_scale`` there); this module
holds the check, :func:`violations`, and its own tests on made-up goals (no ROS).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

#: relative and absolute slack on a velocity (the controllers' clocks, float rounding)
REL_TOL, ABS_TOL = 0.02, 1e-3


def urdf_limits(robot: str):
    """The joint limits of ``robot``'s URDF (``drivers/ros/urdf``), by joint name."""
    from bedtask_drivers.ros.motion import limits_from_urdf

    name = {"hsr": "hsrb.urdf", "fetch": "fetch.urdf"}[robot]
    return limits_from_urdf((REPO / "drivers" / "ros" / "urdf" / name).read_text())


def violations(goals: list[dict], limits, scale: float) -> list[str]:
    """What in the received trajectory goals (conftest's goal recorder's ``goal`` events with ``points``: ``joints``,
    ``q0`` the joint positions on arrival, ``points`` of ``t``, ``p``, ``v``) breaks the limits at ``scale`` (one
    line each)."""
    bad = []
    for k, g in enumerate(goals):
        cols = [i for i, n in enumerate(g["joints"]) if n in limits and not n.startswith("odom_")]
        if not cols or not g["points"]:
            continue
        names = [g["joints"][i] for i in cols]
        t = np.array([p["t"] for p in g["points"]], float)
        q = np.array([p["p"] for p in g["points"]], float)[:, cols]
        vel = [p["v"] for p in g["points"]]
        vmax = np.array([limits[n].velocity * scale for n in names]) * (1 + REL_TOL) + ABS_TOL
        amax = np.array([limits[n].acceleration * scale for n in names]) * (1 + REL_TOL) + ABS_TOL
        lo = np.array([limits[n].lower for n in names]) - 1e-3
        hi = np.array([limits[n].upper for n in names]) + 1e-3
        where = f"goal {k} on {g['action']}"
        for i in np.flatnonzero(np.any((q < lo) | (q > hi), axis=0)):
            bad.append(f"{where}: {names[i]} outside its position limits")
        if vel and all(len(v) == len(g["joints"]) for v in vel):
            v = np.abs(np.array(vel, float)[:, cols])
            for i in np.flatnonzero(np.any(v > vmax, axis=0)):
                bad.append(f"{where}: {names[i]} point velocity {v[:, i].max():.3f} > {vmax[i]:.3f}")
            # the acceleration the points' velocities imply, from rest (every motion starts and ends at rest)
            vs = np.vstack([np.zeros(len(cols)), np.array(vel, float)[:, cols]]) if t[0] > 1e-6 else \
                np.array(vel, float)[:, cols]
            ts = np.concatenate([[0.0], t]) if t[0] > 1e-6 else t
            if len(ts) > 1 and np.all(np.diff(ts) > 0):
                acc = np.abs(np.diff(vs, axis=0)) / np.diff(ts)[:, None]
                for i in np.flatnonzero(np.any(acc > amax, axis=0)):
                    bad.append(f"{where}: {names[i]} acceleration {acc[:, i].max():.3f} > {amax[i]:.3f}")
        # the speed consecutive points imply, from where the joints were when the goal arrived
        begin = [g["q0"][i] for i in cols]
        if all(b is not None for b in begin) and t[0] > 1e-6:
            t, q = np.concatenate([[0.0], t]), np.vstack([begin, q])
        dt = np.diff(t)
        if len(dt) and np.any(dt <= 0):
            bad.append(f"{where}: times do not increase")
            continue
        if len(dt):
            fd = np.abs(np.diff(q, axis=0)) / dt[:, None]
            for i in np.flatnonzero(np.any(fd > vmax, axis=0)):
                bad.append(f"{where}: {names[i]} at {fd[:, i].max():.3f} (Δq/Δt) > {vmax[i]:.3f}")
    return bad


# -- the check itself, on made-up goals (what a rollout's goals would show if the driver broke a limit) -----------
def _goal(joint: str, points: list[tuple[float, float, float]], q0: float, action: str = "/arm") -> dict:
    """A recorder ``goal`` event for one joint: ``points`` of (t, position, velocity)."""
    return {"type": "goal", "role": "arm", "action": action, "joints": [joint], "q0": [q0],
            "points": [{"t": t, "p": [p], "v": [v]} for t, p, v in points]}


def test_the_check_passes_a_trajectory_within_the_limits_and_flags_each_kind_of_excess():
    from bedtask_drivers.ros.motion import DEFAULT_SPEED_SCALE

    limits = urdf_limits("hsr")
    lift = limits["arm_lift_joint"]
    vmax = lift.velocity * DEFAULT_SPEED_SCALE
    slow = [(1.0, 0.05, 0.0), (2.0, 0.1, 0.0)]  # 0.05 m/s from 0.0: within the scaled 0.1 m/s
    assert violations([_goal("arm_lift_joint", slow, 0.0)], limits, DEFAULT_SPEED_SCALE) == []
    assert violations([_goal("odom_x", [(0.1, 5.0, 0.0)], 0.0)], limits, DEFAULT_SPEED_SCALE) == []

    def flagged(points, q0=0.0):
        return violations([_goal("arm_lift_joint", points, q0)], limits, DEFAULT_SPEED_SCALE)

    assert any("(Δq/Δt)" in x for x in flagged([(1.0, 1.5 * vmax, 0.0)]))  # too fast between points
    assert any("(Δq/Δt)" in x for x in flagged([(1.0, 0.3, 0.0)], q0=0.3 - 1.5 * vmax))  # ... from where it was
    assert any("point velocity" in x for x in flagged([(1.0, 0.05, 1.5 * vmax), (2.0, 0.1, 0.0)]))
    fast_start = lift.acceleration * DEFAULT_SPEED_SCALE * 0.01 * 1.5  # that velocity 0.01 s after rest
    assert any("acceleration" in x for x in flagged([(0.01, 0.0, fast_start), (5.0, 0.1, 0.0)]))
    assert any("outside its position limits" in x for x in flagged([(100.0, lift.upper + 0.01, 0.0)]))
    assert any("times do not increase" in x for x in flagged([(1.0, 0.05, 0.0), (1.0, 0.06, 0.0)]))
