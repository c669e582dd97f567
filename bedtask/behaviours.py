"""The bed-making behaviours: py_trees nodes that drive a :class:`~bedtask.manipulator.Manipulator`.

=================  ==========================================================
behaviour          what it does (blackboard keys it writes)
=================  ==========================================================
MoveToSide         drive the base to a long side (``/bed/side``)
Perceive           capture a head-camera RGB-D observation (``/bed/observation``)
SelectPickPoint    ask a pick-point strategy for a pixel (``/bed/pick``)
GraspPull          grasp at the pick point's 3-D point and pull to the nearest
                   uncovered bed corner on this side (``/bed/grasp``)
CheckCoverage      is the near side covered enough? a pluggable checker (``/bed/check``)
MeasureCoverage    the paper's metric from the top-down camera (``/bed/coverage``)
RecordAttempt      decorator: one grasp attempt's record, appended to ``/bed/attempts``
=================  ==========================================================

Resources are injected the py_trees_ros way, through ``setup(**kwargs)``:
``BehaviourTree.setup(driver=..., strategy=..., images=...)`` hands every node
the driver (required), the run's pick-point strategy (for
:class:`SelectPickPoint`) and an optional :class:`~bedtask.media.ImageSink`.

Long actions follow the py_trees_ros action-client pattern
(:class:`DriverAction`): ``initialise`` starts the driver action, ``update``
polls it once per tick and returns ``RUNNING`` with the action's feedback as
``feedback_message``, and ``terminate`` cancels it only when the behaviour is
pre-empted (``new_status == INVALID``) while the action still runs.

Failures never raise into the tree.  A failing behaviour returns ``FAILURE``
and writes ``/bed/failure`` = ``{"node", "reason", "detail"}``, where
``reason`` is the short machine-readable word of :mod:`bedtask.errors`
(``grasp_missed``, ``grasp_slipped``, ``unreachable``, ``invalid_target``,
``driver_fault``, ``timeout``) or of the task (``no_pick_point``,
``not_covered``, ``no_observation``, ``cancelled``).

A :class:`~bedtask.errors.DriverFault` (the robot itself failed: an aborted or silent controller, a lost
camera, tf or master, a :class:`~bedtask.errors.DriverTimeout`) is no outcome of the task: the behaviour
that meets it latches it at ``/bed/fault`` = ``{type, reason, message, node}`` (:func:`latch_fault`; the
first one is kept) and fails; from then on no behaviour sends a goal or reads a sensor (each one that
would fails at once, recording nothing), :class:`RecordAttempt` records the attempt during which it
happened with status and outcome ``fault`` and opens no other, and the runner ends the rollout after that
tick (status ``fault``).

Every node declares its parameters (``PARAMS``) and blackboard ports
(``READS``/``WRITES``, port -> default key; see :mod:`bedtask.nodespec`), so
YAML trees are validated before they are built and a port can be moved to
another key with ``keys={port: key}``.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
import py_trees
from py_trees.common import Access, Status

from .checkers import CHECKERS, CoverageChecker, make_checker
from .coverage import SHEET_HSV, image_coverage, segment_sheet
from .errors import ConfigError, DriverError, DriverFault, InvalidTarget, NoTopCamera, TargetUnreachable
from .geometry import project
from .manipulator import ActionHandle, Manipulator
from .media import ImageSink, draw_attempt
from .nodespec import Param, at_least, between
from .pickpoints import STRATEGIES, PickPointResult, PickPointStrategy, make_strategy
from .types import ActionState, GraspResult, Observation, Side

#: The blackboard namespace of the task.
NAMESPACE = "/bed"

_MISSING = object()

#: Where the first :class:`~bedtask.errors.DriverFault` of a rollout is latched.
FAULT_KEY = f"{NAMESPACE}/fault"


def fault_record(exc: BaseException, node: str | None, during: str = "tree") -> dict:
    """The one-line record of a fault: ``{type, reason, message, node, during}`` (``during``: ``tree`` or
    ``reset``)."""
    message = " ".join(str(exc).split()) or type(exc).__name__
    return {"type": type(exc).__name__, "reason": getattr(exc, "reason", "driver_fault"), "message": message,
            "node": node, "during": during}


def latch_fault(exc: BaseException, node: str | None, during: str = "tree") -> dict:
    """Latch ``exc`` as the rollout's fault at ``/bed/fault`` unless one is latched already; the latched one."""
    storage = py_trees.blackboard.Blackboard.storage
    if storage.get(FAULT_KEY) is None:
        storage[FAULT_KEY] = fault_record(exc, node, during)
    return storage[FAULT_KEY]


