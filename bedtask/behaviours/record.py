"""The attempt recorder: :class:`RecordAttempt`, the decorator that records one grasp attempt of its child
subtree and appends it to ``/bed/attempts``."""

from __future__ import annotations

import time
from typing import Any

import py_trees
from py_trees.common import Status

from ..errors import ConfigError, DriverError, DriverFault
from ..media import draw_attempt
from ..nodespec import Param
from ..pickpoints import PickPointResult, PickPointStrategy
from ..types import Observation
from .base import NAMESPACE, BlackboardNode, jsonable, latch_fault, latched_fault
from .coverage import measure_top_coverage


class RecordAttempt(BlackboardNode, py_trees.decorators.Decorator):
    """Decorator: one grasp attempt of its child subtree, recorded.

    ``initialise`` opens a record (side, attempt index on that side, robot and
    wall clocks, coverage before from the top-down camera when ``coverage`` is
    ``"top"``) and clears the per-attempt keys (``observation``, ``pick``,
    ``grasp``, ``check``, ``failure``) so nothing stale leaks in.  When the
    child ends, the record is completed from those keys and appended to
    ``attempts``; the decorator returns the child's status unchanged.  A
    pre-empted attempt is recorded with status ``cancelled``; the attempt during
    which the robot faulted (:func:`latch_fault`) with status and outcome
    ``fault`` (the fault's reason, message and node as ``failure_*``), and no
    attempt is opened after it.

    A record (JSON-friendly dict): ``side``, ``attempt`` (1-based, per side),
    ``status`` (``success``: the side was judged covered / ``failure`` /
    ``cancelled`` / ``fault``), ``outcome`` (``success`` when the grasp-pull completed,
    ``fault`` when the robot faulted, else ``failure``), ``failure_reason`` (``null`` on a successful grasp, else
    ``no_pick_point``, ``grasp_missed``, ... — the reasons of
    :mod:`bedtask.behaviours`), ``failure_detail``, ``failed_node``,
    ``grasp_started``, ``pick_px``, ``pick_xyz`` (bed frame), ``target_xyz``,
    ``target_corner``, ``strategy`` and ``strategy_info``, ``check``,
    ``coverage_before``/``coverage_after`` (top-down image coverage, or
    ``null`` with ``coverage: none``), ``robot_time`` (robot seconds the
    attempt took), ``robot_time_end``, ``wall_time``.
    """

    PARAMS = {"coverage": Param("str", "top", "measure coverage before/after each attempt with the "
                                "top-down camera ('top') or not ('none')", choices=("top", "none"))}
    READS: dict[str, str] = {}
    WRITES = {
        "attempts": f"{NAMESPACE}/attempts",
        "observation": f"{NAMESPACE}/observation",
        "pick": f"{NAMESPACE}/pick",
        "grasp": f"{NAMESPACE}/grasp",
        "check": f"{NAMESPACE}/check",
        "failure": f"{NAMESPACE}/failure",
    }
    #: the keys it clears at the start of an attempt (it "writes" them, so readers downstream are satisfied)
    CLEARS = ("observation", "pick", "grasp", "check", "failure")

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, coverage: str = "top",
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name=name, child=child)
        if coverage not in ("top", "none"):
            raise ConfigError(f"{name}: coverage must be 'top' or 'none', got {coverage!r}")
        self.coverage_mode = coverage
        self.attach_ports(keys)
        self.strategy: PickPointStrategy | None = None
        self.record: dict | None = None
        self._t0 = (0.0, 0.0)

    def setup(self, **kwargs: Any) -> None:
        """Take the driver and images (:meth:`BlackboardNode.setup`) and the run's ``strategy``, if any (an
        attempt names it when its pick point does not say which strategy picked)."""
        super().setup(**kwargs)
        self.strategy = kwargs.get("strategy")

    def _measure(self) -> tuple[Observation, Any] | None:
        """The top-down observation and its coverage, or ``None`` (mode off, the robot faulted, or the camera
        failed: a :class:`~bedtask.errors.DriverFault` is latched)."""
        if self.coverage_mode != "top" or latched_fault() is not None:
            return None
        try:
            return measure_top_coverage(self.driver)
        except DriverFault as exc:
            latch_fault(exc, self.name)
            return None
        except (DriverError, ValueError):
            return None

    @staticmethod
    def _value(measured: tuple[Observation, Any] | None) -> float | None:
        return None if measured is None else round(float(measured[1].coverage), 6)

    def initialise(self) -> None:
        if latched_fault() is not None:  # the robot faulted: no attempt after it
            self.record = None
            self.feedback_message = "not run: the robot faulted"
            return
        attempts = self.read("attempts", None) or []
        side = self.driver.side
        side_name = side.value if side is not None else None
        index = 1 + sum(1 for a in attempts if a.get("side") == side_name)
        for port in self.CLEARS:
            self.write(port, None)
        self._t0 = (self.driver.robot_time, time.perf_counter())
        self.record = {"side": side_name, "attempt": index, "robot_time_start": round(self._t0[0], 6),
                       "coverage_before": self._value(self._measure())}
        self.feedback_message = f"attempt {index} on the {side_name} side"

    def update(self) -> Status:
        status = self.decorated.status
        if status == Status.RUNNING:
            self.feedback_message = self.decorated.feedback_message
            return Status.RUNNING
        self._finish("success" if status == Status.SUCCESS else "failure")
        return status

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.record is not None:
            self._finish("cancelled")

    def _finish(self, status: str) -> None:
        """Complete the open record from the per-attempt keys, append it to ``attempts``, save its images."""
        rec = self.record
        if rec is None:
            return
        self.record = None
        grasp = self.read("grasp", None) or {}
        failure = self.read("failure", None)
        after = self._measure() if status != "cancelled" else None
        rec.update(attempt_outcome(status, grasp, failure, latched_fault()))
        rec.update(self._what_was_done(grasp))
        rec.update({
            "coverage_after": self._value(after),
            "robot_time": round(self.driver.robot_time - self._t0[0], 6),
            "robot_time_end": round(self.driver.robot_time, 6),
            "wall_time": round(time.perf_counter() - self._t0[1], 6),
        })
        check = rec["check"]
        rec["covered"] = bool(check and check.get("passed"))
        rec = jsonable(rec)
        self.write("attempts", [*(self.read("attempts", None) or []), rec])
        self._save_images(rec, failure, after)

    def _what_was_done(self, grasp: dict) -> dict:
        """The record's fields from the pick point, the grasp and the check: where, with what, what it said."""
        pick = self.read("pick", None)
        picked = isinstance(pick, PickPointResult)
        info = dict(pick.info) if picked else {}
        strategy = info.pop("strategy", getattr(self.strategy, "name", None))
        return {
            "grasp_started": bool(grasp.get("started", False)),
            "pick_px": [pick.point.u, pick.point.v] if picked and pick.ok else None,
            "pick_xyz": grasp.get("grasp_point"),
            "target_xyz": grasp.get("target"),
            "target_corner": grasp.get("corner"),
            "strategy": strategy,
            "strategy_info": info or None,
            "grasp": {k: grasp[k] for k in ("uncovered", "release_point", "pulled", "driver_info") if k in grasp}
            or None,
            "check": self.read("check", None),
        }

    def _save_images(self, rec: dict, failure: Any, after: tuple[Observation, Any] | None) -> None:
        """With images on: the head image labelled with the attempt's outcome (:func:`attempt_label`), and the
        top-down capture that measured ``coverage_after``."""
        obs = self.read("observation", None)
        if self.images is None or not isinstance(obs, Observation):
            return
        img = draw_attempt(obs, rec["pick_px"], rec["target_xyz"], rec["pick_xyz"], attempt_label(rec, failure))
        self.images.save(f"{rec['side']}_a{rec['attempt']}_head", img)
        if after is not None:  # the same top-down capture that measured coverage_after
            top, result = after
            self.images.save(f"{rec['side']}_a{rec['attempt']}_top", result.draw(top.rgb))


