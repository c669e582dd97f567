"""A DriverFault ends the rollout at once: status ``fault`` with the fault's reason, no attempt or goal after it,
the robot left safe (running actions cancelled, the gripper opened), the run stopped (exit 1, one line) unless
``on_fault: next``; the rows before it whole, nothing after it."""

from __future__ import annotations

import json
from pathlib import Path

import py_trees
import pytest

from bedtask import cli
from bedtask.errors import ConfigError, DriverFault
from bedtask.run import Overrides, read_results, resolve, run_task
from bedtask.run.records import record_problem
from bedtask.run.summary import format_summary, summarise
from bedtask.trees import TreeError, load
from bedtask.types import Side
from bedtask_drivers.stub import StubDriver, move_step, view_step
from bedtask_drivers.stub.script import check_outcomes, check_script

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "tests" / "data" / "trees" / "stub_truth.yaml"
#: the actions that move the robot or send it a goal
GOALS = ("move", "grasp_pull")


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


class FaultyStub(StubDriver):
    """The stub whose rollouts with a seed in ``at`` follow the fault ``scripts`` (the others the defaults);
    ``reset_at``: seeds whose reset itself faults."""

    def __init__(self, at=(), reset_at=(), **scripts):
        super().__init__()
        self.at, self.reset_at, self.scripts = set(at), set(reset_at), scripts
        self.log: list[tuple] = []  # the calls of every rollout, each rollout's after its reset

    def reset(self, seed=None, side=Side.BOTTOM):
        if seed in self.reset_at:
            self.log.append(("reset", seed, "fault"))
            raise DriverFault("scripted: the base did not answer the reset")
        faulty = seed in self.at
        self.outcome_script = check_outcomes(self.scripts.get("outcomes") if faulty else None)
        self.move_script = check_script(self.scripts.get("moves") if faulty else None, "moves", ["ok"], move_step)
        self.view_script = check_script(self.scripts.get("observations") if faulty else None, "observations",
                                        ["synthetic"], view_step)
        super().reset(seed, side)


def _run(tmp_path, driver, rollouts=3, **over):
    task = load(STUB)
    spec = resolve(task, Overrides(out=str(tmp_path), rollouts=rollouts, **over))
    return run_task(task, spec, driver=driver)


def _after_fault(calls):
    """The calls after the last goal or observation (where the fault happened)."""
    last = max(i for i, c in enumerate(calls) if c[0] in (*GOALS, "observe", "observe_top"))
    return calls[last + 1:]