def latched_fault() -> dict | None:
    """The rollout's latched fault (:func:`latch_fault`), or ``None``."""
    return py_trees.blackboard.Blackboard.storage.get(FAULT_KEY)


def _jsonable(x: Any) -> Any:
    """Numpy arrays and scalars as plain lists and floats (for records)."""
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float):
        return round(x, 6)
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


# --------------------------------------------------------------------------- base classes


def _check_camera(part: Any, driver: Manipulator) -> None:
    """Let a strategy or checker that reads images of one size (the learned ones) refuse the driver's camera
    at setup, before the robot moves (``check_camera``; a ``ConfigError`` naming the sizes)."""
    check = getattr(part, "check_camera", None)
    if callable(check):
        check(driver)


class BedBehaviour(py_trees.behaviour.Behaviour):
    """Base of the task's behaviours: declared ports on a blackboard client, the injected driver,
    and :meth:`fail` to end with a recorded reason.

    ``keys`` maps port names to blackboard keys, overriding the defaults in
    ``READS``/``WRITES``; every behaviour also writes the ``failure`` port.
    """

    PARAMS: dict[str, Param] = {}
    READS: dict[str, str] = {}
    WRITES: dict[str, str] = {}
    #: every behaviour may record why it failed
    COMMON_WRITES = {"failure": f"{NAMESPACE}/failure"}

    def __init__(self, name: str, keys: dict[str, str] | None = None) -> None:
        super().__init__(name=name)
        self.keys = self.resolve_keys(keys)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        writes = self.all_writes()
        for port, key in self.keys.items():
            self.blackboard.register_key(key=key, access=Access.WRITE if port in writes else Access.READ)
        self.driver: Manipulator | None = None
        self.images: ImageSink | None = None

    @classmethod
    def all_writes(cls) -> dict[str, str]:
        """The write ports, including the common ``failure`` port."""
        return {**cls.WRITES, **cls.COMMON_WRITES}

    @classmethod
    def resolve_keys(cls, keys: dict[str, str] | None) -> dict[str, str]:
        """Port -> key after applying ``keys``; raises ``ConfigError`` for an unknown port."""
        ports = {**cls.READS, **cls.all_writes()}
        for port in keys or {}:
            if port not in ports:
                raise ConfigError(f"{cls.__name__} has no blackboard port {port!r} "
                                  f"(ports: {', '.join(sorted(ports)) or 'none'})")
        return {**ports, **(keys or {})}

    # -- setup: resources are injected here ----------------------------------
    def setup(self, **kwargs: Any) -> None:
        """Take the ``driver`` (required) and ``images`` (optional) resources from ``kwargs``."""
        driver = kwargs.get("driver")
        if not isinstance(driver, Manipulator):
            raise ConfigError(f"{self.name}: setup() needs driver=<a Manipulator>, got {type(driver).__name__}")
        self.driver = driver
        self.images = kwargs.get("images")

    # -- blackboard helpers -----------------------------------------------------
    def read(self, port: str, default: Any = _MISSING) -> Any:
        """The value at ``port``'s key; ``default`` if it is not on the blackboard (else ``KeyError``)."""
        key = self.keys[port]
        if not self.blackboard.exists(key):
            if default is _MISSING:
                raise KeyError(f"{self.name}: blackboard key {key} (port {port!r}) has not been written")
            return default
        return self.blackboard.get(key)

    def write(self, port: str, value: Any) -> None:
        """Set ``port``'s key to ``value``."""
        self.blackboard.set(self.keys[port], value)

    def fail(self, reason: str, detail: str = "") -> Status:
        """Record ``/bed/failure`` = ``{node, reason, detail}`` and return ``FAILURE``."""
        self.write("failure", {"node": self.name, "reason": reason, "detail": detail})
        self.feedback_message = f"{reason}: {detail}" if detail else reason
        return Status.FAILURE

    def fault(self, exc: DriverFault) -> Status:
        """Latch ``exc`` as the rollout's fault (:func:`latch_fault`), record it as the failure, fail."""
        latch_fault(exc, self.name)
        return self.fail(exc.reason, " ".join(str(exc).split()))

    def held(self) -> bool:
        """Whether the rollout has faulted: then the behaviour touches the robot no more (see :meth:`halt`)."""
        return latched_fault() is not None

    def halt(self) -> Status:
        """Fail at once, recording nothing, because the robot faulted (no goal sent, no sensor read)."""
        self.feedback_message = "not run: the robot faulted"
        return Status.FAILURE


