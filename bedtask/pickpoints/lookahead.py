"""``lookahead``: the candidate pick point whose grasp-pull, tried on a copy of the simulation, covers most.

Simulation only.  At each attempt the strategy gathers ``k`` candidate pick points: first the answers of the
strategies named in ``candidates`` (in order; by default ``oracle`` and ``analytic``, the highest reachable
point), then random blanket pixels on the robot's half of the bed (``random``'s rule) until there are ``k``.
For each it makes the grasp-pull the task's :class:`~bedtask.behaviours.GraspPull` would make (the grasp point
by the driver's :meth:`~bedtask.manipulator.Manipulator.deproject`, the target by
:class:`~bedtask.pulltarget.PullTarget`, GraspPull's rule, at its default parameters) and asks the driver to
try them all from its current state on copies of it (:class:`bedtask.manipulator.TrialPulls`, capability
:data:`~bedtask.manipulator.TRIAL_PULLS`); the real state is left exactly as it was, and the robot then makes
the chosen grasp-pull for real.

The choice: the highest ground-truth coverage of the robot's half of the bed after the trial (a pull the
robot would refuse scores below any other); coverages within ``tie`` of the best count as equal, and of those
the earliest candidate wins, so a sample must beat the named strategies' answers by more than ``tie`` to be
taken.  ``info["lookahead"]`` records every candidate (its source, pixel, trial outcome and near-side coverage)
and the chosen one.

The strategy meets its driver at set-up (:meth:`LookaheadStrategy.setup`, the hook
:class:`~bedtask.behaviours.SelectPickPoint` calls with the driver before the robot moves); a driver without
the capability is refused there with one line.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError, InvalidTarget
from ..manipulator import TRIAL_PULLS, TrialOutcome, TrialPulls
from ..nodespec import Param, described
from ..pulltarget import PullTarget
from ..types import Observation, Side
from .base import PickPointResult, PickPointStrategy
from .params import check_choice, check_int, check_number, choice, integer, number

#: Strategies that cannot be candidates: the lookahead itself, and a person's clicks (asynchronous).
NOT_CANDIDATES = ("lookahead", "human")


def candidates_problem(value) -> str | None:
    """Why ``value`` is not a list of distinct registered strategy names that may be candidates, or ``None``."""
    from . import STRATEGIES

    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        return f"must be a list of strategy names, got {value!r}"
    for name in value:
        if name in NOT_CANDIDATES:
            return f"cannot name {name!r} (it cannot be a candidate)"
        problem = STRATEGIES.problem(name)
        if problem:
            return problem
    if len(set(value)) != len(value):
        return f"names a strategy twice: {list(value)!r}"
    return None


#: the pull each candidate is trialled with: :class:`~bedtask.behaviours.GraspPull`'s rule at its defaults
PULL = PullTarget()


class LookaheadStrategy(PickPointStrategy):
    """The best of ``k`` candidate pick points, each tried on a copy of the simulation (registered as
    ``lookahead``; see the module docstring).

    Parameters
    ----------
    k:
        candidate pick points per attempt: the ``candidates`` strategies' answers, then random blanket pixels.
    candidates:
        the strategies whose answers come first, in order (ties go to the earlier); ``[]``: samples only.
    seed:
        mixed with the rollout's seed for the random samples.
    tie:
        near-side coverages within this of the best count as a tie: the earliest candidate wins.
    dice:
        ``"off"``: the grasp model's chance misses and slips never happen in a trial (the physics decides);
        ``"real"``: each trial draws the dice the real grasp-pull will draw (it foretells the outcome).
    workers:
        Ray workers the trials run on; ``0`` (default): one after another in this process (a run's rollouts
        already take one worker per core).
    """

    name = "lookahead"
    sim_only = True
    PARAMS = {
        "k": integer(6, "candidate pick points per attempt: the strategies' answers, then random blanket pixels",
                     lo=1),
        "candidates": Param("list", ["oracle", "analytic"], "strategies whose answers are the first candidates, "
                            "in order (ties go to the earlier)",
                            check=described(candidates_problem, "of strategy names, not lookahead or human")),
        "seed": integer(0, "mixed with the rollout's seed for the random samples"),
        "tie": number(0.005, "near-side coverages within this of the best tie: the earliest candidate wins",
                      lo=0.0, hi=1.0),
        "dice": choice("off", "the grasp model's chance misses and slips in the trials: off, or the real grasp's",
                       ("off", "real")),
        "workers": integer(0, "Ray workers the trials run on; 0: one after another in this process"),
    }

    def __init__(self, k: int = 6, candidates: list[str] = ["oracle", "analytic"], seed: int = 0,  # noqa: B006 - copied
                 tie: float = 0.005, dice: str = "off", workers: int = 0) -> None:
        super().__init__()
        self.k = check_int("lookahead", "k", k, 1)
        problem = candidates_problem(candidates)
        if problem:
            raise ValueError(f"lookahead: candidates {problem}")
        self.candidates = list(candidates)
        self.seed = check_int("lookahead", "seed", seed, 0)
        self.tie = check_number("lookahead", "tie", tie, 0.0, 1.0)
        self.dice = check_choice("lookahead", "dice", dice, ("off", "real"))
        self.workers = check_int("lookahead", "workers", workers, 0)
        self.driver: TrialPulls | None = None
        self._sources: list[PickPointStrategy] | None = None
        self._sampler = None
        self._rng = np.random.default_rng([self.seed])

    # -- set-up ---------------------------------------------------------------------------------------
    def setup(self, driver) -> None:
        """Take ``driver`` for the trials (called at set-up, before the robot moves); one line if it cannot
        try grasp-pulls on copies of its state."""
        if TRIAL_PULLS not in getattr(driver, "capabilities", ()) or not isinstance(driver, TrialPulls):
            raise ConfigError(f"pick-point strategy 'lookahead' needs a simulated driver that can try grasp-pulls "
                              f"on a copy of its state (capability {TRIAL_PULLS!r}); "
                              f"{type(driver).__name__} has none")
        self.driver = driver
        for source in self.sources():
            source.setup(driver)

    def sources(self) -> list[PickPointStrategy]:
        """The ``candidates`` strategies, built at first use for this strategy's bed and reach."""
        if self._sources is None:
            from . import make_strategy
            from .random import RandomStrategy

            self._sources = [make_strategy(n, {}, bed=self.bed, robot_reach=self.robot_reach)
                             for n in self.candidates]
            self._sampler = RandomStrategy(seed=self.seed)
            self._sampler.bed, self._sampler.robot_reach = self.bed, self.robot_reach
        return self._sources

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the samples (and the candidate strategies) from the rollout's ``seed``."""
        self._rng = np.random.default_rng([self.seed] if seed is None else [self.seed, int(seed)])
        for source in self.sources():
            source.reset(seed)

    def close(self) -> None:
        """Close the candidate strategies that have a ``close()``."""
        for source in self._sources or []:
            close = getattr(source, "close", None)
            if callable(close):
                close()

    # -- the algorithm --------------------------------------------------------------------------------
    def propose(self, obs: Observation, side: Side) -> PickPointResult:
        if self.driver is None:
            return PickPointResult.none("no driver to try grasp-pulls on (set the strategy up with a driver "
                                        f"that declares {TRIAL_PULLS!r})")
        cands = self.gather(obs, side)
        if not cands:
            return PickPointResult.none("no candidate pick points")
        outcomes = self.trial(obs, side, cands)
        scores = [o.coverage.get(side.value, 0.0) if o.outcome not in ("unreachable", "invalid_target") else -1.0
                  for o in outcomes]
        best = choose(scores, self.tie)
        record = [{"source": s, "uv": [round(u, 1), round(v, 1)], "outcome": o.outcome,
                   "coverage": round(c, 4)} for (s, u, v), o, c in zip(cands, outcomes, scores, strict=True)]
        source, u, v = cands[best]
        return PickPointResult.found(u, v, source=source, lookahead={"chosen": best, "candidates": record})

    def gather(self, obs: Observation, side: Side) -> list[tuple[str, float, float]]:
        """The candidates ``(source, u, v)``: the strategies' answers (distinct pixels), then samples up to ``k``."""
        out: list[tuple[str, float, float]] = []
        for source in self.sources():
            if len(out) >= self.k:
                break
            result = source.select(obs, side)
            if result.ok and all((u, v) != (result.point.u, result.point.v) for _, u, v in out):
                out.append((source.name, float(result.point.u), float(result.point.v)))
        missing = self.k - len(out)
        if missing > 0:
            try:
                vs, us = np.nonzero(self._sampler.candidates(obs, side))
            except ValueError:
                vs = us = np.zeros(0, int)
            taken = {(round(u), round(v)) for _, u, v in out}
            for i in self._rng.permutation(len(us)):
                if missing == 0:
                    break
                if (int(us[i]), int(vs[i])) not in taken:
                    out.append(("sample", float(us[i]), float(vs[i])))
                    missing -= 1
        return out

    def trial(self, obs: Observation, side: Side, cands: list[tuple[str, float, float]]) -> list[TrialOutcome]:
        """The driver's trial outcome of each candidate's grasp-pull (a pixel without depth: ``invalid_target``)."""
        pulls, slots = [], []
        outcomes: list[TrialOutcome | None] = []
        for _, u, v in cands:
            try:
                grasp = np.asarray(self.driver.deproject(obs, u, v), float)
            except InvalidTarget as exc:
                outcomes.append(TrialOutcome(exc.reason, {}, str(exc)))
                continue
            slots.append(len(outcomes))
            outcomes.append(None)
            pulls.append((grasp, PULL.choose(obs, side, grasp, self.bed)[0]))
        for slot, outcome in zip(slots, self.driver.trial_grasp_pulls(pulls, workers=self.workers, dice=self.dice),
                                 strict=True):
            outcomes[slot] = outcome
        return outcomes  # type: ignore[return-value]

    def __repr__(self) -> str:
        return f"LookaheadStrategy(k={self.k}, candidates={self.candidates!r}, dice={self.dice!r})"


def choose(scores: list[float], tie: float) -> int:
    """The index of the earliest score within ``tie`` of the best."""
    best = max(scores)
    return next(i for i, s in enumerate(scores) if s >= best - tie)
