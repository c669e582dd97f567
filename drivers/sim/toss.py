"""The paper's initialisation of a rollout: the blanket, fixed at the head end, thrown onto the bed."""

from __future__ import annotations

import numpy as np

from .mujoco_gl import mujoco


class Toss:
    """Tossing the blanket from a seed (a part of :class:`~bedtask_drivers.sim.world.BedWorld`)."""

    #: how often the supervisor throws the blanket per toss
    THROWS = 2

    def toss(self, rng: np.random.Generator) -> None:
        """Throw the blanket onto the bed, like the authors' supervisors did.

        Starting from the blanket lying flat, twice: grab a random point of its
        free (foot) half, lift it, throw it towards the head end with a random
        sideways component, let go; then let it settle.  The coverage this
        leaves spans roughly 20-80 %.
        """
        self.reset_flat()
        for throw in range(self.THROWS):
            self._throw(rng, first=throw == 0)
            self._release_all()
            self.data.mocap_pos[self.gripper_mocap] = self.park
            if throw < self.THROWS - 1:
                self.settle(0.5, until_still=False)  # the supervisor throws again as it lands
            else:
                self.settle(0.8)
        self._check_finite("toss")

    def _throw(self, rng: np.random.Generator, first: bool) -> None:
        """Pinch a random point of the foot half, lift it and throw it towards the head end (still held)."""
        d = self.data
        L = self.bed.length  # noqa: N806
        v = d.flexvert_xpos.reshape(-1, 3)
        free = np.where(~self.pinned & (self.grid_ix >= self.nx // 2))[0]
        anchor = int(rng.choice(free))
        verts = self._pinch(anchor)
        start = v[verts].mean(axis=0)
        d.mocap_pos[self.gripper_mocap] = start
        mujoco.mj_forward(self.model, d)
        self._attach(verts)
        lift = np.array([start[0], start[1], self.bed.height + rng.uniform(0.30, 0.55)])
        reach = rng.uniform(0.25, 0.95) * L if first else rng.uniform(0.0, 0.7) * L
        side = rng.uniform(-0.35, 0.35)
        end = np.array([np.clip(start[0] - reach, -L / 2 + 0.05, L / 2),
                        np.clip(start[1] + side, -0.45, 0.45),
                        self.bed.height + rng.uniform(0.05, 0.25)])
        t_lift, t_throw = rng.uniform(0.35, 0.6), rng.uniform(0.3, 0.6)
        for a, b, dur in ((start, lift, t_lift), (lift, end, t_throw)):
            self._move_gripper(a, b, dur)

    def _move_gripper(self, a: np.ndarray, b: np.ndarray, duration: float) -> None:
        """Move the gripper from ``a`` to ``b`` in ``duration`` simulated seconds, smooth start and stop."""
        n = max(1, int(round(duration / self.model.opt.timestep)))
        for i in range(1, n + 1):
            s = i / n
            self.data.mocap_pos[self.gripper_mocap] = a + (b - a) * (s * s * (3 - 2 * s))
            self._step()