class DriverAction(BedBehaviour):
    """A behaviour around one non-blocking driver action (the py_trees_ros action-client pattern).

    Subclasses implement :meth:`start` (returns the driver's
    :class:`~bedtask.manipulator.ActionHandle`; may raise a
    :class:`~bedtask.errors.DriverError` to refuse at once) and may override
    :meth:`succeeded` / :meth:`failed`.
    """

    def __init__(self, name: str, keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        self.handle: ActionHandle | None = None
        self.refused: DriverError | None = None

    def start(self) -> ActionHandle:
        """Send the goal: start the driver action and return its handle."""
        raise NotImplementedError

    def succeeded(self, result: Any) -> Status:
        """Handle the action's result (default: ``SUCCESS``)."""
        return Status.SUCCESS

    def failed(self, error: DriverError) -> Status:
        """Handle the action's typed failure (default: fail with its reason; a fault is latched)."""
        if isinstance(error, DriverFault):
            return self.fault(error)
        return self.fail(error.reason, str(error))

    def initialise(self) -> None:
        """Start the action; a refusal is kept and reported by the first :meth:`update`.  After a fault no
        goal is sent."""
        self.handle, self.refused = None, None
        if self.held():
            self.feedback_message = "not sent: the robot faulted"
            return
        try:
            self.handle = self.start()
        except DriverError as exc:
            self.refused = exc
        self.feedback_message = "sent" if self.handle is not None else "refused"

    def update(self) -> Status:
        """Poll the action once: ``RUNNING`` with its feedback, then its outcome."""
        if self.handle is None and self.refused is None and self.held():
            return self.halt()
        if self.refused is not None:
            return self.failed(self.refused)
        if self.handle is None:
            return self.fail("driver_fault", "the driver returned no action handle")
        fb = self.handle.poll()
        self.feedback_message = fb.message
        if fb.state is ActionState.RUNNING:
            return Status.RUNNING
        if fb.state is ActionState.SUCCEEDED:
            return self.succeeded(self.handle.result())
        if fb.state is ActionState.FAILED:
            return self.failed(self.handle.error)
        return self.fail("cancelled", f"{self.handle.name} was cancelled")

    def terminate(self, new_status: Status) -> None:
        """Cancel the action if this behaviour is pre-empted while it runs."""
        if new_status == Status.INVALID and self.handle is not None and not self.handle.state.done:
            self.handle.cancel()
            self.feedback_message = f"{self.handle.name}: cancelled (pre-empted)"


# --------------------------------------------------------------------------- the behaviours


class MoveToSide(DriverAction):
    """Drive the robot's base to a long side of the bed.

    ``SUCCESS`` when it has arrived (writes the side's name to ``side``);
    ``FAILURE`` with the driver's reason otherwise.  Pre-empting it stops the base.
    """

    PARAMS = {"side": Param("str", doc="the long side to go to", choices=("bottom", "top"))}
    WRITES = {"side": f"{NAMESPACE}/side"}

    def __init__(self, name: str = "MoveToSide", *, side: str, keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        self.side = Side.parse(side)

    def start(self) -> ActionHandle:
        return self.driver.start_move_to_side(self.side)

    def succeeded(self, result: Any) -> Status:
        self.write("side", self.side.value)
        self.feedback_message = f"at the {self.side.value} side"
        return Status.SUCCESS


class Perceive(BedBehaviour):
    """Capture an RGB-D observation from the head camera and write it to ``observation``.

    ``FAILURE`` (``driver_fault``) if the camera cannot be read or returns a malformed image.
    """

    WRITES = {"observation": f"{NAMESPACE}/observation"}

    def __init__(self, name: str = "Perceive", keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)

    def update(self) -> Status:
        if self.held():
            return self.halt()
        try:
            obs = self.driver.observe()
            obs.validate()
        except DriverFault as exc:
            return self.fault(exc)
        except DriverError as exc:
            return self.fail(exc.reason, str(exc))
        except (ValueError, AttributeError) as exc:
            return self.fail("driver_fault", f"malformed observation: {exc}")
        self.write("observation", obs)
        self.feedback_message = f"observed from the {obs.side.value if obs.side else '?'} side"
        return Status.SUCCESS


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
        _check_camera(self.strategy, self.driver)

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


class GraspPull(DriverAction):
    """Grasp the blanket at the pick point and pull it to the nearest uncovered bed corner on this side.

    The grasp point is ``driver.deproject(obs, u, v)`` (the paper's mean depth
    of a ±10 px window, of the surface seen at the pixel).  The pull target is chosen from the two bed-top
    corners on the robot's side, (head, foot): a corner is *uncovered* when the
    sheet (:func:`~bedtask.coverage.segment_sheet`) fills more than
    ``uncovered_fraction`` of a ``window_px`` window around the image of a point
    ``inset`` m inside the bed from it; the uncovered corner nearest the grasp
    point wins, else the ``default_corner``.  The target lies ``beyond`` m past
    that corner (outwards along the bed's length and width) and ``above`` m
    over the bed top.

    Writes ``grasp`` = a record with ``grasp_point``, ``target``, ``corner``,
    ``uncovered`` (per corner), ``outcome`` and, on success, the driver's
    ``release_point``/``pulled``; fails with the driver's reason
    (``grasp_missed``, ``grasp_slipped``, ``unreachable``, ``invalid_target``,
    ``driver_fault``).  Pre-empting it cancels the grasp (the gripper opens).
    """

    PARAMS = {
        "beyond": Param("float", 0.03, "pull this far past the corner (m)", check=between(0.0, 0.2)),
        "above": Param("float", 0.01, "release this high above the bed top (m)", check=between(0.0, 0.3)),
        "inset": Param("float", 0.05, "probe coverage this far inside the corner (m)", check=between(0.0, 0.3)),
        "window_px": Param("int", 6, "half size of the probe window (px)", check=at_least(1)),
        "uncovered_fraction": Param("float", 0.5, "sheet fraction of the window that means uncovered",
                                    check=between(0.0, 1.0)),
        "default_corner": Param("str", "foot", "the corner to pull to when none looks uncovered",
                                choices=("head", "foot")),
    }
    READS = {"observation": f"{NAMESPACE}/observation", "pick": f"{NAMESPACE}/pick"}
    WRITES = {"grasp": f"{NAMESPACE}/grasp"}

    CORNERS = ("head", "foot")

    def __init__(self, name: str = "GraspPull", beyond: float = 0.03, above: float = 0.01, inset: float = 0.05,
                 window_px: int = 6, uncovered_fraction: float = 0.5, default_corner: str = "foot",
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        if default_corner not in self.CORNERS:
            raise ConfigError(f"{name}: default_corner must be 'head' or 'foot', got {default_corner!r}")
        self.beyond, self.above, self.inset = float(beyond), float(above), float(inset)
        self.window_px, self.uncovered_fraction = int(window_px), float(uncovered_fraction)
        self.default_corner = default_corner
        self.record: dict = {}

    # -- the target ---------------------------------------------------------------
    def corner_uncovered(self, obs: Observation, side: Side) -> dict[str, float | None]:
        """Per corner (head, foot) on ``side``: the sheet fraction seen just inside it, or ``None`` if not in view."""
        bed = self.driver.bed
        corners = bed.side_corners(side)
        out: dict[str, float | None] = {}
        h, w = obs.rgb.shape[:2]
        for name, corner in zip(self.CORNERS, corners, strict=True):
            probe = corner - np.array([np.sign(corner[0]) * self.inset, side.sign * self.inset, 0.0])
            (u, v), z = project(probe, obs.intrinsics, obs.camera_pose)
            if not (z > 0 and np.isfinite(u) and np.isfinite(v)):
                out[name] = None
                continue
            iu, iv, r = int(round(u)), int(round(v)), self.window_px
            pad = r + 4
            x0, y0, x1, y1 = max(0, iu - pad), max(0, iv - pad), min(w, iu + pad + 1), min(h, iv + pad + 1)
            if not (0 <= iu < w and 0 <= iv < h) or x1 - x0 < 3 or y1 - y0 < 3:
                out[name] = None
                continue
            sheet = segment_sheet(np.ascontiguousarray(obs.rgb[y0:y1, x0:x1]), SHEET_HSV)
            win = sheet[max(0, iv - r) - y0: iv + r + 1 - y0, max(0, iu - r) - x0: iu + r + 1 - x0]
            out[name] = float(win.mean()) if win.size else None
        return out

    def choose_target(self, obs: Observation, side: Side, grasp: np.ndarray) -> tuple[np.ndarray, str, dict]:
        """``(target, corner name, sheet fraction per corner)`` for a grasp at ``grasp`` from ``side``."""
        bed = self.driver.bed
        corners = dict(zip(self.CORNERS, bed.side_corners(side), strict=True))
        fractions = self.corner_uncovered(obs, side)
        uncovered = [c for c in self.CORNERS
                     if fractions[c] is not None and fractions[c] > self.uncovered_fraction]
        if uncovered:
            name = min(uncovered, key=lambda c: float(np.linalg.norm(corners[c][:2] - grasp[:2])))
        else:
            name = self.default_corner
        c = corners[name]
        target = c + np.array([np.sign(c[0]) * self.beyond, side.sign * self.beyond, self.above])
        return target, name, fractions

    # -- the action ---------------------------------------------------------------
    def start(self) -> ActionHandle | None:
        self.record = {}
        obs = self.read("observation", None)
        pick = self.read("pick", None)
        if not isinstance(obs, Observation) or not isinstance(pick, PickPointResult) or not pick.ok:
            raise InvalidTarget("no pick point on the blackboard (run SelectPickPoint first)")
        side = self.driver.side or obs.side
        grasp = self.driver.deproject(obs, pick.point.u, pick.point.v)
        self.record = {"pick_px": [pick.point.u, pick.point.v], "grasp_point": grasp.tolist()}
        if side is None:
            raise TargetUnreachable("the robot is at no side of the bed: move it to a side first")
        target, corner, fractions = self.choose_target(obs, side, grasp)
        self.record.update({"target": target.tolist(), "corner": corner, "uncovered": fractions})
        handle = self.driver.start_grasp_pull(grasp, target)
        self.record["started"] = True
        return handle

    def initialise(self) -> None:
        super().initialise()
        if self.refused is not None:
            self.record.setdefault("started", False)

    def succeeded(self, result: Any) -> Status:
        self.record["outcome"] = "success"
        if isinstance(result, GraspResult):
            self.record.update({"release_point": np.asarray(result.release_point).tolist(),
                                "pulled": float(result.pulled), "action_robot_time": float(result.robot_time),
                                "driver_info": {k: v for k, v in (result.info or {}).items()
                                                if isinstance(v, bool | int | float | str)}})
        self.write("grasp", _jsonable(self.record))
        self.feedback_message = f"pulled to the {self.record.get('corner')} corner"
        return Status.SUCCESS

    def failed(self, error: DriverError) -> Status:
        self.record.update({"outcome": "failure", "reason": error.reason})
        self.write("grasp", _jsonable(self.record))
        return super().failed(error)

    def terminate(self, new_status: Status) -> None:
        running = self.handle is not None and not self.handle.state.done
        super().terminate(new_status)
        if new_status == Status.INVALID and running:
            self.record.update({"outcome": "failure", "reason": "cancelled"})
            self.write("grasp", _jsonable(self.record))


class CheckCoverage(BedBehaviour):
    """Decide whether the near side is covered enough: ``SUCCESS`` if so, else ``FAILURE`` (``not_covered``).

    Takes a fresh head-camera observation and asks a coverage checker
    (:data:`bedtask.checkers.CHECKERS`: ``image`` by default, the head-camera
    view of the near half; ``truth`` in simulation).  Writes ``check`` =
    ``{checker, passed, value, threshold, says?, reason?, truth_side_coverage?}`` (``says``: the value
    against the threshold in words, e.g. ``85.1% < 90%`` or ``P(covered) 0.12 < 0.50``).
    """

    PARAMS = {
        "checker": Param("str", "image", "the coverage checker (see bedtask.checkers)",
                         check=CHECKERS.problem),
        "threshold": Param("float", 0.9, "what passes: the near side's coverage for image/truth, the success "
                           "network's probability for learned (null: the checker's own default)",
                           check=between(0.0, 1.0), nullable=True),
        "params": Param("mapping", None, "other parameters of the checker", nullable=True),
    }
    WRITES = {"check": f"{NAMESPACE}/check"}

    def __init__(self, name: str = "CheckCoverage", checker: str = "image", threshold: float | None = 0.9,
                 params: dict | None = None, keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        extra = dict(params or {})
        if threshold is not None:
            extra["threshold"] = threshold
        self.checker: CoverageChecker = make_checker(checker, **extra)
        self.checker_name = checker

    def setup(self, **kwargs: Any) -> None:
        """Take the driver; refuse a checker that cannot read its camera's images (before anything moves)."""
        super().setup(**kwargs)
        _check_camera(self.checker, self.driver)

    def update(self) -> Status:
        if self.held():
            return self.halt()
        side = self.driver.side
        if side is None:
            return self.fail("driver_fault", "the robot is at no side of the bed")
        try:
            obs = self.driver.observe()
            obs.validate()
        except DriverFault as exc:
            return self.fault(exc)
        except DriverError as exc:
            return self.fail(exc.reason, str(exc))
        except (ValueError, AttributeError) as exc:  # a camera that returns garbage
            return self.fail("driver_fault", f"malformed observation: {exc}")
        result = self.checker.check(obs, side, self.driver.bed)
        record = {"checker": self.checker_name, **result.to_dict()}
        if result.value is not None:
            record["says"] = self.checker.describe(result.value)
        truth = (obs.info or {}).get("truth")
        if isinstance(truth, dict) and "side_coverage" in truth:
            record["truth_side_coverage"] = round(float(truth["side_coverage"]), 6)
        self.write("check", record)
        if result.value is None:
            return self.fail("not_covered", result.reason)
        self.feedback_message = f"{side.value} side {self.checker.describe(result.value)}"
        return Status.SUCCESS if result.passed else self.fail("not_covered", self.feedback_message)


def measure_top_coverage(driver: Manipulator) -> tuple[Observation, Any]:
    """``(top observation, CoverageResult)`` from the driver's top-down camera (``result.coverage``)."""
    top = driver.observe_top()
    if not isinstance(top, Observation):
        raise ValueError(f"the top-down camera returned {type(top).__name__}, not an Observation")
    top.validate()  # a malformed image is a ValueError, as the callers expect
    return top, image_coverage(top, driver.bed)


class MeasureCoverage(BedBehaviour):
    """The paper's metric: blanket coverage of the whole bed top from the top-down camera.

    Writes the fraction to ``coverage`` (move the port to ``/bed/coverage_start``
    or ``/bed/coverage_end`` in the tree; the runner reads those).  ``label``
    names the saved image when images are on.  ``FAILURE`` (``driver_fault``) if
    the camera or the measurement fails; a robot with no top-down camera
    (:class:`~bedtask.errors.NoTopCamera`) writes ``None`` and succeeds.
    """

    PARAMS = {"label": Param("str", "coverage", "name of the image saved with --images")}
    WRITES = {"coverage": f"{NAMESPACE}/coverage"}

    def __init__(self, name: str = "MeasureCoverage", label: str = "coverage",
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        self.label = label

    def update(self) -> Status:
        if self.held():
            return self.halt()
        try:
            top, result = measure_top_coverage(self.driver)
            coverage = result.coverage
        except NoTopCamera as exc:  # a real robot without one: say so, and go on
            self.write("coverage", None)
            self.feedback_message = f"coverage not measured: {exc}"
            return Status.SUCCESS
        except DriverFault as exc:
            return self.fault(exc)
        except DriverError as exc:
            return self.fail(exc.reason, str(exc))
        except ValueError as exc:
            return self.fail("driver_fault", f"cannot measure coverage: {exc}")
        self.write("coverage", round(float(coverage), 6))
        if self.images is not None:
            self.images.save(f"{self.label}_top", result.draw(top.rgb))
        self.feedback_message = f"coverage {100 * coverage:.1f}%"
        return Status.SUCCESS


# --------------------------------------------------------------------------- the attempt recorder


class RecordAttempt(py_trees.decorators.Decorator):
    """Decorator: one grasp attempt of its child subtree, recorded.

    ``initialise`` opens a record (side, attempt index on that side, robot and
    wall clocks, coverage before from the top-down camera when ``coverage`` is
    ``"top"``) and clears the per-attempt keys (``observation``, ``pick``,
    ``grasp``, ``check``, ``failure``) so nothing stale leaks in.  When the
    child ends, the record is completed from those keys and appended to
    ``attempts``; the decorator returns the child's status unchanged.  A
    pre-empted attempt is recorded with status ``cancelled``; the attempt during
    which the robot faulted (:func:`latch_fault`) with status and outcome
    ``fault`` (the fault's reason, message and node as ``failure_*``), and no
    attempt is opened after it.

    A record (JSON-friendly dict): ``side``, ``attempt`` (1-based, per side),
    ``status`` (``success``: the side was judged covered / ``failure`` /
    ``cancelled`` / ``fault``), ``outcome`` (``success`` when the grasp-pull completed,
    ``fault`` when the robot faulted, else ``failure``), ``failure_reason`` (``null`` on a successful grasp, else
    ``no_pick_point``, ``grasp_missed``, ... — the reasons of
    :mod:`bedtask.behaviours`), ``failure_detail``, ``failed_node``,
    ``grasp_started``, ``pick_px``, ``pick_xyz`` (bed frame), ``target_xyz``,
    ``target_corner``, ``strategy`` and ``strategy_info``, ``check``,
    ``coverage_before``/``coverage_after`` (top-down image coverage, or
    ``null`` with ``coverage: none``), ``robot_time`` (robot seconds the
    attempt took), ``robot_time_end``, ``wall_time``.
    """

    PARAMS = {"coverage": Param("str", "top", "measure coverage before/after each attempt with the "
                                "top-down camera ('top') or not ('none')", choices=("top", "none"))}
    READS: dict[str, str] = {}
    WRITES = {
        "attempts": f"{NAMESPACE}/attempts",
        "observation": f"{NAMESPACE}/observation",
        "pick": f"{NAMESPACE}/pick",
        "grasp": f"{NAMESPACE}/grasp",
        "check": f"{NAMESPACE}/check",
        "failure": f"{NAMESPACE}/failure",
    }
    #: the keys it clears at the start of an attempt (it "writes" them, so readers downstream are satisfied)
    CLEARS = ("observation", "pick", "grasp", "check", "failure")

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, coverage: str = "top",
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name=name, child=child)
        if coverage not in ("top", "none"):
            raise ConfigError(f"{name}: coverage must be 'top' or 'none', got {coverage!r}")
        self.coverage_mode = coverage
        for port in keys or {}:
            if port not in self.WRITES:
                raise ConfigError(f"RecordAttempt has no blackboard port {port!r} (ports: {', '.join(self.WRITES)})")
        self.keys = {**self.WRITES, **(keys or {})}
        self.blackboard = self.attach_blackboard_client(name=self.name)
        for key in self.keys.values():
            self.blackboard.register_key(key=key, access=Access.WRITE)
        self.driver: Manipulator | None = None
        self.strategy: PickPointStrategy | None = None
        self.images: ImageSink | None = None
        self.record: dict | None = None
        self._t0 = (0.0, 0.0)

    def setup(self, **kwargs: Any) -> None:
        driver = kwargs.get("driver")
        if not isinstance(driver, Manipulator):
            raise ConfigError(f"{self.name}: setup() needs driver=<a Manipulator>, got {type(driver).__name__}")
        self.driver = driver
        self.strategy = kwargs.get("strategy")
        self.images = kwargs.get("images")

    def _get(self, port: str, default: Any = None) -> Any:
        key = self.keys[port]
        return self.blackboard.get(key) if self.blackboard.exists(key) else default

    def _measure(self) -> tuple[Observation, Any] | None:
        """The top-down observation and its coverage, or ``None`` (mode off, the robot faulted, or the camera
        failed: a :class:`~bedtask.errors.DriverFault` is latched)."""
        if self.coverage_mode != "top" or latched_fault() is not None:
            return None
        try:
            return measure_top_coverage(self.driver)
        except DriverFault as exc:
            latch_fault(exc, self.name)
            return None
        except (DriverError, ValueError):
            return None

    @staticmethod
    def _value(measured: tuple[Observation, Any] | None) -> float | None:
        return None if measured is None else round(float(measured[1].coverage), 6)

    def initialise(self) -> None:
        if latched_fault() is not None:  # the robot faulted: no attempt after it
            self.record = None
            self.feedback_message = "not run: the robot faulted"
            return
        attempts = self._get("attempts") or []
        side = self.driver.side
        side_name = side.value if side is not None else None
        index = 1 + sum(1 for a in attempts if a.get("side") == side_name)
        for port in self.CLEARS:
            self.blackboard.set(self.keys[port], None)
        self._t0 = (self.driver.robot_time, time.perf_counter())
        self.record = {"side": side_name, "attempt": index, "robot_time_start": round(self._t0[0], 6),
                       "coverage_before": self._value(self._measure())}
        self.feedback_message = f"attempt {index} on the {side_name} side"

    def update(self) -> Status:
        status = self.decorated.status
        if status == Status.RUNNING:
            self.feedback_message = self.decorated.feedback_message
            return Status.RUNNING
        self._finish("success" if status == Status.SUCCESS else "failure")
        return status

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.record is not None:
            self._finish("cancelled")

    def _finish(self, status: str) -> None:
        rec = self.record
        if rec is None:
            return
        self.record = None
        pick = self._get("pick")
        grasp = self._get("grasp") or {}
        check = self._get("check")
        failure = self._get("failure")
        obs = self._get("observation")
        after = self._measure() if status != "cancelled" else None
        outcome = "success" if grasp.get("outcome") == "success" else "failure"
        reason = detail = node = None
        fault = latched_fault()
        if fault is not None:  # the attempt during which the robot faulted: ended by the fault
            status = outcome = "fault"
            reason, detail, node = fault.get("reason"), fault.get("message"), fault.get("node")
        elif outcome == "failure":
            if status == "cancelled":
                reason, detail = "cancelled", "the attempt was pre-empted"
            elif isinstance(failure, dict):
                reason, detail, node = failure.get("reason"), failure.get("detail"), failure.get("node")
            else:
                reason = grasp.get("reason") or "unknown"
        info = dict(pick.info) if isinstance(pick, PickPointResult) else {}
        strategy = info.pop("strategy", getattr(self.strategy, "name", None))
        rec.update({
            "status": status,
            "outcome": outcome,
            "failure_reason": reason,
            "failure_detail": detail,
            "failed_node": node,
            "grasp_started": bool(grasp.get("started", False)),
            "pick_px": [pick.point.u, pick.point.v] if isinstance(pick, PickPointResult) and pick.ok else None,
            "pick_xyz": grasp.get("grasp_point"),
            "target_xyz": grasp.get("target"),
            "target_corner": grasp.get("corner"),
            "strategy": strategy,
            "strategy_info": info or None,
            "grasp": {k: grasp[k] for k in ("uncovered", "release_point", "pulled", "driver_info") if k in grasp}
            or None,
            "check": check,
            "coverage_after": self._value(after),
            "robot_time": round(self.driver.robot_time - self._t0[0], 6),
            "robot_time_end": round(self.driver.robot_time, 6),
            "wall_time": round(time.perf_counter() - self._t0[1], 6),
        })
        rec["covered"] = bool(check and check.get("passed"))
        rec = _jsonable(rec)
        attempts = list(self._get("attempts") or [])
        attempts.append(rec)
        self.blackboard.set(self.keys["attempts"], attempts)
        if self.images is not None and isinstance(obs, Observation):
            text = (f"{rec['side']} #{rec['attempt']}: {rec['outcome']}"
                    + (f" ({rec['failure_reason']})" if rec["failure_reason"] else "")
                    + (f", near side {check['says']}" if check and check.get("says") else ""))
            img = draw_attempt(obs, rec["pick_px"], rec["target_xyz"], rec["pick_xyz"], text)
            self.images.save(f"{rec['side']}_a{rec['attempt']}_head", img)
            if after is not None:  # the same top-down capture that measured coverage_after
                top, result = after
                self.images.save(f"{rec['side']}_a{rec['attempt']}_top", result.draw(top.rgb))


#: Behaviour classes usable from YAML, by type name (composites and decorators are added by bedtask.trees).
BEHAVIOURS: dict[str, type] = {
    "MoveToSide": MoveToSide,
    "Perceive": Perceive,
    "SelectPickPoint": SelectPickPoint,
    "GraspPull": GraspPull,
    "CheckCoverage": CheckCoverage,
    "MeasureCoverage": MeasureCoverage,
}

#: Task decorators usable from YAML.
DECORATORS: dict[str, type] = {"RecordAttempt": RecordAttempt}

__all__ = [
    "BEHAVIOURS", "DECORATORS", "FAULT_KEY", "NAMESPACE", "BedBehaviour", "CheckCoverage", "DriverAction", "GraspPull",
    "MeasureCoverage", "MoveToSide", "Perceive", "RecordAttempt", "SelectPickPoint", "fault_record",
    "latch_fault", "latched_fault", "measure_top_coverage",
]
