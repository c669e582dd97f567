"""The Manipulator interface every driver implements (its conformance checker, :func:`bedtask.testing.check_driver`,
is beside the testing kit).

A behaviour needs five things from a robot, real or simulated:

1. move its base to a long side of the bed (:meth:`Manipulator.start_move_to_side`);
2. capture an RGB-D observation from its head camera (:meth:`Manipulator.observe`);
3. turn a pixel into a 3-D point in the bed frame (:meth:`Manipulator.deproject`);
4. grasp the cloth at a 3-D point, pull it to a 3-D target and release
   (:meth:`Manipulator.start_grasp_pull`);
5. capture the top-down image used to measure coverage (:meth:`Manipulator.observe_top`).

Long actions are **non-blocking**, following the py_trees_ros action-client
pattern: ``start_*`` validates its arguments (raising at once on bad input),
returns an :class:`ActionHandle`, and the caller ``poll()``\\ s it once per tree
tick; ``cancel()`` pre-empts it.  :func:`wait` polls to completion for code
that does not run in a tree.

Failures are typed (:mod:`bedtask.errors`): an action that fails ends in
``ActionState.FAILED`` and :meth:`ActionHandle.result` raises the exception.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import DriverError, DriverFault, DriverTimeout, TargetUnreachable
from .geometry import Workspace, grasp_point_from_depth
from .types import ActionFeedback, ActionState, BedGeometry, Observation, Side

#: What an action generator yields on each step: (phase, progress in [0, 1], robot seconds so far).
Step = tuple[str, float, float]


class ActionHandle:
    """A running driver action, advanced one step per :meth:`poll`.

    Drivers write an action as a generator that performs one small piece of
    work per ``next()`` and yields ``(phase, progress, robot_time)``; its
    ``return`` value is the result, and any :class:`~bedtask.errors.DriverError`
    it raises is the failure.  ``on_cancel`` is called once if the action is
    pre-empted, to leave the robot safe (e.g. open the gripper).

    ``timeout`` (robot seconds) turns an action that runs too long into a
    :class:`~bedtask.errors.DriverTimeout`.  ``period`` (wall seconds) is how
    often it is to be polled: the driver's :attr:`Manipulator.tick_period`, which
    :func:`wait` and :func:`bedtask.testing.check_driver` keep to.
    """

    def __init__(
        self,
        name: str,
        steps: Generator[Step, None, object],
        on_cancel: Callable[[], None] | None = None,
        timeout: float | None = None,
        period: float = 0.0,
    ) -> None:
        self.name = name
        self.period = period
        self._steps = steps
        self._on_cancel = on_cancel
        self._timeout = timeout
        self._state = ActionState.RUNNING
        self._result: object = None
        self._error: DriverError | None = None
        self._feedback = ActionFeedback(ActionState.RUNNING, 0.0, "start", 0.0, f"{name}: started")

    @property
    def state(self) -> ActionState:
        """The current state; ``RUNNING`` until the action ends."""
        return self._state

    @property
    def feedback(self) -> ActionFeedback:
        """The feedback of the latest poll."""
        return self._feedback

    @property
    def error(self) -> DriverError | None:
        """The failure, once the action has ``FAILED``."""
        return self._error

    def poll(self) -> ActionFeedback:
        """Advance the action by one step and report where it stands.

        Never raises for a failure of the action itself: a failed action
        reports ``FAILED`` and keeps its exception in :attr:`error`.  Polling a
        finished action returns its final feedback again.
        """
        if self._state.done:
            return self._feedback
        fb = self._feedback
        try:
            phase, progress, robot_time = next(self._steps)
            if self._timeout is not None and robot_time > self._timeout:
                raise DriverTimeout(f"{self.name} did not finish within {self._timeout:.1f} s of robot time")
            fb = ActionFeedback(ActionState.RUNNING, float(np.clip(progress, 0, 1)), phase, robot_time,
                                f"{self.name}: {phase} {100 * progress:.0f}%")
        except StopIteration as stop:
            self._state = ActionState.SUCCEEDED
            self._result = stop.value
            fb = ActionFeedback(ActionState.SUCCEEDED, 1.0, "done", fb.robot_time, f"{self.name}: done")
        except DriverError as exc:
            self._fail(exc, fb)
            fb = self._feedback
        except Exception as exc:  # a bug or crash inside the driver: surface it typed, keep the cause
            fault = DriverFault(f"{self.name} crashed: {type(exc).__name__}: {exc}")
            fault.__cause__ = exc
            self._fail(fault, fb)
            fb = self._feedback
        self._feedback = fb
        return fb

    def _fail(self, exc: DriverError, fb: ActionFeedback) -> None:
        self._state = ActionState.FAILED
        self._error = exc
        if isinstance(exc, DriverTimeout):
            self._steps.close()
            if self._on_cancel is not None:
                self._on_cancel()
        self._feedback = ActionFeedback(ActionState.FAILED, fb.progress, fb.phase, fb.robot_time,
                                        f"{self.name}: {exc.reason}: {exc}")

    def cancel(self) -> None:
        """Pre-empt the action (idempotent; a finished action is left as it is)."""
        if self._state.done:
            return
        self._steps.close()
        if self._on_cancel is not None:
            self._on_cancel()
        self._state = ActionState.CANCELLED
        fb = self._feedback
        self._feedback = ActionFeedback(ActionState.CANCELLED, fb.progress, fb.phase, fb.robot_time,
                                        f"{self.name}: cancelled")

    def result(self):
        """The action's result once ``SUCCEEDED``; raises its error if ``FAILED``."""
        if self._state is ActionState.FAILED:
            raise self._error  # type: ignore[misc]
        if self._state is not ActionState.SUCCEEDED:
            raise RuntimeError(f"{self.name} has no result while {self._state.value}")
        return self._result


