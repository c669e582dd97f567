"""ActionHandle's state machine, wait(), and check_driver on good and broken drivers."""

import time

import numpy as np
import pytest

from bedtask.errors import DriverConformanceError, DriverFault, DriverTimeout, GraspSlipped
from bedtask.manipulator import ActionHandle, wait
from bedtask.testing import check_driver
from bedtask.types import ActionState
from bedtask_drivers.stub import StubDriver


class Spy:
    """Counts on_cancel calls and whether the generator was closed."""

    def __init__(self):
        self.cancels = 0
        self.closed = False

    def on_cancel(self):
        self.cancels += 1


def steps(spy, items, result=None, exc=None):
    try:
        yield from items
        if exc is not None:
            raise exc
        return result
    finally:
        spy.closed = True


# -- ActionHandle -------------------------------------------------------------

def test_running_then_succeeded_with_result():
    spy = Spy()
    h = ActionHandle("act", steps(spy, [("approach", 0.25, 1.0), ("pull", 0.75, 3.0)], result=42), spy.on_cancel)
    assert h.state is ActionState.RUNNING and h.feedback.progress == 0.0
    with pytest.raises(RuntimeError, match="no result while running"):
        h.result()
    fb = h.poll()
    assert (fb.state, fb.phase, fb.progress, fb.robot_time) == (ActionState.RUNNING, "approach", 0.25, 1.0)
    assert h.poll().phase == "pull"
    fb = h.poll()
    assert fb.state is ActionState.SUCCEEDED and fb.progress == 1.0
    assert fb.robot_time == 3.0  # the last reported robot time is kept
    assert h.result() == 42 and h.error is None
    assert h.poll() is fb  # polling a finished action returns its final feedback
    h.cancel()  # a finished action is left as it is
    assert h.state is ActionState.SUCCEEDED and spy.cancels == 0


def test_typed_driver_error_fails_and_is_kept():
    spy = Spy()
    err = GraspSlipped("cloth slipped")
    h = ActionHandle("grasp", steps(spy, [("pull", 0.5, 2.0)], exc=err), spy.on_cancel)
    assert h.poll().state is ActionState.RUNNING
    fb = h.poll()
    assert fb.state is ActionState.FAILED
    assert h.error is err
    assert "grasp_slipped" in fb.message and fb.progress == 0.5
    with pytest.raises(GraspSlipped) as info:
        h.result()
    assert info.value is err
    assert spy.cancels == 0  # a failure is not a cancellation
    assert h.poll().state is ActionState.FAILED


def test_unexpected_exception_becomes_driver_fault_with_cause():
    spy = Spy()
    boom = ZeroDivisionError("division by zero")
    h = ActionHandle("grasp", steps(spy, [], exc=boom), spy.on_cancel)
    fb = h.poll()
    assert fb.state is ActionState.FAILED
    assert type(h.error) is DriverFault
    assert h.error.__cause__ is boom
    assert "ZeroDivisionError" in str(h.error)
    with pytest.raises(DriverFault):
        h.result()


def test_cancel_calls_on_cancel_once_and_closes_generator():
    spy = Spy()
    h = ActionHandle("move", steps(spy, [("drive", 0.5, 1.0)] * 5), spy.on_cancel)
    h.poll()
    h.cancel()
    assert h.state is ActionState.CANCELLED
    assert spy.cancels == 1 and spy.closed
    h.cancel()
    h.cancel()
    assert spy.cancels == 1
    assert h.poll().state is ActionState.CANCELLED
    assert h.feedback.progress == 0.5
    with pytest.raises(RuntimeError):
        h.result()


def test_cancel_before_first_poll():
    spy = Spy()
    h = ActionHandle("move", steps(spy, [("drive", 0.5, 1.0)]), spy.on_cancel)
    h.cancel()
    assert h.state is ActionState.CANCELLED and spy.cancels == 1


def test_timeout_in_robot_seconds():
    spy = Spy()
    h = ActionHandle("move", steps(spy, [("drive", k / 10, float(k)) for k in range(1, 11)]), spy.on_cancel,
                     timeout=2.5)
    assert h.poll().state is ActionState.RUNNING
    assert h.poll().state is ActionState.RUNNING
    fb = h.poll()  # robot_time 3.0 > 2.5
    assert fb.state is ActionState.FAILED
    assert isinstance(h.error, DriverTimeout) and "2.5" in str(h.error)
    assert spy.cancels == 1 and spy.closed
    h.cancel()
    assert spy.cancels == 1


def test_progress_is_clipped():
    spy = Spy()
    h = ActionHandle("x", steps(spy, [("a", -0.3, 0.0), ("b", 1.7, 1.0)]), spy.on_cancel)
    assert h.poll().progress == 0.0
    assert h.poll().progress == 1.0


def test_wait_returns_result_or_raises():
    spy = Spy()
    assert wait(ActionHandle("x", steps(spy, [("a", 0.5, 1.0)] * 3, result="ok"))) == "ok"
    with pytest.raises(GraspSlipped):
        wait(ActionHandle("x", steps(spy, [("a", 0.5, 1.0)], exc=GraspSlipped("s"))))


def test_wait_gives_up_after_max_polls_and_cancels():
    spy = Spy()
    h = ActionHandle("forever", steps(spy, [("a", 0.5, 1.0)] * 100), spy.on_cancel)
    with pytest.raises(DriverTimeout, match="forever"):
        wait(h, max_polls=5)
    assert h.state is ActionState.CANCELLED and spy.cancels == 1


