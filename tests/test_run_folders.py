"""Run folders (issue 32, defects 1, 2 and 7): a run deletes only what a run wrote and only when asked, and
refuses a folder that holds something else; one writer at a time (the folder is locked); and every reader
of ``results.jsonl`` (``run --resume``, ``summary``, ``reproduce`` and its report) checks the rows against
the run they belong to, in one shared validation."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import py_trees
import pytest

from bedtask import cli
from bedtask.errors import ConfigError
from bedtask.run import Overrides, read_results, read_run, resolve, run_task
from bedtask.trees import load

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "tests" / "data" / "trees" / "stub_truth.yaml"
BEDTASK = [sys.executable, "-c", "import sys; from bedtask.cli import main; sys.exit(main(sys.argv[1:]))"]


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def _main(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line_error(code, err, *expect, status=2):
    lines = [ln for ln in err.splitlines() if not ln.startswith("note:")]
    assert code == status, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for e in expect:
        assert e in lines[0], lines[0]
    return lines[0]


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _rows(folder: Path) -> list[int]:
    return [json.loads(ln)["rollout"] for ln in (folder / "results.jsonl").read_text().splitlines()]


# ---------------------------------------------------------------- 1. nothing deleted that a run did not write


def _dataset(folder: Path) -> None:
    """What ``bedtask collect`` leaves (its layout, not its content)."""
    (folder / "images" / "hsr").mkdir(parents=True)
    (folder / "images" / "hsr" / "hsr-00000_p00_rgb.png").write_bytes(b"png")
    (folder / "manifest.csv").write_text("sample,robot\n")
    (folder / "meta.json").write_text("{}\n")


@pytest.mark.parametrize("flag", [[], ["--resume"], ["--overwrite"]], ids=["no flag", "resume", "overwrite"])
def test_a_dataset_folder_is_refused_and_keeps_its_images(tmp_path, capsys, flag):
    _dataset(tmp_path)
    before = _tree(tmp_path)
    code, out, err = _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--rollouts", 1, *flag)
    _one_line_error(code, err, "a dataset", "manifest.csv")
    assert _tree(tmp_path) == before and not (tmp_path / ".lock").exists()


@pytest.mark.parametrize("flag", [[], ["--resume"], ["--overwrite"]], ids=["no flag", "resume", "overwrite"])
def test_a_reproduction_or_unknown_files_are_refused_and_kept(tmp_path, capsys, flag):
    repro = tmp_path / "repro"
    (repro / "runs").mkdir(parents=True)
    (repro / "plan.json").write_text("{}\n")
    holiday = tmp_path / "holiday"
    (holiday / "images").mkdir(parents=True)
    (holiday / "images" / "holiday.jpg").write_bytes(b"jpeg")
    for folder, expect in ((repro, "plan.json"), (holiday, "images/holiday.jpg")):
        before = _tree(folder)
        code, out, err = _main(capsys, "run", STUB, "--out", folder, "--quiet", "--rollouts", 1, *flag)
        _one_line_error(code, err, str(folder), expect)
        assert _tree(folder) == before


def test_a_run_folder_with_a_users_file_is_refused_even_with_overwrite(tmp_path, capsys):
    assert _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--rollouts", 2, "--images")[0] == 0
    (tmp_path / "images" / "holiday.jpg").write_bytes(b"jpeg")
    (tmp_path / "notes.txt").write_text("mine\n")
    before = _tree(tmp_path)
    for flag in ([], ["--resume"], ["--overwrite"]):
        code, out, err = _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--rollouts", 2, "--images", *flag)
        _one_line_error(code, err, "images/holiday.jpg", "notes.txt")
        assert _tree(tmp_path) == before


def test_the_normal_flows_still_work(tmp_path, capsys):
    # a fresh run into a new folder and into an empty one
    assert _main(capsys, "run", STUB, "--out", tmp_path / "new", "--quiet", "--rollouts", 1)[0] == 0
    (tmp_path / "empty").mkdir()
    assert _main(capsys, "run", STUB, "--out", tmp_path / "empty", "--quiet", "--rollouts", 1)[0] == 0
    # an --images run, interrupted after its first rollout (as a kill leaves it), then resumed: its images kept
    out = tmp_path / "images"
    assert _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 2, "--images")[0] == 0
    lines = (out / "results.jsonl").read_text().splitlines(keepends=True)
    (out / "results.jsonl").write_text(lines[0])
    first = sorted(p.name for p in (out / "images").glob("r000_*.png"))
    assert first and {".lock", "run.json", "summary.md", "ticks.jsonl", "timing.jsonl"} <= set(os.listdir(out))
    code, _, err = _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 2, "--images", "--resume")
    assert code == 0, err
    assert _rows(out) == [0, 1] and sorted(p.name for p in (out / "images").glob("r000_*.png")) == first
    # --overwrite of the finished run: its own images go, the lock file stays
    code, _, err = _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 1, "--overwrite")
    assert code == 0, err
    assert _rows(out) == [0] and not (out / "images").exists() and (out / ".lock").is_file()
    # a folder a run started but that holds no finished rollout (nothing but its run.json and lock) is started
    # again without a flag
    (out / "results.jsonl").unlink()
    assert _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 1)[0] == 0


# ---------------------------------------------------------------- 2. one writer at a time


def _first_writer(out: Path, *flags: str, rollouts: int = 4) -> subprocess.Popen:
    """A stub run in another process, slowed down to about a second a rollout; returns once it has begun
    (its run.json is written)."""
    before = (out / "run.json").read_bytes() if (out / "run.json").is_file() else None
    child = subprocess.Popen([*BEDTASK, "run", str(STUB), "--out", str(out), "--quiet", "--rollouts", str(rollouts),
                              "--tick-period", "0.06", *flags],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out / "run.json").is_file() or (out / "run.json").read_bytes() == before:
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    return child


@pytest.mark.slow  # a second process
def test_a_second_writer_is_refused_naming_the_first_and_its_rows_are_whole_and_once(tmp_path, capsys):
    out = tmp_path / "run"

    def interrupt(row):
        raise KeyboardInterrupt  # Ctrl-C after the first rollout

    task = load(STUB)
    first = run_task(task, resolve(task, Overrides(out=str(out), rollouts=6, tick_period=0.06)), on_rollout=interrupt)
    assert first.interrupted and _rows(out) == [0]
    child = _first_writer(out, "--resume", rollouts=6)
    try:
        for flag in (["--resume"], [], ["--overwrite"]):
            code, _, err = _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 6,
                                 "--tick-period", "0.06", *flag)
            line = _one_line_error(code, err, f"{out} is being written by another process (pid {child.pid})",
                                   "resume")
            assert os.uname().nodename in line
        assert child.poll() is None, "the first writer should still run"
    finally:
        stdout, stderr = child.communicate(timeout=120)
    assert child.returncode == 0, stderr
    assert _rows(out) == list(range(6)) and [r["rollout"] for r in read_run(out)] == list(range(6))


@pytest.mark.slow  # a second process
def test_two_fresh_runs_one_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    child = _first_writer(out, rollouts=3)
    try:
        code, _, err = _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 3)
        _one_line_error(code, err, f"(pid {child.pid})")
    finally:
        child.communicate(timeout=120)
    assert child.returncode == 0 and _rows(out) == [0, 1, 2]


def test_a_run_in_this_process_locks_its_folder_too(tmp_path):
    """reproduce runs its runs in-process: a second run_task on the same folder (here from another thread)
    is refused while the first runs; the lock goes with the run."""
    out = tmp_path / "run"
    task = load(STUB)
    spec = resolve(task, Overrides(out=str(out), rollouts=2, tick_period=0.05))  # a second or so a rollout
    done: dict = {}
    first = threading.Thread(target=lambda: done.setdefault("result", run_task(task, spec)))
    first.start()
    try:
        deadline = time.monotonic() + 30
        while not (out / "run.json").is_file():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        with pytest.raises(ConfigError, match=f"is being written by another process \\(pid {os.getpid()}\\)"):
            run_task(task, spec, existing="resume")
    finally:
        first.join(60)
    assert [r["rollout"] for r in done["result"].records] == [0, 1]
    again = resolve(task, Overrides(out=str(out), rollouts=2))  # at the tree's own tick period: quick
    assert len(run_task(task, again, existing="overwrite").records) == 2  # free again


# ---------------------------------------------------------------- 7. one validation for every reader


def _bad_results(out: Path, how: str) -> None:
    """A finished two-rollout run's results.jsonl spoiled as ``how`` says."""
    res = out / "results.jsonl"
    lines = res.read_text().splitlines(keepends=True)
    if how == "twice":
        res.write_text(lines[0] + lines[1] + lines[1])
    elif how == "seed":
        row = json.loads(lines[1])
        row["seed"] = 7
        res.write_text(lines[0] + json.dumps(row) + "\n")
    elif how == "torn":
        res.write_text(lines[0] + lines[1][:40] + "\n" + lines[1])
    elif how == "past":
        row = json.loads(lines[1])
        row["rollout"], row["seed"] = 2, 2
        res.write_text(lines[0] + lines[1] + json.dumps(row) + "\n")


