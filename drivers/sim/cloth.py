"""The cloth's state and its physics: what :class:`~bedtask_drivers.sim.world.BedWorld` knows of the blanket.

:class:`ClothPhysics` holds the ground truth (vertex positions, the free
corners, the geometric coverage), snapshots that restore a state exactly, and
the stepping: one physics step, and settling until the cloth is at rest.  It
is a part of :class:`~bedtask_drivers.sim.world.BedWorld`, which builds the model
(``model``, ``data``, ``triangles``, ``pinned``, ...) it works on.
"""

from __future__ import annotations

import numpy as np

from bedtask.errors import DriverFault
from bedtask.types import Side

from .coverage import coverage_of_sides, mesh_coverage, side_coverage
from .mujoco_gl import mujoco


class ClothPhysics:
    """The blanket's state, ground truth and stepping (a part of :class:`~bedtask_drivers.sim.world.BedWorld`)."""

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

    # ------------------------------------------------------------- ground truth
    def coverage(self) -> float:
        """Geometric ground-truth coverage of the bed top by the cloth mesh (0-1)."""
        return mesh_coverage(self.vertices(), self.triangles, self.bed)

    def coverages(self) -> dict[str, float]:
        """Ground-truth coverage of the whole top and of each half, from one rasterisation:
        ``{"total", "bottom", "top"}``."""
        return coverage_of_sides(self.vertices(), self.triangles, self.bed)

    def side_coverage(self, side: Side) -> float:
        """Ground-truth coverage of the half of the bed top on ``side``."""
        return side_coverage(self.vertices(), self.triangles, self.bed, side)

    # ------------------------------------------------------------- snapshots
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
