"""Getting to a side and looking: :class:`MoveToSide` (drive the base to a long side) and :class:`Perceive`
(a head-camera RGB-D observation)."""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from ..manipulator import ActionHandle
from ..nodespec import Param
from ..types import Side
from .action import DriverAction
from .base import NAMESPACE, BedBehaviour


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
        obs = self.observe()
        if isinstance(obs, Status):
            return obs
        self.write("observation", obs)
        self.feedback_message = f"observed from the {obs.side.value if obs.side else '?'} side"
        return Status.SUCCESS
