"""The conformance checker every driver must pass: :func:`check_driver` (in the spirit of Gymnasium's
``check_env``), beside the testing kit."""

from __future__ import annotations

import numpy as np

from ..errors import DriverConformanceError, DriverError, InvalidTarget, TargetUnreachable
from ..geometry import project
from ..manipulator import ActionHandle, Manipulator, Pace
from ..types import ActionFeedback, ActionState, GraspResult, Side


def check_driver(driver: Manipulator, seed: int = 0, max_polls: int = 100_000,
                 check_determinism: bool = True) -> list[str]:
    """Check that ``driver`` honours the :class:`~bedtask.manipulator.Manipulator` contract.

    In the spirit of Gymnasium's ``check_env``: exercises every method with
    good and bad input and raises :class:`~bedtask.errors.DriverConformanceError`
    listing every breach.  Returns the list of checks that passed.  Actions are
    polled at their handle's period (which must be the driver's
    :attr:`~bedtask.manipulator.Manipulator.tick_period`); one still running after ``max_polls``
    polls is cancelled.
    """
    c = _Conformance(driver, max_polls)
    c.check(isinstance(driver, Manipulator), "is a Manipulator")
    c.check(isinstance(driver.name, str) and driver.name != "robot", "has its own robot name")
    driver.reset(seed=seed, side=Side.BOTTOM)
    c.check(driver.side is Side.BOTTOM, "reset(side=BOTTOM) leaves the robot at the bottom side")
    c.check(abs(driver.robot_time) < 1e-9, "robot_time is 0 after reset")
    c.observations()
    good_pick, good_target = c.refused_targets()
    c.grasp_pull(good_pick, good_target)
    c.cancel(good_pick, good_target)
    c.move()
    if check_determinism:
        c.determinism(seed)
    if c.problems:
        raise DriverConformanceError(
            f"{type(driver).__name__} breaks the Manipulator contract:\n  - " + "\n  - ".join(c.problems))
    return c.passed