WHY = {"twice": ("results.jsonl:3:", "rollout 1", "twice"), "seed": ("results.jsonl:2:", "seed 7"),
       "torn": ("results.jsonl:2:", "not a JSON line"), "past": ("results.jsonl:3:", "rollout 2")}


@pytest.mark.parametrize("how", list(WHY))
def test_read_run_resume_and_summary_refuse_the_same_rows(tmp_path, capsys, how):
    out = tmp_path / "run"
    assert _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 2)[0] == 0
    assert [r["rollout"] for r in read_run(out)] == [0, 1]
    _bad_results(out, how)
    with pytest.raises(ConfigError) as exc:
        read_run(out)
    msg = str(exc.value)
    assert msg.startswith(str(out / "results.jsonl") + ":") and "\n" not in msg
    for e in WHY[how]:
        assert e in msg, msg
    before = (out / "results.jsonl").read_bytes()
    code, _, err = _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 2, "--resume")
    assert _one_line_error(code, err, *WHY[how]) == f"error: {msg}"
    code, _, err = _main(capsys, "summary", out)
    assert _one_line_error(code, err, *WHY[how]) == f"error: {msg}"
    assert (out / "results.jsonl").read_bytes() == before


def test_a_torn_last_line_is_still_skipped_with_a_note(tmp_path, capsys):
    out = tmp_path / "run"
    assert _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 2)[0] == 0
    res = out / "results.jsonl"
    res.write_bytes(res.read_bytes() + b'{"rollout": 2, "se')
    notes: list[str] = []
    assert [r["rollout"] for r in read_run(out, warn=notes.append)] == [0, 1]
    assert len(notes) == 1 and "results.jsonl:3: a torn last line" in notes[0]


