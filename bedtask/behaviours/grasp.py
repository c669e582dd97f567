"""Grasping and pulling: :class:`GraspPull` grasps the blanket at the pick point and pulls it to the nearest
uncovered bed corner on the robot's side."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from ..coverage import SHEET_HSV, segment_sheet
from ..errors import ConfigError, DriverError, InvalidTarget, TargetUnreachable
from ..geometry import project
from ..manipulator import ActionHandle
from ..nodespec import Param, at_least, between
from ..pickpoints import PickPointResult
from ..types import GraspResult, Observation, Side
from .action import DriverAction
from .base import NAMESPACE, jsonable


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