def attempt_outcome(status: str, grasp: dict, failure: Any, fault: dict | None) -> dict:
    """An attempt's ``status``, ``outcome`` (of the grasp-pull) and ``failure_*`` fields, from the child's
    ``status`` (``success``, ``failure`` or ``cancelled``), the ``grasp`` record, the ``failure`` the
    behaviours wrote and the rollout's latched ``fault`` (which ends the attempt: status and outcome
    ``fault``).  ``failure_reason`` is ``None`` when the grasp-pull succeeded."""
    outcome = "success" if grasp.get("outcome") == "success" else "failure"
    reason = detail = node = None
    if fault is not None:  # the attempt during which the robot faulted: ended by the fault
        status = outcome = "fault"
        reason, detail, node = fault.get("reason"), fault.get("message"), fault.get("node")
    elif outcome == "failure":
        if status == "cancelled":
            reason, detail = "cancelled", "the attempt was pre-empted"
        elif isinstance(failure, dict):
            reason, detail, node = failure.get("reason"), failure.get("detail"), failure.get("node")
        else:
            reason = grasp.get("reason") or "unknown"
    return {"status": status, "outcome": outcome, "failure_reason": reason, "failure_detail": detail,
            "failed_node": node}


def attempt_label(rec: dict, failure: Any = None) -> str:
    """The caption of an attempt's head image: its side and number, its true outcome (the attempt's
    ``status``: a grasp-pull that succeeded on a side the check then found not covered is a ``failure``), why
    it failed (``failure_reason``, else the reason the failing node wrote, e.g. ``not_covered``) and what the
    coverage check said, e.g. ``bottom #1: failure (not_covered), near side 70.2% < 90%``."""
    why = rec.get("failure_reason")
    if why is None and rec.get("status") == "failure" and isinstance(failure, dict):
        why = failure.get("reason")
    check = rec.get("check")
    return (f"{rec['side']} #{rec['attempt']}: {rec['status']}" + (f" ({why})" if why else "")
            + (f", near side {check['says']}" if check and check.get("says") else ""))
