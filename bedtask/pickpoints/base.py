"""The pick-point strategy interface: an observation in, a pixel (or a reason why not) out.

A :class:`PickPointStrategy` looks at one head-camera
:class:`~bedtask.types.Observation` taken from one long side of the bed and
proposes where to grasp the blanket: a :class:`~bedtask.types.PickPoint`
``(u, v)`` in image pixels.  The task turns that pixel into a 3-D grasp point
(:meth:`bedtask.manipulator.Manipulator.deproject`, the paper's mean-depth rule);
a strategy never deals with 3-D, robots or trees.

The contract
------------

* :meth:`PickPointStrategy.select` **never raises**.  It returns a
  :class:`PickPointResult` whose ``status`` is

  - ``"found"``: ``point`` holds the pick point, inside the image;
  - ``"none"``: there is no pick point; ``reason`` says why in a few words
    (``"corner hidden"``, ``"no blanket pixels on this side"``,
    ``"depth has no valid returns"``, ``"strategy error: ..."``);
  - ``"pending"``: the answer is not ready yet (a slow or asynchronous strategy,
    e.g. a person clicking on the image); ask again with :meth:`poll`.

  Bad input (a wrong-shaped image, NaN or all-zero depth) and bugs inside a
  strategy become ``"none"`` results with the reason, so a behaviour tree never
  sees an exception from a strategy.

* Implementations override :meth:`PickPointStrategy.propose` (the algorithm,
  free to raise :class:`ValueError` for input it cannot use); :meth:`select`
  wraps it with the checks above.  A proposal outside the image becomes ``"none"``.

* **Asynchronous strategies.**  The behaviour :class:`~bedtask.behaviours.SelectPickPoint`
  calls :meth:`start` once (from its ``initialise``), then :meth:`poll` once per
  tree tick (from its ``update``) until the result is not ``"pending"``, and
  :meth:`cancel` if it is pre-empted.  The defaults run :meth:`select` inside
  :meth:`start`, which is right for every strategy that answers at once; a slow
  one overrides :meth:`start`/:meth:`poll`/:meth:`cancel` (start a worker or
  show the image; report ``pending`` until it is done).

* **Seeds.**  :meth:`reset` is called with the rollout's seed before each
  rollout; a strategy that draws random numbers re-seeds there, so the same
  seed gives the same choices.

Strategies are registered by name in :data:`bedtask.pickpoints.STRATEGIES` and
built with their YAML parameters as keyword arguments.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..geometry import Workspace
from ..nodespec import Param
from ..types import BedGeometry, Observation, PickPoint, Side

#: The three answers a strategy can give.
Status = Literal["found", "none", "pending"]


@dataclass(frozen=True)
class PickPointResult:
    """What a strategy answered for one observation.

    ``status`` is ``"found"``, ``"none"`` or ``"pending"`` (see the module
    docstring); ``point`` is set only when found; ``reason`` explains a
    ``"none"`` (and may describe what a ``"pending"`` waits for);
    ``info`` carries strategy-specific extras for the record (scores, candidates).
    """

    status: Status
    point: PickPoint | None = None
    reason: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in ("found", "none", "pending"):
            raise ValueError(f"PickPointResult status must be 'found', 'none' or 'pending', got {self.status!r}")
        if (self.status == "found") != (self.point is not None):
            raise ValueError("a PickPointResult has a point exactly when its status is 'found'")

    @classmethod
    def found(cls, u: float | PickPoint, v: float | None = None, **info) -> PickPointResult:
        """A pick point at pixel ``(u, v)`` (or the given :class:`PickPoint`)."""
        point = u if isinstance(u, PickPoint) else PickPoint(float(u), float(v))
        return cls("found", point, "", dict(info))

    @classmethod
    def none(cls, reason: str, **info) -> PickPointResult:
        """No pick point, because ``reason``."""
        return cls("none", None, str(reason), dict(info))

    @classmethod
    def pending(cls, reason: str = "waiting", **info) -> PickPointResult:
        """Not decided yet; ``reason`` says what it waits for."""
        return cls("pending", None, str(reason), dict(info))

    @property
    def ok(self) -> bool:
        """True when a pick point was found."""
        return self.status == "found"

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        d: dict = {"status": self.status}
        if self.point is not None:
            d["u"], d["v"] = float(self.point.u), float(self.point.v)
        if self.reason:
            d["reason"] = self.reason
        if self.info:
            d["info"] = self.info
        return d


def observation_problem(obs: object, need_depth: bool = True) -> str | None:
    """Why ``obs`` cannot be used by a strategy, or ``None`` if it can.

    Checks the type, the shapes and dtypes against the intrinsics, and (with
    ``need_depth``) that the depth image is finite and has valid returns.
    """
    if not isinstance(obs, Observation):
        return f"not an Observation: {type(obs).__name__}"
    try:
        obs.validate()
    except ValueError as exc:
        return f"malformed observation: {exc}"
    except Exception as exc:  # noqa: BLE001 - e.g. an rgb that is not an array
        return f"malformed observation: {type(exc).__name__}: {exc}"
    return depth_problem(obs.depth) if need_depth else None


def depth_problem(depth: np.ndarray) -> str | None:
    """Why a (well-shaped) depth image cannot be used — NaN/inf values or no return at all — or ``None``."""
    if not np.all(np.isfinite(depth)):
        return "depth has NaN or infinite values"
    if not np.any(depth > 0):
        return "depth has no valid returns"
    return None


class PickPointStrategy(abc.ABC):
    """Observation -> pick point in pixels.  Subclasses implement :meth:`propose`.

    Class attributes: ``name`` (the registered name, recorded in results),
    ``needs_depth`` (whether :meth:`select` should refuse observations without
    valid depth), ``sim_only`` (it reads simulator truth from ``obs.info``),
    ``parallel_rollouts`` (whether a run may spread its rollouts over worker processes), ``PARAMS`` (the
    constructor's keyword arguments as
    :class:`~bedtask.nodespec.Param` specs: ``bedtask validate`` checks a task
    file's values against them, each at its line; ``None``: undeclared, only the
    names are checked) and ``validate_by_building`` (whether ``bedtask validate``
    may also build the strategy once, to find a combination of values its
    constructor refuses; ``False`` where building is expensive, e.g. loads a model).
    """

    name: str = "strategy"
    needs_depth: bool = True
    sim_only: bool = False
    PARAMS: dict[str, Param] | None = None
    validate_by_building: bool = True
    #: whether rollouts with this strategy may run in parallel worker processes (``False``: a person clicks)
    parallel_rollouts: bool = True

    def __init__(self) -> None:
        #: the bed the strategy works on (set by :func:`bedtask.pickpoints.make_strategy`)
        self.bed = BedGeometry()
        #: how far past the bed's centre line the robot's gripper reaches, m (the driver's, set by
        #: :func:`bedtask.pickpoints.make_strategy`; by default the :class:`~bedtask.geometry.Workspace`'s)
        self.robot_reach = Workspace.reach_beyond_centre
        self._result: PickPointResult | None = None

    def workspace(self, side: Side) -> Workspace:
        """What the robot can reach from ``side``: the driver's workspace, as far as a strategy knows it."""
        return Workspace(self.bed, side, reach_beyond_centre=self.robot_reach)

    # -- before the robot moves -----------------------------------------------
    def setup(self, driver) -> None:
        """Meet the robot's driver before anything moves (:class:`~bedtask.behaviours.SelectPickPoint` calls it
        at set-up): refuse, with a one-line ``ConfigError``, a driver the strategy cannot work with, or keep
        what it needs of it.  By default the strategy's ``check_camera(driver)``, where it has one (the
        ``learned`` strategy: a camera its network was not trained for)."""
        check = getattr(self, "check_camera", None)
        if callable(check):
            check(driver)

    # -- per rollout --------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Prepare for a new rollout started from ``seed`` (re-seed random number generators here)."""

    # -- the algorithm --------------------------------------------------------
    @abc.abstractmethod
    def propose(self, obs: Observation, side: Side) -> PickPointResult | PickPoint | None:
        """The strategy proper: a pick point for ``obs`` seen from ``side``.

        Return a :class:`PickPointResult`, a bare :class:`PickPoint`, or
        ``None`` (no point, reason unknown).  May raise ``ValueError`` with a
        message for input it cannot use; :meth:`select` turns it into a reason.
        """

    # -- the safe entry points the tree uses ------------------------------------
    def check_input(self, obs: Observation, side: Side | str) -> tuple[Side | None, PickPointResult | None]:
        """``(side, None)`` for usable input, else ``(None, a "none" result saying why)``."""
        try:
            side = Side.parse(side)
        except ValueError as exc:
            return None, PickPointResult.none(f"bad side: {exc}")
        problem = observation_problem(obs, need_depth=self.needs_depth)
        if problem is not None:
            return None, PickPointResult.none(problem)
        return side, None

    def select(self, obs: Observation, side: Side | str) -> PickPointResult:
        """:meth:`propose` with every failure turned into a ``"none"`` result; never raises."""
        side, refused = self.check_input(obs, side)
        if refused is not None:
            return refused
        try:
            raw = self.propose(obs, side)
        except ValueError as exc:
            return PickPointResult.none(str(exc) or "invalid input")
        except Exception as exc:  # noqa: BLE001 - a strategy must never raise into the tree
            return PickPointResult.none(f"strategy error: {type(exc).__name__}: {exc}")
        return self._checked(raw, obs)

    def start(self, obs: Observation, side: Side | str) -> None:
        """Begin selecting for ``obs`` (default: run :meth:`select` now and keep its answer)."""
        self._result = self.select(obs, side)

    def poll(self) -> PickPointResult:
        """The answer to the last :meth:`start`: ``"pending"`` until it is ready."""
        if self._result is None:
            return PickPointResult.none("poll() before start()")
        return self._result

    def cancel(self) -> None:
        """Abandon the selection in progress (default: forget it)."""
        self._result = None

    # -- helpers ----------------------------------------------------------------
    def _checked(self, raw, obs: Observation) -> PickPointResult:
        if raw is None:
            return PickPointResult.none("no pick point")
        if isinstance(raw, PickPoint):
            raw = PickPointResult.found(raw)
        if not isinstance(raw, PickPointResult):
            return PickPointResult.none(f"strategy error: propose() returned {type(raw).__name__}")
        if raw.status != "found":
            return raw
        u, v = raw.point.u, raw.point.v
        h, w = obs.depth.shape
        if not (np.isfinite(u) and np.isfinite(v)):
            return PickPointResult.none(f"pick point ({u}, {v}) is not finite", **raw.info)
        if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
            return PickPointResult.none(f"pick point ({u:.1f}, {v:.1f}) lies outside the {w}x{h} image",
                                        **raw.info)
        return raw

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
