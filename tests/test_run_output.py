"""Output that says what happened: each rollout's row and console line say whether the bed was made
(``bed_made``, ``sides_covered``) beside the tree's status, the summary counts beds and sides per rollout, says
what ± is and names what picked; rollouts are numbered from 0 on the console, in the files and in replay."""

import io
import json
from pathlib import Path

import py_trees
import pytest

import bedtask
from bedtask import cli
from bedtask.errors import ConfigError
from bedtask.run import Progress, format_summary, read_results, read_timing, replay, summarise

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "trees" / "bed_making.yaml").as_posix()


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def _task(tmp_path: Path, coverage: list[float], bottom: float = 0.75, top: float = 0.75) -> Path:
    """The paper's two sides on the stub (truth checker; at most 4 attempts on the bottom, 2 on the top) whose
    coverage after k successful grasps is ``coverage[k]``."""
    path = tmp_path / "task.yaml"
    path.write_text(f"""
run: {{driver: stub, strategy: oracle, rollouts: 1, drivers: {{stub: {{coverage: {json.dumps(coverage)}}}}}}}
tree:
  type: Sequence
  name: Make the bed
  children:
    - {{type: MeasureCoverage, label: start, blackboard: {{coverage: /bed/coverage_start}}}}
    - {{type: Subtree, file: {PAPER}, use: make_side, args: {{side: bottom, checker: truth, threshold: {bottom}}}}}
    - {{type: Subtree, file: {PAPER}, use: make_side,
       args: {{side: top, checker: truth, threshold: {top}, attempts: 2}}}}
    - {{type: MeasureCoverage, label: end, blackboard: {{coverage: /bed/coverage_end}}}}
""")
    return path


def _run(task: Path, tmp_path: Path, **kw):
    stream = io.StringIO()
    report = bedtask.run_tree(task, out=tmp_path / "run", progress=Progress(stream, tty=False), **kw)
    return report, stream.getvalue()


def test_a_rollout_with_both_sides_given_up_says_the_bed_was_not_made(tmp_path):
    report, console = _run(_task(tmp_path, [0.6]), tmp_path)  # the coverage never reaches 0.75
    (row,) = read_results(tmp_path / "run")
    assert row["status"] == "success"  # the tree gives a side up and goes on: its own success
    assert row["bed_made"] is False and row["sides_covered"] == 0 and row["grasps"] == 6
    assert report.rollouts[0].bed_made is False and report.rollouts[0].sides_covered == 0
    line = next(x for x in console.splitlines() if x.startswith("rollout 0 (seed 0; 1/1 done):"))
    assert ("bed not made, sides covered 0/2 (bottom not covered after 4 attempt(s), top not covered after 2), "
            "tree success; coverage 59.8% -> 59.8%, 6 grasps") in line
    assert "| oracle | stub | - | 1 | 0 | 0/1 | 0/2 |" in report.summary


def test_a_made_bed_and_a_half_made_one(tmp_path):
    _, console = _run(_task(tmp_path, [0.6, 0.8]), tmp_path / "made")
    (row,) = read_results(tmp_path / "made" / "run")
    assert row["bed_made"] is True and row["sides_covered"] == 2
    assert "bed made, sides covered 2/2 (bottom covered after 1 attempt(s), top covered after 1), tree success" \
        in console
    _, console = _run(_task(tmp_path, [0.6, 0.8], top=0.95), tmp_path / "half")  # the top never passes 0.95
    (row,) = read_results(tmp_path / "half" / "run")
    assert row["status"] == "success" and row["bed_made"] is False and row["sides_covered"] == 1
    assert "bed not made, sides covered 1/2 (bottom covered after 1 attempt(s), top not covered after 2)" in console


