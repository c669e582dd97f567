"""When the ROS drivers give up on a controller's goal (:class:`bedtask_drivers.ros.goals.Deadline`): past its
planned end plus ``action_slack`` on the robot's clock, or when that clock stands still (no ROS needed)."""

from __future__ import annotations

from bedtask_drivers.ros.goals import Deadline

DURATION, SLACK = 10.0, 4.0


def first_overdue(ros_rate: float, wall_step: float = 0.02, wall_end: float = 200.0, freeze_at: float | None = None):
    """Wall time and message of the first overdue answer, the ROS clock running ``ros_rate`` × the wall clock
    (stopping at wall time ``freeze_at``)."""
    d = Deadline(DURATION, SLACK, ros_now=100.0, wall_now=0.0)
    wall = 0.0
    while wall < wall_end:
        wall += wall_step
        ros = 100.0 + ros_rate * (wall if freeze_at is None else min(wall, freeze_at))
        why = d.overdue(ros, wall)
        if why is not None:
            return round(wall, 2), why
    return None, None


def test_on_a_robot_the_limit_is_the_wall_clock():
    wall, why = first_overdue(1.0)
    assert abs(wall - (DURATION + SLACK)) < 0.05 and why == "no result within 14 s"


def test_a_simulator_slower_than_real_time_gets_its_own_time():
    # a busy machine: the simulated robot's goal runs at a third of real time, and is not a silent controller
    wall, why = first_overdue(1 / 3)
    assert abs(wall - 3 * (DURATION + SLACK)) < 0.1 and why == "no result within 14 s"


def test_a_clock_that_stands_still_is_overdue_after_the_slack():
    wall, why = first_overdue(1.0, freeze_at=2.0)
    assert abs(wall - (2.0 + SLACK)) < 0.05 and "the ROS clock has stood still for 4 s" in why