def _reproduction(tmp_path: Path, capsys, how: str, run_json: bool = True) -> Path:
    """A reproduction folder whose one planned run (2 rollouts of the oracle, seeds 0..1) is spoiled."""
    repro = tmp_path / "repro"
    out = repro / "runs" / "main" / "hsr" / "oracle" / "image"
    assert _main(capsys, "run", STUB, "--out", out, "--quiet", "--rollouts", 2)[0] == 0
    _bad_results(out, how)
    if not run_json:
        (out / "run.json").unlink()
    spec = {"dir": "runs/main/hsr/oracle/image", "robot": "hsr", "strategy": "oracle", "check": "image",
            "blanket": "white", "rollouts": 2, "seed": 0, "model": None}
    (repro / "plan.json").write_text(json.dumps({"command": "bedtask reproduce --out repro", "size": "custom",
                                                 "seed": 0, "runs": {"main/hsr/oracle/image": spec},
                                                 "learning": {}}))
    return repro


@pytest.mark.parametrize("how", ["twice", "seed", "torn"])
def test_the_reproduction_report_refuses_what_resume_refuses(tmp_path, capsys, how):
    from bedtask.reproduce.plan import _finished

    repro = _reproduction(tmp_path, capsys, how)
    run = repro / "runs" / "main" / "hsr" / "oracle" / "image"
    with pytest.raises(ConfigError) as exc:
        read_run(run)
    with pytest.raises(ConfigError, match="^" + re.escape(str(exc.value)) + "$"):
        _finished(run)  # a full `bedtask reproduce` counts the finished rollouts with it
    code, _, err = _main(capsys, "reproduce", "--report-only", "--out", repro, "--report", tmp_path / "r.md")
    assert _one_line_error(code, err, *WHY[how]) == f"error: {exc.value}"
    assert not (tmp_path / "r.md").exists()


def test_a_run_folder_without_run_json_is_checked_against_the_plan(tmp_path, capsys):
    """Folders from before run.json (or fabricated ones): the plan's rollouts and seed stand in for it."""
    from bedtask.reproduce.report import load_run

    repro = _reproduction(tmp_path, capsys, "twice", run_json=False)
    plan = json.loads((repro / "plan.json").read_text())
    with pytest.raises(ConfigError, match=r"results.jsonl:3: .*rollout 1.*twice"):
        load_run(repro, "main/hsr/oracle/image", plan["runs"]["main/hsr/oracle/image"])
    # and read_run alone, with nothing to go by but the rows themselves: still each rollout once
    with pytest.raises(ConfigError, match=r"results.jsonl:3: .*twice"):
        read_run(repro / plan["runs"]["main/hsr/oracle/image"]["dir"])
    assert len(read_results(repro / plan["runs"]["main/hsr/oracle/image"]["dir"])) == 3  # the raw reader
