"""The Python API of a run (``bedtask.run_tree``): its documented example, its inputs, and ``bedtask run`` on it."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

import bedtask
from bedtask.cli import main
from bedtask.errors import ConfigError
from bedtask.pickpoints.analytic import AnalyticStrategy

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "trees" / "bed_making.yaml"
SMALL = """\
version: 1
run: {driver: stub, strategy: random}
tree:
  type: Sequence
  children:
    - {type: MoveToSide, side: bottom}
    - {type: Perceive}
    - {type: SelectPickPoint}
    - {type: GraspPull}
"""


def test_the_documented_example_runs(monkeypatch):
    text = (ROOT / "docs" / "running.md").read_text()
    section = text[text.index("## From Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(ROOT)
    exec(compile(code, "docs/running.md", "exec"), {})  # noqa: S102 - our own documentation (it asserts)


def test_records_are_objects_matching_the_files(tmp_path):
    strategy = AnalyticStrategy()
    report = bedtask.run_tree(PAPER, driver="stub", strategy=strategy, rollouts=2, seed=3, out=tmp_path / "r")
    assert report.out == tmp_path / "r" and report.count == 2 and report.fault is None
    rows = [json.loads(line) for line in (tmp_path / "r" / "results.jsonl").read_text().splitlines()]
    assert [dataclasses.is_dataclass(r) for r in report.rollouts] == [True, True]
    assert [r.row for r in report.rollouts] == rows
    first = report.rollouts[0]
    assert (first.rollout, first.seed, first.driver, first.strategy) == (0, 3, "stub", "analytic")
    assert isinstance(first.attempts[0], bedtask.Attempt) and first.attempts[0].side == "bottom"
    assert first.grasps == sum(a.row["grasp_started"] for a in first.attempts)
    assert strategy.bed == bedtask.BedGeometry()  # set to the driver's bed, as make_strategy does
    assert report.summary.startswith("# bed_making.yaml: 2 rollout(s)")


@pytest.mark.parametrize("tree", [SMALL, "mapping"])
def test_a_tree_from_yaml_text_or_a_mapping_with_no_output_folder(tree, tmp_path, monkeypatch):
    import yaml

    monkeypatch.chdir(tmp_path)
    report = bedtask.run_tree(yaml.safe_load(SMALL) if tree == "mapping" else tree, rollouts=2)
    assert report.out is None and report.files == {} and list(tmp_path.iterdir()) == []
    assert [(r.driver, r.strategy, r.status) for r in report.rollouts] == [("stub", "random", "success")] * 2


def test_a_driver_instance_is_used_and_left_open():
    from bedtask_drivers.stub import StubDriver

    driver = StubDriver()
    report = bedtask.run_tree(SMALL, driver=driver, strategy="analytic")
    assert report.rollouts[0].driver == "stub" and report.rollouts[0].strategy == "analytic"
    assert driver.calls and driver.observe() is not None  # not closed: the caller's


@pytest.mark.parametrize("kwargs, message", [
    ({"tree": 3}, "tree must be a task file's path, YAML text, a mapping or a TaskFile, got int"),
    ({"tree": "nowhere.yaml"}, "task file 'nowhere.yaml' not found"),
    ({"strategy": AnalyticStrategy},
     r"strategy must be a name or a PickPointStrategy instance \(AnalyticStrategy\(\)\)"),
    ({"strategy": AnalyticStrategy(), "workers": 2}, "a strategy instance runs in this process"),
    ({"strategy": AnalyticStrategy(), "params": {"snap": 0}}, "params go with a strategy name"),
    ({"strategy": "analytc"}, "did you mean 'analytic'"),
    ({"rollouts": 0}, "--rollouts must be >= 1"),
])
def test_bad_input_is_one_config_error(kwargs, message):
    kwargs = {"tree": SMALL, **kwargs}
    with pytest.raises(ConfigError, match=message):
        bedtask.run_tree(kwargs.pop("tree"), **kwargs)


def test_bedtask_run_is_built_on_run_tree(tmp_path, monkeypatch, capsys):
    import bedtask.run

    calls = []
    real = bedtask.run.run_tree

    def spy(tree, **kwargs):
        calls.append(kwargs)
        return real(tree, **kwargs)

    monkeypatch.setattr(bedtask.run, "run_tree", spy)
    out = tmp_path / "r"
    assert main(["run", str(PAPER), "--driver", "stub", "--strategy", "random", "--rollouts", "1", "--seed", "5",
                 "--out", str(out), "--quiet", "--on-fault", "next", "--workers", "1"]) == 0
    (kwargs,) = calls
    assert {k: kwargs[k] for k in ("driver", "strategy", "rollouts", "seed", "out", "on_fault", "workers")} == {
        "driver": "stub", "strategy": "random", "rollouts": 1, "seed": 5, "out": str(out), "on_fault": "next",
        "workers": 1}
    assert f"wrote {out / 'run.json'}, {out / 'results.jsonl'}" in capsys.readouterr().out