CASES = {
    # name: (scripts, the faulted node, the fault's type and reason)
    "grasp": ({"outcomes": ["success", "fault"]}, "GraspPull", "DriverFault", "driver_fault"),
    "grasp timeout": ({"outcomes": ["timeout"]}, "GraspPull", "DriverTimeout", "timeout"),
    "observe": ({"observations": ["synthetic", "synthetic", "fault"]}, "Perceive", "DriverFault", "driver_fault"),
    "move": ({"moves": ["fault"]}, "Move to the top side", "DriverFault", "driver_fault"),
    "coverage check": ({"observations": ["synthetic", "fault"]}, "CheckCoverage", "DriverFault", "driver_fault"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_fault_ends_the_rollout_and_stops_the_run(tmp_path, case):
    scripts, node, kind, reason = CASES[case]
    driver = FaultyStub(at={1}, **scripts)
    res = _run(tmp_path, driver)
    rows = read_results(tmp_path)
    assert [r["rollout"] for r in rows] == [0, 1]  # the row before it whole, the faulted one, nothing after
    ok, bad = rows
    assert ok["status"] == "success" and "fault" not in ok
    assert bad["status"] == "fault" and record_problem(bad) is None
    assert bad["fault"]["type"] == kind and bad["fault"]["reason"] == reason and bad["fault"]["node"] == node
    assert bad["fault"]["message"] and "\n" not in bad["fault"]["message"]
    assert res.fault is not None and res.fault["rollout"] == 1
    # the attempt during which it happened ended by the fault, none after it
    attempts = bad["attempts"]
    if case == "move":  # the bottom side was made before the move to the top faulted
        assert [a["outcome"] for a in attempts] == ["success", "success"] and bad["sides"].keys() == {"bottom"}
    else:
        last = attempts[-1]
        assert last["status"] == "fault" and last["outcome"] == "fault" and last["failure_reason"] == reason
        assert last["failed_node"] == node
        assert all(a["outcome"] != "fault" for a in attempts[:-1])
    # no goal, no observation after the fault; the gripper opened
    after = _after_fault(driver.calls)
    assert ("release",) in after and not any(c[0] in GOALS for c in after)
    assert "| 1 |" in res.summary  # one fault counted


def test_a_running_action_is_cancelled_at_a_fault(tmp_path):
    (tmp_path / "t.yaml").write_text(
        "version: 1\nrun: {driver: stub, rollouts: 2}\ntree:\n  type: Parallel\n  name: both\n"
        "  children:\n    - {type: MoveToSide, side: top}\n    - {type: Perceive}\n")
    driver = StubDriver(observations=["fault"], move_polls=5)
    task = load(tmp_path / "t.yaml")
    res = run_task(task, resolve(task, Overrides(out=str(tmp_path / "out"))), driver=driver)
    (row,) = read_results(tmp_path / "out")
    assert row["status"] == "fault" and row["fault"]["node"] == "Perceive"
    assert ("cancel", "move_to_side") in driver.calls and driver.calls[-1] == ("release",)
    assert res.fault["rollout"] == 0


def test_on_fault_next_goes_on(tmp_path):
    driver = FaultyStub(at={1}, outcomes=["fault"])
    res = _run(tmp_path, driver, on_fault="next")
    rows = read_results(tmp_path)
    assert [r["status"] for r in rows] == ["success", "fault", "success"] and res.fault is None
    rows_summary = summarise(rows)
    assert rows_summary[0]["faults"] == 1 and rows_summary[0]["rollouts"] == 3
    # the faulted rollout's coverage is not averaged with the others'
    assert rows_summary[0]["coverage_end"][0] == pytest.approx((rows[0]["coverage_end"] + rows[2]["coverage_end"]) / 2)
    assert "faults" in format_summary(rows_summary)


def test_a_fault_in_the_reset_stops_even_with_next(tmp_path):
    driver = FaultyStub(reset_at={1})
    res = _run(tmp_path, driver, on_fault="next")
    rows = read_results(tmp_path)
    assert [r["status"] for r in rows] == ["success", "fault"]
    assert rows[1]["fault"]["during"] == "reset" and rows[1]["attempts"] == [] and record_problem(rows[1]) is None
    assert res.fault["rollout"] == 1
    assert driver.calls[-1] == ("release",)


def _task(tmp_path, on_fault=None, **stub):
    """stub_truth.yaml's tree, run on a stub scripted with ``stub``."""
    run = {"driver": "stub", "rollouts": 2, "out": str(tmp_path / "out"), "drivers": {"stub": stub},
           **({"on_fault": on_fault} if on_fault else {})}
    body = STUB.read_text().split("\ntree:", 1)[1].replace("../../../trees/", str(ROOT / "trees") + "/")
    path = tmp_path / "task.yaml"
    path.write_text(f"version: 1\nrun: {json.dumps(run)}\ntree:{body}")
    return path


def test_cli_exits_1_with_one_line(tmp_path, capsys):
    path = _task(tmp_path, outcomes=["fault"])
    assert cli.main(["run", str(path), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: the robot faulted in rollout 0: ") and "GraspPull" in err[-1]
    assert sum(1 for line in err if line.startswith("error:")) == 1
    rows = read_results(tmp_path / "out")
    assert [r["status"] for r in rows] == ["fault"]
    assert "faults" in (tmp_path / "out" / "summary.md").read_text()


def test_cli_on_fault_next(tmp_path, capsys):
    path = _task(tmp_path, on_fault="next", outcomes=["fault"])
    assert cli.main(["run", str(path), "--quiet"]) == 0
    assert [r["status"] for r in read_results(tmp_path / "out")] == ["fault", "fault"]
    assert cli.main(["run", str(path), "--quiet", "--on-fault", "stop", "--overwrite"]) == 1
    assert [r["status"] for r in read_results(tmp_path / "out")] == ["fault"]


def test_on_fault_is_checked(tmp_path):
    path = _task(tmp_path, on_fault="later")
    with pytest.raises(TreeError, match=r"on_fault.*stop, next"):
        load(path)
    with pytest.raises(ConfigError, match="--on-fault"):
        resolve(load(STUB), Overrides(on_fault="later"))


def test_ordinary_failures_are_no_faults(tmp_path):
    driver = FaultyStub(at={0, 1}, outcomes=["miss", "slip", "unreachable", "success"])
    res = _run(tmp_path, driver, rollouts=2)
    rows = read_results(tmp_path)
    assert res.fault is None and [r["status"] for r in rows] == ["success", "success"]
    assert all("fault" not in r for r in rows)
    assert [a["failure_reason"] for a in rows[0]["attempts"][:3]] == ["grasp_missed", "grasp_slipped", "unreachable"]


def test_a_workers_fault_stops_the_run_in_order(tmp_path, cores_to_ourselves, ray_engine):
    path = _task(tmp_path, outcomes=["success", "fault"])
    task = load(path)
    res = run_task(task, resolve(task, Overrides(rollouts=6)), engine=ray_engine)
    rows = read_results(tmp_path / "out")
    assert [(r["rollout"], r["status"]) for r in rows] == [(0, "fault")]  # nothing after it, though others ran
    assert res.fault["rollout"] == 0 and res.fault["node"] == "GraspPull"
    assert [a["outcome"] for a in rows[0]["attempts"]] == ["success", "fault"]
    res = run_task(task, resolve(task, Overrides(rollouts=6, on_fault="next")), engine=ray_engine,
                   existing="overwrite")
    assert [r["status"] for r in read_results(tmp_path / "out")] == ["fault"] * 6 and res.fault is None
    assert "| 6 | 6 |" in res.summary