def wait(handle: ActionHandle, max_polls: int = 1_000_000):
    """Poll ``handle`` until it ends, at its :attr:`~ActionHandle.period`; return its result or raise its
    error.  An action still running after ``max_polls`` is cancelled and raises
    :class:`~bedtask.errors.DriverTimeout`.
    """
    pace = Pace(getattr(handle, "period", 0.0))  # (a handle-like object may have none)
    for _ in range(max_polls):
        pace()
        if handle.poll().state.done:
            break
    else:
        handle.cancel()
        raise DriverTimeout(f"{handle.name} still running after {max_polls} polls")
    return handle.result()


class Pace:
    """Called before each poll of an action: sleeps what is left of ``period`` (wall seconds) since the previous
    call, so that :func:`wait` and :func:`bedtask.testing.check_driver` poll no faster than the driver's
    :attr:`~Manipulator.tick_period`."""

    def __init__(self, period: float) -> None:
        self.period = max(0.0, float(period or 0.0))
        self._last: float | None = None

    def __call__(self) -> None:
        if self.period > 0.0:
            if self._last is not None:
                time.sleep(max(0.0, self._last + self.period - time.perf_counter()))
            self._last = time.perf_counter()


#: Observations carry the simulator's truth (``obs.info``): the oracle strategy and the truth checker use it.
SIMULATED_TRUTH = "simulated_truth"
#: The driver takes a ``blanket=`` preset name (white, yb, teal) and runs' ``--blanket`` applies to it.
BLANKET_PRESETS = "blanket_presets"
#: ``reset(seed)`` reproduces the same initial state for the same seed (a real robot's operator cannot).
SEEDED_RESET = "seeded_reset"
#: The driver has an operator beside the robot: :meth:`Manipulator.wait_for_operator` asks them to do something
#: and returns once they confirm it (``bedtask collect --driver``: the operator's short pulls).
OPERATOR = "operator"
#: The driver can try grasp-pulls from its current state on copies of it, leaving that state as it was (a
#: simulation): it implements :class:`TrialPulls` (the ``lookahead`` strategy's trials).
TRIAL_PULLS = "trial_pulls"
#: Every capability a driver may declare, with what it means.
CAPABILITIES = {
    SIMULATED_TRUTH: "observations carry simulator truth",
    BLANKET_PRESETS: "takes a blanket= preset",
    SEEDED_RESET: "the same seed gives the same initial state",
    OPERATOR: "wait_for_operator(prompt) asks the operator and waits for the confirmation",
    TRIAL_PULLS: "trial_grasp_pulls(pulls) tries grasp-pulls on copies of the current state",
}


