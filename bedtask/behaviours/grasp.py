"""Grasping and pulling: :class:`GraspPull` grasps the blanket at the pick point and pulls it to the nearest
uncovered bed corner on the robot's side."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from ..errors import ConfigError, DriverError, InvalidTarget, TargetUnreachable
from ..manipulator import ActionHandle
from ..nodespec import Param, at_least, between
from ..pickpoints import PickPointResult
from ..pulltarget import CORNERS, PullTarget
from ..types import GraspResult, Observation, Side
from .action import DriverAction
from .base import NAMESPACE, jsonable

#: the pull-target rule's defaults, GraspPull's
RULE = PullTarget()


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
    over the bed top (:class:`~bedtask.pulltarget.PullTarget`, the rule).

    Writes ``grasp`` = a record with ``grasp_point``, ``target``, ``corner``,
    ``uncovered`` (per corner), ``outcome`` and, on success, the driver's
    ``release_point``/``pulled``; fails with the driver's reason
    (``grasp_missed``, ``grasp_slipped``, ``unreachable``, ``invalid_target``,
    ``driver_fault``).  Pre-empting it cancels the grasp (the gripper opens).
    """

    PARAMS = {
        "beyond": Param("float", RULE.beyond, "pull this far past the corner (m)", check=between(0.0, 0.2)),
        "above": Param("float", RULE.above, "release this high above the bed top (m)", check=between(0.0, 0.3)),
        "inset": Param("float", RULE.inset, "probe coverage this far inside the corner (m)", check=between(0.0, 0.3)),
        "window_px": Param("int", RULE.window_px, "half size of the probe window (px)", check=at_least(1)),
        "uncovered_fraction": Param("float", RULE.uncovered_fraction,
                                    "sheet fraction of the window that means uncovered", check=between(0.0, 1.0)),
        "default_corner": Param("str", RULE.default_corner, "the corner to pull to when none looks uncovered",
                                choices=("head", "foot")),
    }
    READS = {"observation": f"{NAMESPACE}/observation", "pick": f"{NAMESPACE}/pick"}
    WRITES = {"grasp": f"{NAMESPACE}/grasp"}

    CORNERS = CORNERS

    def __init__(self, name: str = "GraspPull", beyond: float = RULE.beyond, above: float = RULE.above,
                 inset: float = RULE.inset, window_px: int = RULE.window_px,
                 uncovered_fraction: float = RULE.uncovered_fraction, default_corner: str = RULE.default_corner,
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        if default_corner not in self.CORNERS:
            raise ConfigError(f"{name}: default_corner must be 'head' or 'foot', got {default_corner!r}")
        self.beyond, self.above, self.inset = float(beyond), float(above), float(inset)
        self.window_px, self.uncovered_fraction = int(window_px), float(uncovered_fraction)
        self.default_corner = default_corner
        self.record: dict = {}

    # -- the target ---------------------------------------------------------------
    @property
    def rule(self) -> PullTarget:
        """The pull-target rule with this node's parameters."""
        return PullTarget(self.beyond, self.above, self.inset, self.window_px, self.uncovered_fraction,
                          self.default_corner)

    def corner_uncovered(self, obs: Observation, side: Side) -> dict[str, float | None]:
        """Per corner (head, foot) on ``side``: the sheet fraction seen just inside it, or ``None`` if not in view."""
        return self.rule.corner_uncovered(obs, side, self.driver.bed)

    def choose_target(self, obs: Observation, side: Side, grasp: np.ndarray) -> tuple[np.ndarray, str, dict]:
        """``(target, corner name, sheet fraction per corner)`` for a grasp at ``grasp`` from ``side``."""
        return self.rule.choose(obs, side, grasp, self.driver.bed)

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
        self.write("grasp", jsonable(self.record))
        self.feedback_message = f"pulled to the {self.record.get('corner')} corner"
        return Status.SUCCESS

    def failed(self, error: DriverError) -> Status:
        self.record.update({"outcome": "failure", "reason": error.reason})
        self.write("grasp", jsonable(self.record))
        return super().failed(error)

    def terminate(self, new_status: Status) -> None:
        running = self.handle is not None and not self.handle.state.done
        super().terminate(new_status)
        if new_status == Status.INVALID and running:
            self.record.update({"outcome": "failure", "reason": "cancelled"})
            self.write("grasp", jsonable(self.record))
