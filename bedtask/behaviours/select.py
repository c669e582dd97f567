"""Choosing where to grasp: :class:`SelectPickPoint` asks a pick-point strategy for a pixel."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from py_trees.common import Status

from ..errors import ConfigError
from ..nodespec import Param
from ..pickpoints import STRATEGIES, PickPointResult, PickPointStrategy, make_strategy
from ..types import Observation
from .base import NAMESPACE, BedBehaviour


class SelectPickPoint(BedBehaviour):
    """Ask a pick-point strategy where to grasp, in the latest ``observation``.

    The strategy is the run's (``setup(strategy=...)``) unless the node names
    its own with ``strategy`` (and ``params``).  ``initialise`` calls
    ``strategy.start(obs, side)``; ``update`` polls it: ``RUNNING`` while it is
    ``pending`` (a slow strategy, e.g. a person clicking), ``SUCCESS`` with the
    :class:`~bedtask.pickpoints.PickPointResult` written to ``pick``, or
    ``FAILURE`` with reason ``no_pick_point`` and the strategy's reason as
    detail.  Pre-empting it cancels the strategy.
    """

    PARAMS = {
        "strategy": Param("str", None, "use this strategy instead of the run's", nullable=True,
                          check=STRATEGIES.problem),
        "params": Param("mapping", None, "parameters of that strategy", nullable=True),
    }
    READS = {"observation": f"{NAMESPACE}/observation"}
    WRITES = {"pick": f"{NAMESPACE}/pick"}

    def __init__(self, name: str = "SelectPickPoint", strategy: str | None = None, params: dict | None = None,
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        if strategy is not None and strategy not in STRATEGIES:
            raise STRATEGIES.unknown(strategy)
        if params and strategy is None:
            raise ConfigError(f"{name}: 'params' needs 'strategy' (the run's strategy takes its parameters "
                              "from the run configuration)")
        self.strategy_name = strategy
        self.strategy_params = dict(params or {})
        self.strategy: PickPointStrategy | None = None
        self._started = False
        self._error = ""

    def setup(self, **kwargs: Any) -> None:
        """Take the driver and the run's ``strategy``, or build the node's own."""
        super().setup(**kwargs)
        if self.strategy_name is not None:
            self.strategy = make_strategy(self.strategy_name, self.strategy_params, bed=self.driver.bed,
                                          robot_reach=self.driver.reach_beyond_centre)
        else:
            strategy = kwargs.get("strategy")
            if not isinstance(strategy, PickPointStrategy):
                raise ConfigError(f"{self.name}: setup() needs strategy=<a PickPointStrategy> (or give the node "
                                  f"a 'strategy' parameter), got {type(strategy).__name__}")
            self.strategy = strategy
        self.strategy.setup(self.driver)

    def initialise(self) -> None:
        self._started, self._error = False, "strategy error"
        if self.held():
            return
        obs = self.read("observation", None)
        if not isinstance(obs, Observation):
            return
        side = obs.side or self.driver.side
        try:
            self.strategy.start(obs, side if side is not None else "")
            self._started = True
        except Exception as exc:  # noqa: BLE001 - a strategy must never raise into the tree
            self._error = f"strategy error: {type(exc).__name__}: {exc}"
        self.feedback_message = f"asked {self.strategy.name}"

    def update(self) -> Status:
        if self.held():
            return self.halt()
        if not self._started:
            if not isinstance(self.read("observation", None), Observation):
                return self.fail("no_observation", "no observation on the blackboard (run Perceive first)")
            result = PickPointResult.none(self._error)
        else:
            try:
                result = self.strategy.poll()
            except Exception as exc:  # noqa: BLE001
                result = PickPointResult.none(f"strategy error: {type(exc).__name__}: {exc}")
            if not isinstance(result, PickPointResult):
                result = PickPointResult.none(f"strategy error: poll() returned {type(result).__name__}")
        if result.status == "pending":
            self.feedback_message = f"{self.strategy.name}: {result.reason or 'waiting'}"
            return Status.RUNNING
        self._started = False
        result = replace(result, info={"strategy": self.strategy.name, **result.info})
        self.write("pick", result)
        if result.ok:
            self.feedback_message = f"{self.strategy.name}: pick point ({result.point.u:.0f}, {result.point.v:.0f})"
            return Status.SUCCESS
        return self.fail("no_pick_point", result.reason)

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._started:
            try:
                self.strategy.cancel()
            except Exception:  # noqa: BLE001 - cancelling must not raise into the tree
                pass
            self._started = False