def wall_steps(seconds: float, counter: list):
    """A real-time action: running until ``seconds`` of wall time have passed, counting its polls."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        counter.append(1)
        yield "moving", 0.0, 0.0
    counter.append(1)
    return "arrived"


def test_wait_paces_polls_to_the_period():
    """A real-time action is polled once per period, not spun: 0.2 s at 0.05 s is at most 5 polls."""
    polls: list = []
    assert wait(ActionHandle("x", wall_steps(0.2, polls), period=0.05), max_polls=1000) == "arrived"
    assert len(polls) <= 5
    spun: list = []
    wait(ActionHandle("x", wall_steps(0.05, spun)))
    assert len(spun) > 5  # without a period it spins


# -- check_driver ---------------------------------------------------------------

def test_check_driver_passes_on_stub():
    passed = check_driver(StubDriver())
    assert len(passed) > 30
    assert "grasp_pull advances robot_time" in passed
    assert "reset(seed) twice gives identical observations" in passed


def test_check_driver_passes_on_stub_with_other_settings():
    check_driver(StubDriver(grasp_polls=1, move_polls=7, image_size=(320, 240), coverage=[0.2]))


class Float64Depth(StubDriver):
    name = "float64-depth"

    def observe(self):
        obs = super().observe()
        obs.depth = obs.depth.astype(np.float64)
        return obs


class AcceptsAnything(StubDriver):
    """Forgets to validate its targets (a NaN goes through silently)."""

    name = "accepts-anything"

    def start_grasp_pull(self, grasp_point, target):
        return ActionHandle("grasp_pull", self._grasp_steps(np.asarray(grasp_point, float),
                                                            np.zeros(3), "success", self._epoch))


class FrozenClock(StubDriver):
    name = "frozen-clock"

    @property
    def robot_time(self):
        return 0.0


class LosesSide(StubDriver):
    name = "loses-side"

    def observe(self):
        obs = super().observe()
        obs.side = None
        return obs


@pytest.mark.parametrize("cls, expected", [
    (Float64Depth, ["observe(): depth must be", "float64"]),
    (AcceptsAnything, ["start_grasp_pull(NaN target) raises InvalidTarget",
                       "start_grasp_pull(target on the far side) raises TargetUnreachable"]),
    (FrozenClock, ["grasp_pull advances robot_time", "move_to_side advances robot_time"]),
    (LosesSide, ["observe(): side recorded", "observe() after moving reports the new side"]),
])
def test_check_driver_detects_broken_drivers(cls, expected):
    with pytest.raises(DriverConformanceError) as info:
        check_driver(cls())
    msg = str(info.value)
    assert cls.__name__ in msg
    for text in expected:
        assert text in msg
    assert "deproject(): projects back onto its pixel" not in msg  # only the real breaches are listed


def test_check_driver_rejects_default_robot_name():
    class Nameless(StubDriver):
        name = "robot"

    with pytest.raises(DriverConformanceError, match="has its own robot name"):
        check_driver(Nameless())


class RealTime(StubDriver):
    """A grasp that takes wall time, as a robot's does, with the period its controllers need."""

    name = "real-time"
    tick_period = 0.05

    def start_grasp_pull(self, grasp_point, target):
        handle = super().start_grasp_pull(grasp_point, target)
        handle.period = self.tick_period
        return handle

    def start_move_to_side(self, side):
        handle = super().start_move_to_side(side)
        handle.period = self.tick_period
        return handle

    def _grasp_steps(self, pick, goal, step, epoch):
        yield from wall_steps(0.25, [])
        return (yield from super()._grasp_steps(pick, goal, step, epoch))


def test_check_driver_polls_at_the_drivers_tick_period():
    """0.25 s of grasp in far fewer than 20 polls when they are 0.05 s apart (spun, 20 polls take microseconds)."""
    check_driver(RealTime(), max_polls=20)


class NeverEnds(StubDriver):
    name = "never-ends"

    def _grasp_steps(self, pick, goal, step, epoch):
        while True:
            self._robot_time += 0.01
            yield "grasp", 0.1, self._robot_time


def test_check_driver_cancels_an_action_that_does_not_end():
    d = NeverEnds()
    with pytest.raises(DriverConformanceError) as info:
        check_driver(d, max_polls=50, check_determinism=False)  # (a reset clears the driver's call log)
    msg = str(info.value)
    assert "grasp_pull: finishes within 50 polls" in msg
    assert "a failure is a typed DriverError" not in msg  # it did not fail: it did not end
    assert ("cancel", "grasp_pull") in d.calls and d.cancelled == 2  # the stuck one, then the cancellation check


class UnpacedHandles(RealTime):
    """Declares a tick period but hands out grasp handles without it (they would be spun)."""

    name = "unpaced-handles"

    def start_grasp_pull(self, grasp_point, target):
        handle = super().start_grasp_pull(grasp_point, target)
        handle.period = 0.0
        return handle


def test_check_driver_finds_handles_without_the_drivers_period():
    with pytest.raises(DriverConformanceError, match="grasp_pull: the handle's period is the driver's tick_period"):
        check_driver(UnpacedHandles(), max_polls=100_000)


def test_check_driver_is_the_testing_kits():
    """The conformance checker lives beside the testing kit; bedtask.check_driver is the same function."""
    import bedtask
    import bedtask.testing

    assert bedtask.check_driver is bedtask.testing.check_driver is check_driver
    assert check_driver.__module__ == "bedtask.testing.conformance"