class _Conformance:
    """The checks of :func:`check_driver` on one driver, step by step: what passed and what did not."""

    def __init__(self, driver: Manipulator, max_polls: int) -> None:
        self.driver, self.max_polls = driver, max_polls
        self.passed: list[str] = []
        self.problems: list[str] = []

    def check(self, cond: bool, what: str) -> bool:
        (self.passed if cond else self.problems).append(what)
        return cond

    def run(self, handle: ActionHandle, what: str) -> ActionHandle | None:
        """Poll ``handle`` at its period to its end (progress checked); ``None`` if it broke the contract or
        did not end within ``max_polls`` polls (then it is cancelled, leaving the robot safe)."""
        check, max_polls = self.check, self.max_polls
        last = -1.0
        monotone, polls = True, 0
        period = getattr(handle, "period", 0.0)
        check(period == getattr(self.driver, "tick_period", 0.0),
              f"{what}: the handle's period is the driver's tick_period")
        pace = Pace(period)
        while polls < max_polls:
            pace()
            fb = handle.poll()
            polls += 1
            if not check(isinstance(fb, ActionFeedback), f"{what}: poll() returns ActionFeedback"):
                return None
            monotone &= fb.progress >= last - 1e-9 and 0.0 <= fb.progress <= 1.0
            last = fb.progress
            if fb.state.done:
                break
        check(monotone, f"{what}: progress stays in [0, 1] and never decreases")
        if not check(handle.state.done, f"{what}: finishes within {max_polls} polls"):
            handle.cancel()  # leave the robot safe before the next check
            return None
        return handle

    def observations(self) -> None:
        """The head camera's frame, deprojection round trip on the bed centre, the top-down frame."""
        check, driver = self.check, self.driver
        obs = driver.observe()
        try:
            obs.validate()
            check(True, "observe(): shapes and dtypes")
        except ValueError as exc:
            check(False, f"observe(): {exc}")
        check(obs.robot == driver.name, "observe(): robot name recorded")
        check(obs.side is Side.BOTTOM, "observe(): side recorded")
        check(bool(np.all(np.isfinite(obs.depth)) and np.all(obs.depth >= 0)), "observe(): depth finite, >= 0")
        check(float((obs.depth > 0).mean()) > 0.5, "observe(): depth has returns on most pixels")
        r = obs.camera_pose.rotation
        check(np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0,
              "observe(): camera rotation is proper")

        # deprojection round trip on the bed centre
        centre = np.array([0.0, 0.0, driver.bed.height])
        uv, z = project(centre, obs.intrinsics, obs.camera_pose)
        if check(z > 0 and 0 <= uv[0] < obs.intrinsics.width and 0 <= uv[1] < obs.intrinsics.height,
                 "observe(): the bed centre is in view"):
            p = driver.deproject(obs, float(uv[0]), float(uv[1]))
            check(p.shape == (3,) and bool(np.all(np.isfinite(p))), "deproject(): finite 3-vector")
            uv2, _ = project(p, obs.intrinsics, obs.camera_pose)
            check(float(np.linalg.norm(uv2 - uv)) < 1.5, "deproject(): projects back onto its pixel")
        try:
            driver.deproject(obs, float("nan"), 10.0)
            check(False, "deproject(NaN) raises InvalidTarget")
        except InvalidTarget:
            check(True, "deproject(NaN) raises InvalidTarget")

        top = driver.observe_top()
        try:
            top.validate()
            check(top.side is None, "observe_top(): side is None")
        except ValueError as exc:
            check(False, f"observe_top(): {exc}")

    def refused_targets(self) -> tuple[np.ndarray, np.ndarray]:
        """Bad targets are refused at once and leave the driver usable; returns a good pick point and target."""
        check, driver = self.check, self.driver
        ws = driver.workspace()
        good_pick = np.array([0.0, -driver.bed.width / 4, driver.bed.height + 0.01])
        good_target = driver.bed.side_corners(Side.BOTTOM)[1] + [0.0, 0.0, 0.02]
        check(ws.contains(good_pick) and ws.contains(good_target), "workspace() contains the near half of the bed")
        for bad, exc_type, what in [
            ([np.nan, 0.0, 0.5], InvalidTarget, "NaN target"),
            ([0.0, 0.0], InvalidTarget, "2-vector target"),
            ([0.0, 5.0, 0.5], TargetUnreachable, "target 5 m away"),
            ([0.0, driver.bed.width / 2 + 0.02, driver.bed.height], TargetUnreachable, "target on the far side"),
        ]:
            try:
                driver.start_grasp_pull(good_pick, bad)
                check(False, f"start_grasp_pull({what}) raises {exc_type.__name__}")
            except exc_type:
                check(True, f"start_grasp_pull({what}) raises {exc_type.__name__}")
            except Exception as exc:  # noqa: BLE001 - reported, not swallowed
                check(False, f"start_grasp_pull({what}) raised {type(exc).__name__} instead of {exc_type.__name__}")
        self.usable("driver usable after refused targets")
        return good_pick, good_target

    def usable(self, what: str) -> None:
        """The head camera still gives a valid frame."""
        try:
            self.driver.observe().validate()
            self.check(True, what)
        except Exception as exc:  # noqa: BLE001
            self.check(False, f"{what}: {exc}")

    def grasp_pull(self, good_pick: np.ndarray, good_target: np.ndarray) -> None:
        """One full grasp-pull: a GraspResult or a typed failure, robot time advancing."""
        check, driver = self.check, self.driver
        t0 = driver.robot_time
        h = self.run(driver.start_grasp_pull(good_pick, good_target), "grasp_pull")
        if h is not None:
            if h.state is ActionState.SUCCEEDED:
                check(isinstance(h.result(), GraspResult), "grasp_pull: result is a GraspResult")
            else:
                check(h.state is ActionState.FAILED and isinstance(h.error, DriverError),
                      "grasp_pull: a failure is a typed DriverError")
        check(driver.robot_time > t0, "grasp_pull advances robot_time")

    def cancel(self, good_pick: np.ndarray, good_target: np.ndarray) -> None:
        """A grasp-pull cancelled after one poll ends, stays ended, and leaves the driver usable."""
        check, driver = self.check, self.driver
        h = driver.start_grasp_pull(good_pick, good_target)
        h.poll()
        h.cancel()
        check(h.state in (ActionState.CANCELLED, ActionState.FAILED, ActionState.SUCCEEDED),
              "cancel(): the action ends")
        check(h.poll().state.done, "cancel(): polling a cancelled action is harmless")
        driver.release()
        self.usable("driver usable after cancel")

    def move(self) -> None:
        """A move to the other side arrives, takes robot time, and the camera then reports the new side."""
        check, driver = self.check, self.driver
        t0 = driver.robot_time
        h = self.run(driver.start_move_to_side(Side.TOP), "move_to_side")
        if h is not None:
            check(h.state is ActionState.SUCCEEDED and driver.side is Side.TOP, "move_to_side(TOP) arrives")
            check(driver.robot_time > t0, "move_to_side advances robot_time")
            check(driver.observe().side is Side.TOP, "observe() after moving reports the new side")

    def determinism(self, seed: int) -> None:
        """``reset(seed)`` twice gives identical observations."""
        driver = self.driver
        driver.reset(seed=seed, side=Side.BOTTOM)
        a = driver.observe()
        driver.reset(seed=seed, side=Side.BOTTOM)
        b = driver.observe()
        self.check(np.array_equal(a.depth, b.depth) and np.array_equal(a.rgb, b.rgb),
                   "reset(seed) twice gives identical observations")
