"""Trial grasp-pulls: what a grasp-pull would do from the world's current state, tried on a copy of the world.

:class:`~bedtask_drivers.sim.robots.SimRobot` implements :class:`bedtask.manipulator.TrialPulls` with
:func:`run_trials`: the real world's state (:meth:`~bedtask_drivers.sim.cloth.ClothPhysics.get_state`) is
set into a *trial world*, a second :class:`~bedtask_drivers.sim.world.BedWorld` built from the same
:class:`WorldRecipe` (one per process, kept for the next trials), and each pull runs there to its end; the
real world is only read.  With ``workers`` > 0 the trials are Ray tasks (:class:`bedtask.run.parallel.Engine`),
each worker process with a trial world of its own; the outcomes are the same as in process.
"""

from __future__ import annotations

import copy
import pickle
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from bedtask.errors import DriverError
from bedtask.manipulator import TrialOutcome
from bedtask.types import BedGeometry

from .blankets import BlanketPreset
from .config import GraspModel, PhysicsConfig

#: How trials treat the grasp model's chance misses and slips (see :class:`bedtask.manipulator.TrialPulls`).
DICE = ("off", "real")


@dataclass(frozen=True)
class WorldRecipe:
    """What builds a :class:`~bedtask_drivers.sim.world.BedWorld` whose physics is a given world's (picklable,
    sent to Ray workers); ``dice="off"`` sets the grasp model's chance misses and slips to zero (its force
    limits stay)."""

    blanket: BlanketPreset
    bed: BedGeometry
    physics: PhysicsConfig
    grasp: GraspModel
    width: int
    height: int

    @classmethod
    def of(cls, world, dice: str = "off") -> WorldRecipe:
        grasp = replace(world.grasp, miss_prob=0.0, slip_prob=0.0) if dice == "off" else world.grasp
        return cls(world.blanket, world.bed, world.physics, grasp, world.width, world.height)

    def build(self):
        from .world import BedWorld

        return BedWorld(self.blanket, self.bed, self.physics, self.grasp, self.width, self.height)


#: This process's trial worlds, by recipe (a few: one per robot and dice setting in use)
_WORLDS: dict[bytes, Any] = {}


def trial_world(recipe: WorldRecipe):
    """This process's trial world for ``recipe``, built at its first use."""
    key = pickle.dumps(recipe)
    world = _WORLDS.get(key)
    if world is None:
        if len(_WORLDS) >= 4:
            for old in _WORLDS.values():
                old.close()
            _WORLDS.clear()
        world = _WORLDS[key] = recipe.build()
    return world


@dataclass(frozen=True)
class Trial:
    """What every trial of one call shares: the world's recipe, the state to start from, and the pull dice."""

    recipe: WorldRecipe
    state: dict
    rng: np.random.Generator


def try_pull(trial: Trial, pull: tuple[np.ndarray, np.ndarray]) -> TrialOutcome:
    """One grasp-pull ``(grasp point, target)`` from ``trial.state``, on this process's trial world."""
    world = trial_world(trial.recipe)
    world.set_state(trial.state)
    grasp, target = pull
    try:
        for _ in world.grasp_pull_steps(grasp, target, copy.deepcopy(trial.rng)):
            pass
        outcome, detail = "ok", ""
    except DriverError as exc:
        outcome, detail = exc.reason, str(exc)
    cov = world.coverages()
    return TrialOutcome(outcome, {k: float(v) for k, v in cov.items()}, detail)


def run_trials(trial: Trial, pulls: Sequence[tuple[np.ndarray, np.ndarray]], engine=None) -> list[TrialOutcome]:
    """:func:`try_pull` for each of ``pulls``, in their order: in this process, or as Ray tasks on ``engine``
    (a :class:`bedtask.run.parallel.Engine`)."""
    if engine is None:
        return [try_pull(trial, p) for p in pulls]
    return [result for _, result in engine.ordered(try_pull, trial, list(pulls), window=len(pulls)).results()]
