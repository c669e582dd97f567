"""Grasping the cloth: the gripper's pinch, and a grasp-pull as a generator of small physics steps.

The pinch holds the anchor vertex and its material neighbours through
MuJoCo equality constraints re-targeted at each grasp; the grasp model
(:class:`~bedtask_drivers.sim.config.GraspModel`) decides misses and slips from dice
drawn up front, so the sequence of random draws never depends on the outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bedtask.errors import GraspMissed, GraspSlipped

from .mujoco_gl import mujoco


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


class Grasping:
    """The gripper and the cloth it holds (a part of :class:`~bedtask_drivers.sim.world.BedWorld`)."""

    # ------------------------------------------------------------- the pinch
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
        ne = int(d.ne)  # MuJoCo puts the equality rows first, before friction, limit and contact rows
        if ne == 0:
            return 0.0
        ids = d.efc_id[:ne]
        f = d.efc_force[:ne]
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

    # ------------------------------------------------------------- grasp-pull
    def grasp_pull_steps(self, grasp_point: np.ndarray, target: np.ndarray, rng: np.random.Generator,
                         steps_per_yield: int = 5):
        """Grasp at ``grasp_point``, pull to ``target``, release: a generator of physics chunks.

        Yields ``(phase, progress)`` after every ``steps_per_yield`` physics steps
        and returns a :class:`PullTrace`.  Raises :class:`GraspMissed` (no cloth
        under the gripper, or the fingers failed to hold) before moving any
        cloth, and :class:`GraspSlipped` when the cloth leaves the gripper
        during the pull (the cloth then settles where it fell).
        """
        g = self.grasp
        dt = self.model.opt.timestep
        grasp_point = np.asarray(grasp_point, float)
        target = np.asarray(target, float)
        trace = PullTrace(grasp_point.copy(), target.copy())
        t_start = self.time

        # rolls of the dice, drawn up front so the sequence of draws never depends on the outcome
        u_miss, u_slip, u_slip_at = rng.random(3)

        verts, start = self._close_fingers(grasp_point, u_miss)
        trace.pinched = verts
        segments = self._pull_path(start, target)
        n_settle = max(1, int(round(self.physics.settle_time / dt)))
        total = sum(s[3] for s in segments) + n_settle * dt
        slip_at = (segments[0][3] + u_slip_at * segments[1][3]) if (g.enabled and u_slip < g.slip_prob) else None
        slipped, elapsed = yield from self._follow(segments, target, trace, slip_at, total, steps_per_yield)

        trace.release_point = self.data.flexvert_xpos.reshape(-1, 3)[verts].mean(axis=0).copy()
        yield from self._release_and_settle(elapsed, total, n_settle, steps_per_yield)
        trace.sim_time = self.time - t_start
        trace.slipped = slipped
        if slipped:
            raise GraspSlipped(
                f"the cloth slipped out of the gripper {trace.max_force:.1f} N into the pull; released at "
                f"({trace.release_point[0]:.3f}, {trace.release_point[1]:.3f})")
        return trace

    def _close_fingers(self, grasp_point: np.ndarray, u_miss: float) -> tuple[list[int], np.ndarray]:
        """Close the fingers at ``grasp_point``: the pinched vertices and the gripper's position, or
        :class:`GraspMissed` (no cloth there, or the die ``u_miss`` says the fingers did not hold)."""
        d = self.data
        anchor = self.find_cloth(grasp_point)
        if anchor is None:
            raise GraspMissed(
                f"no cloth under the gripper at ({grasp_point[0]:.3f}, {grasp_point[1]:.3f}, "
                f"{grasp_point[2]:.3f}) m")
        if self.grasp.enabled and u_miss < self.grasp.miss_prob:
            raise GraspMissed("the fingers closed but did not pinch the cloth")
        verts = self._pinch(anchor)
        v = d.flexvert_xpos.reshape(-1, 3)
        start = v[verts].mean(axis=0)
        start[2] = max(start[2], grasp_point[2]) + 0.005
        d.mocap_pos[self.gripper_mocap] = start
        mujoco.mj_forward(self.model, d)
        self._attach(verts)
        return verts, start

    def _pull_path(self, start: np.ndarray, target: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """The gripper's path as ``(phase, from, to, seconds)``: lift, pull over the target, lower."""
        g = self.grasp
        lift_z = max(start[2], target[2]) + g.lift_height
        up = np.array([start[0], start[1], lift_z])
        over = np.array([target[0], target[1], lift_z])
        down = np.array([target[0], target[1], target[2] + 0.01])
        pull_len = float(np.linalg.norm(over - up))
        return [
            ("lift", start, up, max(0.25, (lift_z - start[2]) / 0.25)),
            ("pull", up, over, max(0.3, pull_len / g.pull_speed)),
            ("lower", over, down, 0.2),
        ]

    def _follow(self, segments, target: np.ndarray, trace: PullTrace, slip_at: float | None, total: float,
                steps_per_yield: int):
        """Move the holding gripper along ``segments``, yielding progress; stops early when the cloth slips
        (the force exceeds the hold, or the slip time comes) and lowers early when the blanket is taut.
        Returns ``(slipped, elapsed simulated seconds)``."""
        g, d = self.grasp, self.data
        dt = self.model.opt.timestep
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
        return slipped, elapsed

    def _release_and_settle(self, elapsed: float, total: float, n_settle: int, steps_per_yield: int):
        """Open the fingers, raise the gripper and let the cloth settle (yielding progress), then park."""
        d = self.data
        dt = self.model.opt.timestep
        self._release_all()
        d.mocap_pos[self.gripper_mocap] = d.mocap_pos[self.gripper_mocap] + [0, 0, 0.15]
        # settle in chunks so a driver stays responsive
        for i in self._settle_steps():
            if i % steps_per_yield == 0:
                yield "settle", min(0.99, max(elapsed / total, 1.0 - max(0, n_settle - i) * dt / total))
        d.mocap_pos[self.gripper_mocap] = self.park
        mujoco.mj_kinematics(self.model, d)

    def abort_grasp(self, settle: bool = True) -> None:
        """Open the gripper at once, park it and let the cloth fall (used when an action is cancelled)."""
        held = bool(np.any(self.data.eq_active[self.pinch_eq]))
        self._release_all()
        self.data.mocap_pos[self.gripper_mocap] = self.park
        if held and settle:
            self.settle()
        mujoco.mj_forward(self.model, self.data)