def test_the_summary_counts_beds_and_sides_per_rollout_and_says_what_plus_minus_is():
    made = {"strategy": "oracle", "robot": "stub", "blanket": None, "status": "success", "grasps": 3,
            "bed_made": True, "sides_covered": 2}
    rows = [made, dict(made, bed_made=False, sides_covered=1), dict(made, bed_made=False, sides_covered=0),
            dict(made, status="fault", bed_made=False, sides_covered=1)]
    (row,) = summarise(rows)
    assert (row["rollouts"], row["faults"], row["beds_made"], row["sides_covered"], row["sides"]) == (4, 1, 1, 4, 8)
    text = format_summary([row])
    assert "| beds made | sides covered |" in text and "| 4 | 1 | 1/4 | 4/8 |" in text
    assert "sample standard deviation" in text
    # a row of a run made before the fields: its verdict from its attempts' checks
    old = {"strategy": "oracle", "robot": "stub", "blanket": None, "status": "success",
           "attempts": [{"side": "bottom", "check": {"passed": False}}, {"side": "bottom", "check": {"passed": True}},
                        {"side": "top", "check": {"passed": True}}]}
    (row,) = summarise([old])
    assert (row["beds_made"], row["sides_covered"]) == (1, 2)


def test_rows_are_labelled_by_what_picked(tmp_path):
    path = tmp_path / "own.yaml"
    path.write_text(f"""
run: {{driver: stub, strategy: oracle, rollouts: 1}}
tree:
  type: Sequence
  children:
    - {{type: MeasureCoverage, label: start, blackboard: {{coverage: /bed/coverage_start}}}}
    - type: Subtree
      file: {PAPER}
      use: make_side
      args: {{side: bottom, checker: truth, threshold: 0.75}}
    - type: MoveToSide
      side: top
    - type: RecordAttempt
      child:
        type: Sequence
        memory: true
        children:
          - {{type: Perceive}}
          - {{type: SelectPickPoint, strategy: random}}
          - {{type: GraspPull}}
""")
    report, _ = _run(path, tmp_path)
    row = report.rollouts[0].row
    assert row["strategy"] == "oracle"  # the run's, as before
    assert {a["strategy"] for a in row["attempts"]} == {"oracle", "random"}
    assert "| oracle+random | stub |" in report.summary and "| oracle | stub |" not in report.summary
    assert summarise([{**row, "attempts": [a for a in row["attempts"] if a["side"] == "bottom"]}])[0]["strategy"] \
        == "oracle"


def test_one_numbering_of_rollouts_on_the_console_in_the_files_and_in_replay(tmp_path, capsys):
    task = _task(tmp_path, [0.6, 0.8])
    assert cli.main(["run", str(task), "--rollouts", "2", "--seed", "5", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "rollouts 0..1 (seeds 5..6)" in err
    assert "rollout 0 (seed 5; 1/2 done): bed made" in err and "rollout 1 (seed 6; 2/2 done): bed made" in err
    assert "rollout 2" not in err and "rollout 1/2" not in err
    assert "rollout 1 (1/2 done) | bottom side" in err  # the progress lines number them the same
    assert [(r["rollout"], r["seed"]) for r in read_results(tmp_path / "r")] == [(0, 5), (1, 6)]
    out = io.StringIO()
    replay(tmp_path / "r", rollout=1, out=out)
    assert out.getvalue().startswith("== rollout 1 (seed 6)")
    assert "robot time" in out.getvalue() and "t=" not in out.getvalue()
    with pytest.raises(ConfigError, match=r"no rollout 2 in this tick log \(rollouts: 0-1\)"):
        replay(tmp_path / "r", rollout=2, out=io.StringIO())


def test_the_closing_line_lists_run_json_and_timing_has_no_null_milliseconds(tmp_path):
    report, _ = _run(_task(tmp_path, [0.6, 0.8]), tmp_path)
    line = report.wrote_line()
    assert line.startswith(f"wrote {tmp_path / 'run' / 'run.json'}, ") and "results.jsonl" in line
    (timing,) = read_timing(tmp_path / "run")
    # the oracle and the truth checker time nothing of their own: no strategy_ms/check_ms (was null)
    assert timing["attempts"] and all(set(a) == {"wall_time"} for a in timing["attempts"])


def test_the_progress_lines_number_rollouts_from_0_and_count_those_done():
    stream = io.StringIO()
    progress = Progress(stream, tty=False)
    progress.update(3, 5, "bottom", 2, "GraspPull: approach", 4.0, done=3)
    progress.update(None, 5, None, None, "2 rollout(s) to go", None, done=3)  # rollouts on workers
    assert stream.getvalue().splitlines() == [
        "rollout 3 (3/5 done) | bottom side | attempt 2 | GraspPull: approach | ETA 0:04",
        "rollouts (3/5 done) | moving | - | 2 rollout(s) to go | ETA --"]
