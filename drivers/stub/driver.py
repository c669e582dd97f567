"""The stub driver: :class:`StubDriver`, a scripted, physics-free :class:`~bedtask.manipulator.Manipulator`
(the package's docstring says what its scripts do)."""

from __future__ import annotations

import numbers
from collections.abc import Generator, Mapping, Sequence
from pathlib import Path

import numpy as np

from bedtask.errors import ConfigError, DriverFault, GraspMissed, GraspSlipped, InvalidTarget, TargetUnreachable
from bedtask.geometry import as_point, look_at, project
from bedtask.manipulator import SEEDED_RESET, SIMULATED_TRUTH, ActionHandle, Manipulator, Step, wall_clock
from bedtask.types import BedGeometry, CameraIntrinsics, GraspResult, Observation, Pose, Side

from .scene import (
    BLANKET_THICKNESS,
    CAMERA_FOVY_DEG,
    HEAD_CAMERA_BACK,
    HEAD_CAMERA_HEIGHT,
    TOP_CAMERA_ABOVE,
    cached_render,
)
from .script import (
    DEFAULT_ACTION_TIMEOUT,
    GraspStep,
    MoveStep,
    ViewStep,
    check_coverage,
    check_outcomes,
    check_polls,
    check_script,
    check_seconds,
    check_size,
    check_times,
    fraction,
    grasp_step,
    move_step,
    view_step,
)


