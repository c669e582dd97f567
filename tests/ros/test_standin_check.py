"""The stand-in's checker (``tests/ros/standin/check.py``) on hand-written records: what counts as a goal sent
after a fault."""

from __future__ import annotations

import json

from tests.ros.standin import check as standin_check

ARM = "/hsrb/arm_trajectory_controller/follow_joint_trajectory"


def _record(tmp_path, events):
    path = tmp_path / "record.jsonl"
    path.write_text("".join(json.dumps(e) + "\n" for e in events))
    return path


def _arm_goal(t, goal_id):
    return {"type": "goal", "role": "arm", "action": ARM, "receipt": t, "id": goal_id}


def test_the_goal_that_carries_the_fault_is_not_sent_after_it_even_when_recorded_after_it(tmp_path):
    # a recorder's callbacks run in any order: the silent goal may be written 20 ms after the fault it caused
    record = _record(tmp_path, [{"type": "fault", "kind": "arm_silent", "t": 10.0, "goal_id": "pull"},
                                _arm_goal(10.02, "pull")])
    assert standin_check.check(record, "hsr")["after_fault"] == []


def test_any_other_goal_after_the_fault_is_reported(tmp_path):
    record = _record(tmp_path, [{"type": "fault", "kind": "arm_silent", "t": 10.0, "goal_id": "pull"},
                                _arm_goal(10.02, "pull"), _arm_goal(10.5, "next")])
    after = standin_check.check(record, "hsr")["after_fault"]
    assert [(a["role"], a["after_s"]) for a in after] == [("arm", 0.5)]


def test_a_fault_no_goal_carries_reports_every_goal_after_it(tmp_path):
    record = _record(tmp_path, [{"type": "fault", "kind": "camera_stop", "t": 10.0}, _arm_goal(10.02, "pull")])
    assert len(standin_check.check(record, "hsr")["after_fault"]) == 1
