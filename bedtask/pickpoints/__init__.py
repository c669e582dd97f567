"""Pick-point strategies: observation -> pixel to grasp, registered by name.

=========  ===================================================================
name       what it does
=========  ===================================================================
oracle     the nearest free blanket corner, from simulator truth (sim only)
random     a uniformly random blanket pixel on the robot's half of the bed
analytic   the highest reachable blanket point, from depth (paper's baseline)
harris     the Harris corner on the bed nearest the image's bottom right
human      a person's click on the depth image in a web page (asynchronous)
learned    the paper's grasp network: a pick point found in the depth image
lookahead  the best of k candidates, each grasp-pull tried on a copy of the simulation (sim only)
=========  ===================================================================

Each strategy is one module with one :class:`PickPointStrategy` subclass,
registered below with a lazy ``"module:Class"`` entry.  Other packages add theirs through the
``bedtask.strategies`` entry-point group, and ``package.module:Class`` names one anywhere a name is taken
(see :mod:`bedtask.registry`).

Build one with :func:`make_strategy` (``name`` and YAML parameters); unknown
names get "did you mean", unknown parameters list the accepted ones.
"""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from ..nodespec import params_problem, what_is
from ..registry import Registry
from ..types import BedGeometry
from .base import PickPointResult, PickPointStrategy, observation_problem


def _strategy_problem(obj) -> str | None:
    """Why a loaded plug-in is not a strategy: not a :class:`PickPointStrategy` subclass, or bad ``PARAMS``."""
    if not (isinstance(obj, type) and issubclass(obj, PickPointStrategy)):
        return f"is {what_is(obj)}, not a PickPointStrategy subclass"
    return params_problem(getattr(obj, "PARAMS", None), obj)


#: Strategies by name: the built-ins below, the ``bedtask.strategies`` entry points, any registered from code.
STRATEGIES = Registry("pick-point strategy", group="bedtask.strategies", check=_strategy_problem)
STRATEGIES.register("oracle", "bedtask.pickpoints.oracle:OracleStrategy")
STRATEGIES.register("random", "bedtask.pickpoints.random:RandomStrategy")
STRATEGIES.register("analytic", "bedtask.pickpoints.analytic:AnalyticStrategy")
STRATEGIES.register("harris", "bedtask.pickpoints.harris:HarrisStrategy")
STRATEGIES.register("human", "bedtask.pickpoints.human:HumanStrategy")
STRATEGIES.register("learned", "bedtask.pickpoints.learned:LearnedStrategy")
STRATEGIES.register("lookahead", "bedtask.pickpoints.lookahead:LookaheadStrategy")


def make_strategy(name: str, params: dict[str, Any] | None = None, bed: BedGeometry | None = None,
                  robot_reach: float | None = None) -> PickPointStrategy:
    """Build the strategy registered as ``name`` with ``params``, for ``bed`` and a robot whose gripper
    reaches ``robot_reach`` m past the bed's centre line (a driver's ``reach_beyond_centre``; ``None``: the
    :class:`~bedtask.geometry.Workspace` default, the HSR's 5 cm).

    Raises :class:`~bedtask.errors.ConfigError` naming the problem: an unknown
    name, an unknown parameter (listing the accepted ones) or a bad value.
    """
    try:
        strategy = STRATEGIES.create(name, **(params or {}))
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"pick-point strategy {name!r}: {exc}") from None
    if not isinstance(strategy, PickPointStrategy):
        raise ConfigError(f"pick-point strategy {name!r} built a {type(strategy).__name__}, not a PickPointStrategy")
    strategy.bed = bed or BedGeometry()
    if robot_reach is not None:
        strategy.robot_reach = float(robot_reach)
    if strategy.name == PickPointStrategy.name:
        strategy.name = name
    return strategy


__all__ = ["STRATEGIES", "PickPointResult", "PickPointStrategy", "make_strategy", "observation_problem"]
