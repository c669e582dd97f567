"""A behaviour around one non-blocking driver action: :class:`DriverAction` (the py_trees_ros action-client
pattern)."""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from ..errors import DriverError, DriverFault
from ..manipulator import ActionHandle
from ..types import ActionState
from .base import BedBehaviour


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