@dataclass(frozen=True)
class TrialOutcome:
    """What one trial grasp-pull of :meth:`TrialPulls.trial_grasp_pulls` left behind, on its copy of the state.

    ``outcome`` is ``"ok"`` or the :class:`~bedtask.errors.DriverError` reason the real grasp-pull would end
    with (``grasp_missed``, ``grasp_slipped``, ``unreachable``, ``invalid_target``, ...); ``coverage`` is the
    ground-truth coverage afterwards, ``{"total", "bottom", "top"}`` (0-1; the state before, for a pull
    refused before anything moved); ``detail`` is the error's message.
    """

    outcome: str
    coverage: dict[str, float] = field(default_factory=dict)
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True when the trial grasp-pull succeeded."""
        return self.outcome == "ok"


@runtime_checkable
class TrialPulls(Protocol):
    """What a driver that declares :data:`TRIAL_PULLS` implements: trial grasp-pulls from the current state.

    Each trial starts from a copy of the driver's current state (the cloth, the simulated time) and does what
    :meth:`Manipulator.start_grasp_pull` would do with the same ``(grasp point, target)``; the real state,
    its random streams, robot time and counters are left exactly as they were, so the robot then acts on the
    real state.  ``workers`` > 0 runs the trials on that many Ray workers (``0``: one after another in this
    process; the outcomes are the same).  ``dice`` is ``"off"`` (the grasp model's chance misses and slips
    never happen in a trial: only the physics decides) or ``"real"`` (each trial draws the dice the real
    grasp-pull will draw next, so a trial foretells the real outcome exactly).
    """

    def trial_grasp_pulls(self, pulls: Sequence[tuple[np.ndarray, np.ndarray]], workers: int = 0,
                          dice: str = "off") -> list[TrialOutcome]:
        """One :class:`TrialOutcome` per ``(grasp point, target)`` of ``pulls``, in their order."""
        ...


class Manipulator(abc.ABC):
    """What the bed-making task needs from a mobile manipulator with a head RGB-D camera.

    Implementations: ``bedtask_drivers.sim`` (MuJoCo HSR and Fetch), ``bedtask_drivers.stub``
    (scripted, for unit tests).  All points are in the bed frame
    (:mod:`bedtask.types`).

    A driver says what it can do beyond this interface in :attr:`capabilities`,
    a class attribute that the task reads before building it (see
    :data:`CAPABILITIES`); the task never recognises a driver by its name.
    """

    #: What the driver can do beyond the interface: a subset of :data:`CAPABILITIES`.
    capabilities: frozenset[str] = frozenset()
    #: Robot name recorded in every observation and result (e.g. ``"hsr"``).
    name: str = "robot"
    #: How far past the bed's centre line (m) the arm reaches from the near side (see :meth:`workspace`).
    reach_beyond_centre: float = 0.05
    #: Whether rollouts may run at the same time, each on its own instance in its own worker process (a
    #: simulation: ``bedtask run --workers N``); ``False`` for a driver of one real robot.
    parallel_rollouts: bool = False
    #: The workers ``bedtask run`` uses when none are asked for: a number, or ``"cores"`` (one per CPU core;
    #: a simulation whose rollouts take seconds).
    default_workers: int | str = 1
    #: Wall seconds between two polls of a running action: ``0`` for a simulation that advances one step per
    #: poll; a real-time driver (ROS) sets the period its controllers need, and gives it to its action handles
    #: (:attr:`ActionHandle.period`); the runner, :func:`wait` and :func:`bedtask.testing.check_driver` poll no faster,
    #: instead of spinning a core the robot's own software needs.
    tick_period: float = 0.0

    def __init__(self, bed: BedGeometry | None = None) -> None:
        self.bed = bed or BedGeometry()

    # -- episode ----------------------------------------------------------
    @abc.abstractmethod
    def reset(self, seed: int | None = None, side: Side = Side.BOTTOM) -> None:
        """Prepare a new rollout with the robot at ``side``.

        A simulated driver tosses the blanket from ``seed`` (the same seed gives
        the same initial state); a real driver waits for the operator to toss it.
        """

    @property
    @abc.abstractmethod
    def side(self) -> Side | None:
        """The side the robot stands at, or ``None`` while it moves or before ``reset``."""

    @property
    @abc.abstractmethod
    def robot_time(self) -> float:
        """Robot seconds spent since the last ``reset`` (simulated time for a simulated robot)."""

    # -- actions ----------------------------------------------------------
    @abc.abstractmethod
    def start_move_to_side(self, side: Side) -> ActionHandle:
        """Start driving the base to ``side``; the handle's result is ``None``."""

    @abc.abstractmethod
    def observe(self) -> Observation:
        """Capture the head camera's registered RGB and depth at the current side.

        Raises :class:`~bedtask.errors.DriverFault` if the camera cannot be read.
        """

    @abc.abstractmethod
    def start_grasp_pull(self, grasp_point, target) -> ActionHandle:
        """Grasp the cloth at ``grasp_point``, pull it to ``target``, release.

        Both are bed-frame 3-vectors.  Bad input is refused at once:
        :class:`~bedtask.errors.InvalidTarget` for a non-finite or malformed
        point, :class:`~bedtask.errors.TargetUnreachable` for one outside
        :meth:`workspace`.  Outcomes arrive through the handle: the result is a
        :class:`~bedtask.types.GraspResult`; failures are
        :class:`~bedtask.errors.GraspMissed`, :class:`~bedtask.errors.GraspSlipped`
        or :class:`~bedtask.errors.DriverFault`.  Cancelling opens the gripper.
        """

    @abc.abstractmethod
    def release(self) -> None:
        """Open the gripper now (safe to call at any time, idempotent)."""

    @abc.abstractmethod
    def observe_top(self) -> Observation:
        """Capture the top-down camera image used to measure coverage (``side`` is ``None``)."""

    # -- optional ------------------------------------------------------------
    def wait_for_operator(self, prompt: str) -> None:
        """Ask the operator to do ``prompt`` and return once they confirm it is done; only a driver that declares
        :data:`OPERATOR` has one.  The robot stays where it is; the next :meth:`observe` is a frame taken after the
        confirmation.  A confirmation that does not come in the driver's time is a
        :class:`~bedtask.errors.DriverTimeout`."""
        raise DriverFault(f"{type(self).__name__} has no operator to ask (it does not declare {OPERATOR!r})")

    # -- helpers every driver gets ----------------------------------------
    def workspace(self, side: Side | None = None) -> Workspace:
        """The region the gripper can reach from ``side`` (default: the current side)."""
        side = side or self.side
        if side is None:
            raise TargetUnreachable("the robot is at no side of the bed: move it to a side first")
        return Workspace(self.bed, Side.parse(side), reach_beyond_centre=self.reach_beyond_centre)

    def deproject(self, obs: Observation, u: float, v: float) -> np.ndarray:
        """The bed-frame 3-D point under pixel ``(u, v)`` of ``obs``: the mean valid depth
        of a ±10 px window, the paper's rule, restricted to the surface seen at the pixel
        (:func:`bedtask.geometry.grasp_point_from_depth`)."""
        return grasp_point_from_depth(obs, u, v)

    def close(self) -> None:
        """Release resources (renderers, connections).  Idempotent."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wall_clock() -> float:
    """Monotonic wall seconds (kept apart from robot time everywhere)."""
    return time.perf_counter()
