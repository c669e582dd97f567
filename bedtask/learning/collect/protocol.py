"""The paper's data-collection protocol on the simulated robots: its settings (:class:`CollectConfig`), a
rollout's id and the side it starts at, the supervisor's short pulls and one whole rollout
(:func:`run_rollout`), labelled from the red mark.  See :mod:`bedtask.learning.collect`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ...errors import ConfigError, DriverError, DriverFault, GraspMissed, GraspSlipped
from ...types import Side
from ..dataset_writer import make_row, sample_id, write_images
from ..labels import label_from_rgb

#: Simulated robots collection knows, by the name used in sample rows.
ROBOT_DRIVERS = {"hsr": "sim-hsr", "fetch": "sim-fetch"}


@dataclass
class CollectConfig:
    """What to collect.  ``per_robot`` samples for each of ``robots``; ``pulls`` short pulls per
    rollout (so ``pulls + 1`` frames); pull fractions uniform in ``fraction``; rollout seeds
    ``seed, seed + 1, ...`` (the same seeds for every robot); ``threshold`` makes the success label."""

    robots: tuple[str, ...] = ("hsr", "fetch")
    per_robot: int = 1000
    pulls: int = 5
    fraction: tuple[float, float] = (0.3, 1.0)
    scatter: float = 0.03
    seed: int = 0
    blanket: str = "white"
    threshold: float = 0.9
    extra: dict = field(default_factory=dict)

    def validate(self) -> None:
        for r in self.robots:
            if r not in ROBOT_DRIVERS:
                raise ConfigError(f"unknown robot {r!r} for collection; expected one of: {', '.join(ROBOT_DRIVERS)}")
        if len(set(self.robots)) != len(self.robots) or not self.robots:
            raise ConfigError("robots must be a non-empty list without repeats")
        if self.per_robot < 1:
            raise ConfigError(f"per_robot must be at least 1, got {self.per_robot}")
        if self.pulls < 0:
            raise ConfigError(f"pulls must be >= 0, got {self.pulls}")
        lo, hi = self.fraction
        if not 0.0 < lo <= hi <= 1.5:
            raise ConfigError(f"fraction must be 0 < low <= high <= 1.5, got {self.fraction}")
        if not 0.0 <= self.threshold <= 1.0:
            raise ConfigError(f"threshold must be in [0, 1], got {self.threshold}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["robots"], d["fraction"] = list(self.robots), list(self.fraction)
        return d


def rollout_id(robot: str, seed: int) -> str:
    return f"{robot}-{int(seed):05d}"


def rollout_side(seed: int) -> Side:
    """The side the robot starts at in rollout ``seed`` (half the rollouts each)."""
    return Side.BOTTOM if np.random.default_rng([int(seed), 40503]).random() < 0.5 else Side.TOP


def robot_reach(robot: str) -> float:
    """How far past the bed's centre line the simulated ``robot`` reaches (m): the labeller's half
    (the ``reach_beyond_centre`` its driver class declares, found through the driver registry)."""
    from ...registry import DRIVERS

    if robot not in ROBOT_DRIVERS:
        raise ConfigError(f"unknown robot {robot!r} in the dataset; expected one of: {', '.join(ROBOT_DRIVERS)}")
    return DRIVERS.get(ROBOT_DRIVERS[robot]).reach_beyond_centre


def short_pull_goal(corner, target, rng: np.random.Generator, cfg: CollectConfig, workspace) -> np.ndarray:
    """Where the supervisor's short pull of ``corner`` ends: a random fraction (``cfg.fraction``, drawn from
    ``rng``) of the way to ``target`` (the ideal pull's), scattered sideways by ``cfg.scatter`` (m), at the
    target's height, inside ``workspace`` (a :class:`~bedtask.geometry.Workspace`).  Simulated collection's
    supervisor and ``bedtask ros-sim``'s operator pulls both draw their pulls with it."""
    corner, target = np.asarray(corner, float), np.asarray(target, float)
    f = rng.uniform(*cfg.fraction)
    goal = corner + f * (target - corner)
    goal[:2] += rng.normal(0.0, cfg.scatter, 2)
    goal[2] = target[2]
    lo, hi = workspace.bounds()
    return np.clip(goal, lo + 1e-3, hi - 1e-3)


def run_rollout(driver, robot: str, seed: int, cfg: CollectConfig, skip: set[str], root: Path, emit,
                limit: int | None = None) -> int:
    """One rollout of the protocol on ``driver``; ``emit(row)`` for every new sample (images already
    written under ``root``); samples whose id is in ``skip`` are not written again, and the rollout
    stops after ``limit`` new samples (the last one a robot needs).  Returns the number of new samples."""
    from ...manipulator import wait

    side = rollout_side(seed)
    rid = rollout_id(robot, seed)
    try:
        driver.reset(seed=seed, side=side)
    except DriverFault:
        return 0  # no acceptable toss for this seed (the corner stayed hidden): the seed gives no frames
    sup = np.random.default_rng([int(seed), 1000003])
    new = 0
    for pull in range(cfg.pulls + 1):
        if limit is not None and new >= limit:
            break
        if pull > 0:
            corner, target = driver.ideal_pull()
            try:
                goal = short_pull_goal(corner, target, sup, cfg, driver.workspace())
                wait(driver.start_grasp_pull(corner, goal))
            except (GraspMissed, GraspSlipped):
                pass  # the frame after a failed grasp is still a frame
            except DriverError:
                break  # the corner went out of reach: this rollout is over
        sid = sample_id(rid, pull)
        obs = driver.observe()  # also for a skipped sample: the sensor noise follows the observation count
        if sid in skip:
            continue
        truth = obs.info["truth"]
        k = truth["nearest"]
        label = label_from_rgb(obs, side, driver.bed, reach_beyond_centre=driver.reach_beyond_centre)
        row = make_row(robot=robot, blanket=cfg.blanket, seed=seed, rollout=rid, pull=pull, obs=obs, label=label,
                       truth_uv=truth["uv"][k], truth_visible=truth["visible"][k],
                       side_coverage=truth["side_coverage"], coverage=truth["coverage"], threshold=cfg.threshold)
        write_images(root, row, obs.rgb, obs.depth)
        emit(row)
        new += 1
    return new