class StubDriver(Manipulator):
    """A scripted robot: deterministic outcomes, synthetic images, no physics.

    Parameters (all keyword):

    ``outcomes``
        grasp outcomes, each one of :data:`OUTCOMES` or a mapping (see the
        module docstring), consumed in order by the accepted grasp-pulls; the
        last one then repeats.  Default ``["success"]``.
    ``moves``
        move outcomes, each one of :data:`MOVE_OUTCOMES` or ``{outcome:, polls:}``;
        default ``["ok"]``.
    ``observations``
        the head camera's frames, each one of :data:`VIEWS`, ``{corner: hidden}``
        or ``{rgb: PATH, depth: PATH}``; default ``["synthetic"]``.
    ``action_timeout``
        robot seconds a scripted ``timeout`` action runs before it fails with
        :class:`~bedtask.errors.DriverTimeout` (default 120).
    ``files_base``
        the folder that relative image paths of ``observations`` start from.
    ``grasp_polls`` / ``move_polls``
        how many polls a grasp-pull (default 3) / move (default 2) reports
        ``RUNNING`` before it ends on the next poll (see the module docstring
        for when failures end it).
    ``coverage``
        coverage fraction (0..1) after 0, 1, 2, ... successful grasps; the last
        value repeats.  Default ``[0.6, 0.7, 0.8, 0.9, 1.0]``.
    ``robot_times``
        robot seconds per action, keys ``"move"`` and ``"grasp"`` (defaults 32 and
        18, the HSR's in the paper); time accrues in equal parts per poll.
    ``bed``
        the :class:`~bedtask.types.BedGeometry`.
    ``image_size``
        ``(width, height)`` of both cameras, default ``(640, 480)``, 45° vertical field of view.
    ``fail_observe``
        if true, :meth:`observe` raises :class:`~bedtask.errors.DriverFault`
        (a dead head camera).  A plain attribute: tests may flip it at any time.

    Until :meth:`reset` the robot stands at no side.  Starting a move (other
    than to the current side) puts the robot at no side until the move
    finishes; a cancelled move leaves it at no side.
    """

    name = "stub"
    capabilities = frozenset({SIMULATED_TRUTH, SEEDED_RESET})
    parallel_rollouts = True  # on request: a stub's rollout is quicker than starting a worker
    #: building a stub is cheap: ``bedtask validate`` builds one to check a task file's ``drivers: stub:``
    validate_by_building = True

    def __init__(
        self,
        *,
        outcomes: Sequence[str | Mapping] | None = None,
        moves: Sequence[str | Mapping] | None = None,
        observations: Sequence[str | Mapping] | None = None,
        action_timeout: float = DEFAULT_ACTION_TIMEOUT,
        files_base: str | Path | None = None,
        grasp_polls: int = 3,
        move_polls: int = 2,
        coverage: Sequence[float] | None = None,
        robot_times: Mapping[str, float] | None = None,
        bed: BedGeometry | None = None,
        image_size: tuple[int, int] = (640, 480),
        fail_observe: bool = False,
    ) -> None:
        super().__init__(bed)
        self.outcome_script = check_outcomes(outcomes)
        self.move_script = check_script(moves, "moves", ["ok"], move_step)
        self.view_script = check_script(observations, "observations", ["synthetic"],
                                        lambda raw: view_step(raw, files_base))
        self.action_timeout = check_seconds(action_timeout, "action_timeout")
        self.coverage_script = check_coverage(coverage)
        self.grasp_polls = check_polls(grasp_polls, "grasp_polls")
        self.move_polls = check_polls(move_polls, "move_polls")
        self.robot_times = check_times(robot_times)
        self.image_size = check_size(image_size)
        if not (isinstance(fail_observe, bool) or (isinstance(fail_observe, numbers.Integral)
                                                   and fail_observe in (0, 1))):
            raise ConfigError(f"stub driver: fail_observe must be true or false, got {fail_observe!r}")
        self.fail_observe = bool(fail_observe)
        w, h = self.image_size
        self.intrinsics = CameraIntrinsics.from_fovy(w, h, CAMERA_FOVY_DEG)
        self._side: Side | None = None
        self._last_side = Side.BOTTOM
        self._robot_time = 0.0
        self._epoch = 0
        self._clear(seed=None)

    # -- parameter checks ---------------------------------------------------
    # -- episode ------------------------------------------------------------
    def _clear(self, seed: int | None) -> None:
        self.seed = seed
        self.calls: list[tuple] = []
        self.outcomes_drawn: list[str] = []
        self.grasps_started = 0
        self.moves_started = 0
        self.cancelled = 0
        self.successes = 0
        self.gripper_closed = False
        self._outcome_index = 0
        self._move_index = 0
        self._view_index = 0
        self._robot_time = 0.0
        self._epoch += 1

    def reset(self, seed: int | None = None, side: Side = Side.BOTTOM) -> None:
        """Restart the scripts, clear :attr:`calls` and the counters, put the robot at ``side``.

        ``seed`` is recorded but changes nothing: the stub is deterministic.
        Actions started before the reset fail with :class:`DriverFault` if polled.
        """
        side = Side.parse(side)
        self._clear(seed)
        self._side = self._last_side = side
        self.calls.append(("reset", seed, side))

    @property
    def side(self) -> Side | None:
        """The side the robot stands at; ``None`` before :meth:`reset` and during a move."""
        return self._side

    @property
    def robot_time(self) -> float:
        """Scripted robot seconds since the last :meth:`reset`."""
        return self._robot_time

    @property
    def coverage(self) -> float:
        """The scripted coverage fraction now (after :attr:`successes` successful grasps)."""
        return self._coverage

    @coverage.setter
    def coverage(self, value: float) -> None:
        self._coverage = fraction(value, "coverage")

    @property
    def successes(self) -> int:
        """Successful grasp-pulls since the last :meth:`reset`; setting it moves the coverage to
        ``coverage[successes]`` of the script."""
        return self._successes

    @successes.setter
    def successes(self, k: int) -> None:
        self._successes = int(k)
        self._coverage = self.coverage_script[min(self._successes, len(self.coverage_script) - 1)]

    def count(self, kind: str) -> int:
        """How many recorded calls are of ``kind`` (e.g. ``"release"``)."""
        return sum(1 for c in self.calls if c[0] == kind)

    def _next_outcome(self) -> GraspStep:
        step = grasp_step(self.outcome_script[min(self._outcome_index, len(self.outcome_script) - 1)])
        self._outcome_index += 1
        self.outcomes_drawn.append(step.outcome)
        return step

    def _next(self, script: list, counter: str):
        index = getattr(self, counter)
        setattr(self, counter, index + 1)
        return script[min(index, len(script) - 1)]

    def _check_epoch(self, epoch: int, what: str) -> None:
        if epoch != self._epoch:
            raise DriverFault(f"{what} was started before the last reset()")

    # -- actions ------------------------------------------------------------
    def start_move_to_side(self, side: Side) -> ActionHandle:
        """Start driving to ``side``: ``move_polls`` RUNNING polls, then the robot is there.

        Moving to the side the robot already stands at ends on the first poll
        and takes no robot time.  Raises :class:`InvalidTarget` for an unknown side.
        """
        try:
            side = Side.parse(side)
        except ValueError as exc:
            raise InvalidTarget(str(exc)) from None
        already_there = self._side is side
        step = MoveStep("ok") if already_there else self._next(self.move_script, "_move_index")
        if step.outcome == "unreachable":
            raise TargetUnreachable(f"scripted: the base cannot reach the {side.value} side")
        self.calls.append(("move", side))
        self.moves_started += 1
        if not already_there:
            self._side = None
        return ActionHandle("move_to_side", self._move_steps(side, already_there, step, self._epoch),
                            on_cancel=lambda: self._on_cancel("move_to_side", release=False),
                            timeout=self.action_timeout if step.outcome == "timeout" else None)

    def _move_steps(self, side: Side, already_there: bool, step: MoveStep,
                    epoch: int) -> Generator[Step, None, None]:
        if already_there:
            return None
        n, total = step.polls or self.move_polls, self.robot_times["move"]
        if step.outcome == "timeout":
            yield from self._stall("drive", epoch, "move_to_side")
        for k in range(1, n + 1):
            self._check_epoch(epoch, "move_to_side")
            self._robot_time += total / n
            yield "drive", k / n, total * k / n
            if step.outcome == "fault" and k >= max(1, n // 2):
                raise DriverFault("scripted: base controller fault during the move")
        self._check_epoch(epoch, "move_to_side")
        self._side = self._last_side = side
        return None

    def _stall(self, phase: str, epoch: int, what: str) -> Generator[Step, None, None]:
        """An action that never finishes: robot time runs on until the handle's timeout fails it."""
        dt = self.action_timeout / 4
        elapsed = 0.0
        while True:
            self._check_epoch(epoch, what)
            self._robot_time += dt
            elapsed += dt
            yield phase, 0.0, elapsed

    def start_grasp_pull(self, grasp_point, target) -> ActionHandle:
        """Start a grasp at ``grasp_point`` and a pull to ``target`` with the next scripted outcome.

        Both points are checked at once (:class:`InvalidTarget`, then
        :class:`TargetUnreachable` against :meth:`workspace`); a refused call
        draws no outcome.  Cancelling the handle calls :meth:`release`.
        """
        pick = as_point(grasp_point, "grasp point")
        goal = as_point(target, "pull target")
        ws = self.workspace()
        ws.check(pick, "grasp point")
        ws.check(goal, "pull target")
        step = self._next_outcome()
        self.grasps_started += 1
        self.calls.append(("grasp_pull", tuple(pick.tolist()), tuple(goal.tolist())))
        return ActionHandle("grasp_pull", self._grasp_steps(pick, goal, step, self._epoch),
                            on_cancel=lambda: self._on_cancel("grasp_pull", release=True),
                            timeout=self.action_timeout if step.outcome == "timeout" else None)

    def _grasp_steps(self, pick: np.ndarray, goal: np.ndarray, step: GraspStep,
                     epoch: int) -> Generator[Step, None, GraspResult]:
        n, total = step.polls or self.grasp_polls, self.robot_times["grasp"]
        outcome = step.outcome
        wall0 = wall_clock()
        side = self._side
        if outcome == "timeout":
            self.gripper_closed = True
            yield from self._stall("grasp", epoch, "grasp_pull")
        if outcome == "unreachable":
            raise TargetUnreachable(
                f"scripted: no arm motion reaches grasp point {np.round(pick, 3).tolist()} from the "
                f"{side.value if side else 'current'} side")
        fail_after = {"miss": 1, "fault": max(1, n // 2), "slip": max(1, n - 1), "success": n}[outcome]
        for k in range(1, fail_after + 1):
            self._check_epoch(epoch, "grasp_pull")
            self._robot_time += total / n
            if k == 1:
                self.gripper_closed = True
            yield ("grasp" if k == 1 else "pull"), k / n, total * k / n
        self._check_epoch(epoch, "grasp_pull")
        self.gripper_closed = False
        if outcome == "miss":
            raise GraspMissed(f"scripted: the gripper closed on no cloth at {np.round(pick, 3).tolist()}")
        if outcome == "fault":
            raise DriverFault("scripted: arm controller fault during the grasp-pull")
        frac = fail_after / n
        where = pick + frac * (goal - pick)
        if outcome == "slip":
            raise GraspSlipped(
                f"scripted: the cloth slipped after {100 * frac:.0f}% of the pull, at {np.round(where, 3).tolist()}")
        before = self._coverage
        self.successes += 1
        if step.coverage is not None:
            self._coverage = step.coverage
        elif step.gain is not None:
            self._coverage = round(min(1.0, before + step.gain), 6)
        return GraspResult(
            grasp_point=pick.copy(), target=goal.copy(), release_point=goal.copy(),
            pulled=float(np.linalg.norm(goal - pick)), robot_time=total, wall_time=wall_clock() - wall0,
            info={"outcome": outcome, "coverage": self.coverage},
        )

    def _on_cancel(self, action: str, release: bool) -> None:
        self.cancelled += 1
        self.calls.append(("cancel", action))
        if release:
            self.release()

    def release(self) -> None:
        """Open the gripper (recorded as ``("release",)``; idempotent)."""
        self.calls.append(("release",))
        self.gripper_closed = False

    # -- cameras ------------------------------------------------------------
    def head_camera_pose(self, side: Side | None = None) -> Pose:
        """Pose of the head camera at ``side`` (default: the current or, while moving, the last side)."""
        side = Side.parse(side) if side is not None else (self._side or self._last_side)
        eye = np.array([0.0, side.sign * (self.bed.width / 2 + HEAD_CAMERA_BACK), HEAD_CAMERA_HEIGHT])
        return look_at(eye, [0.0, 0.0, self.bed.height])

    def top_camera_pose(self) -> Pose:
        """Pose of the top-down camera: above the bed top's centre, image right = foot (+x), image up = top (+y)."""
        eye = np.array([0.0, 0.0, self.bed.height + TOP_CAMERA_ABOVE])
        return look_at(eye, [0.0, 0.0, self.bed.height], up=(0.0, 1.0, 0.0))

    def blanket_corner(self, side: Side | None = None) -> np.ndarray:
        """The blanket's free corner on ``side`` (default: current or last side), bed frame."""
        side = Side.parse(side) if side is not None else (self._side or self._last_side)
        x = -self.bed.length / 2 + self.coverage * self.bed.length
        return np.array([x, side.sign * self.bed.width / 2, self.bed.height + BLANKET_THICKNESS])

    def _capture(self, view: str, pose: Pose, side: Side | None, step: ViewStep | None = None) -> Observation:
        intrinsics = self.intrinsics
        if step is not None and step.kind == "files":
            rgb, depth = step.rgb, step.depth
            h, w = depth.shape
            if (w, h) != self.image_size:
                intrinsics = CameraIntrinsics.from_fovy(w, h, CAMERA_FOVY_DEG)
        else:
            rgb, depth = cached_render(self.bed, self.coverage, self.intrinsics, tuple(pose.position.tolist()),
                                        tuple(pose.rotation.ravel().tolist()))
        corner = self.blanket_corner()
        uv, _ = project(corner, intrinsics, pose)
        if step is not None and step.kind in ("hidden", "files"):  # a saved frame: the stub knows no corner in it
            uv = np.array([np.nan, np.nan])
        if step is not None and step.kind == "garbage":
            h, w = depth.shape
            depth = np.full((h // 2, w // 3), np.nan, np.float32)
        return Observation(
            rgb=rgb.copy(), depth=depth.copy(), intrinsics=intrinsics, camera_pose=pose, robot=self.name,
            side=side, timestamp=self._robot_time,
            info={"coverage": self.coverage, "corner_uv": (float(uv[0]), float(uv[1])),
                  "corner_xyz": tuple(corner.tolist()), "camera": view},
        )

    def observe(self) -> Observation:
        """The head camera's next scripted frame from the current side (while moving: from the last side,
        with ``side=None``).  Raises :class:`DriverFault` if ``fail_observe`` is set or the script says
        ``fault``."""
        self.calls.append(("observe",))
        step = self._next(self.view_script, "_view_index")
        if self.fail_observe or step.kind == "fault":
            raise DriverFault("scripted: the head camera returned no frame")
        return self._capture("head", self.head_camera_pose(), self._side, step)

    def observe_top(self) -> Observation:
        """The top-down camera's synthetic RGB-D (``side`` is ``None``; ``fail_observe`` does not apply)."""
        self.calls.append(("observe_top",))
        return self._capture("top", self.top_camera_pose(), None)
