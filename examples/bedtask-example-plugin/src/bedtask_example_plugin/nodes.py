"""``Settle``: a behaviour that waits some ticks, e.g. for the cloth to settle after a pull."""

from __future__ import annotations

from py_trees.common import Status

from bedtask.behaviours import BedBehaviour
from bedtask.nodespec import Param, at_least


class Settle(BedBehaviour):
    """Wait ``ticks`` ticks (RUNNING), then SUCCESS: lets the cloth settle before the next look."""

    PARAMS = {"ticks": Param("int", 2, "how many ticks to wait", check=at_least(0))}

    def __init__(self, name: str = "Settle", ticks: int = 2, keys: dict | None = None) -> None:
        super().__init__(name, keys)
        self.ticks = int(ticks)
        self.waited = 0

    def initialise(self) -> None:
        self.waited = 0

    def update(self) -> Status:
        if self.held():  # the robot faulted: end at once, as every bedtask behaviour does
            return self.halt()
        if self.waited >= self.ticks:
            self.feedback_message = f"settled after {self.waited} ticks"
            return Status.SUCCESS
        self.waited += 1
        self.feedback_message = f"settling ({self.waited}/{self.ticks})"
        return Status.RUNNING
