"""``bedtask reproduce``'s command line: every mistake in its options is one line before the first stage
(never a traceback after hours of stages), and ``plan.json`` records the command whose stages ran.

No test here runs a real stage: the stages are replaced by stand-ins that record what would run."""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import sys
from pathlib import Path

import pytest

from bedtask.cli import main
from bedtask.reproduce import plan as plan_mod
from bedtask.reproduce.plan import EXPERIMENTS

ROOT = Path(__file__).resolve().parents[1]


def reproduce(monkeypatch, *argv: str) -> int:
    """``bedtask reproduce ARGV`` in this process, with the command line it would have (plan.json records it)."""
    monkeypatch.setattr(sys, "argv", ["bedtask", "reproduce", *argv])
    return main(["reproduce", *argv])


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def no_stages(monkeypatch):
    """The stages replaced by a stand-in: the keys of the runs and the learning stages that would have run."""
    ran: list[str] = []
    monkeypatch.setattr(plan_mod.Reproduction, "_run", lambda self, r: ran.append(r.key))
    monkeypatch.setattr(plan_mod.Reproduction, "_learning", lambda self: ran.append("learning"))
    return ran


@pytest.fixture
def made(tmp_path, monkeypatch, no_stages):
    """A reproduction OUT made by `bedtask reproduce --quick --experiments main` (stages stood in for)."""
    out = tmp_path / "out"
    argv = ["--quick", "--experiments", "main", "--workers", "1", "--quiet", "--out", str(out),
            "--report", str(tmp_path / "docs" / "reproduction.md")]
    assert reproduce(monkeypatch, *argv) == 0
    no_stages.clear()
    return out


def refuse_writes(monkeypatch, root: Path, code: int) -> None:
    """Make every file or folder creation below ``root`` fail with ``code`` (ENOSPC: a full file system, EROFS:
    a read-only one), as the kernel would, for this process (tests run as root, where chmod blocks nothing)."""
    root = os.path.abspath(root)
    err = OSError(code, os.strerror(code))

    def below(path) -> bool:
        try:
            p = os.path.abspath(os.fsdecode(path))
        except TypeError:  # a file descriptor
            return False
        return p == root or p.startswith(root + os.sep)

    real_open, real_io_open, real_mkdir = os.open, io.open, os.mkdir

    def os_open(path, flags, *a, **k):
        if below(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(err.errno, err.strerror, os.fsdecode(path))
        return real_open(path, flags, *a, **k)

    def open_(file, mode="r", *a, **k):
        if below(file) and any(c in mode for c in "wax+"):
            raise OSError(err.errno, err.strerror, os.fsdecode(file))
        return real_io_open(file, mode, *a, **k)

    def mkdir(path, *a, **k):
        if below(path):
            raise OSError(err.errno, err.strerror, os.fsdecode(path))
        return real_mkdir(path, *a, **k)

    monkeypatch.setattr(os, "open", os_open)
    monkeypatch.setattr(io, "open", open_)
    monkeypatch.setattr(builtins, "open", open_)
    monkeypatch.setattr(os, "mkdir", mkdir)


# ----------------------------------------------------------------------------- the report and the outputs


def test_a_report_whose_folder_cannot_be_made_is_one_line(made, tmp_path, monkeypatch, capsys):
    (tmp_path / "afile").write_text("x")
    assert reproduce(monkeypatch, "--report-only", "--out", str(made),
                     "--report", str(tmp_path / "afile" / "sub" / "r.md")) == 2
    line = one_error_line(capsys)
    assert "--report" in line and "afile" in line


def test_a_report_naming_a_folder_is_one_line(made, tmp_path, monkeypatch, capsys):
    (tmp_path / "docs").mkdir(exist_ok=True)
    assert reproduce(monkeypatch, "--report-only", "--out", str(made), "--report", str(tmp_path / "docs")) == 2
    line = one_error_line(capsys)
    assert "--report" in line and "folder" in line
    assert reproduce(monkeypatch, "--report-only", "--out", str(made),
                     "--report", str(tmp_path / "new") + "/") == 2
    assert "folder" in one_error_line(capsys)
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_a_report_on_a_full_or_read_only_file_system_is_one_line(made, tmp_path, monkeypatch, capsys, code):
    doc = tmp_path / "ro" / "reproduction.md"
    doc.parent.mkdir()
    doc.write_text("the previous report\n")
    refuse_writes(monkeypatch, doc.parent, code)
    assert reproduce(monkeypatch, "--report-only", "--out", str(made), "--report", str(doc)) == 2
    line = one_error_line(capsys)
    assert "--report" in line and os.strerror(code) in line
    assert doc.read_text() == "the previous report\n"


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_an_unwritable_report_is_refused_before_the_first_stage(tmp_path, monkeypatch, capsys, no_stages, code):
    (tmp_path / "ro").mkdir()  # the file system's mount point
    refuse_writes(monkeypatch, tmp_path / "ro", code)
    assert reproduce(monkeypatch, "--quick", "--experiments", "main", "--workers", "1", "--quiet",
                     "--out", str(tmp_path / "out"), "--report", str(tmp_path / "ro" / "r.md")) == 2
    assert "--report" in one_error_line(capsys)
    assert no_stages == [] and not (tmp_path / "out").exists()


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_an_unwritable_out_is_refused_before_the_first_stage(tmp_path, monkeypatch, capsys, no_stages, code):
    (tmp_path / "ro").mkdir()  # the file system's mount point
    refuse_writes(monkeypatch, tmp_path / "ro", code)
    assert reproduce(monkeypatch, "--quick", "--experiments", "main", "--workers", "1", "--quiet",
                     "--out", str(tmp_path / "ro" / "out"), "--report", str(tmp_path / "docs" / "r.md")) == 2
    line = one_error_line(capsys)
    assert "--out" in line and os.strerror(code) in line
    assert no_stages == []


def test_an_out_below_a_file_is_refused_before_the_first_stage(tmp_path, monkeypatch, capsys, no_stages):
    (tmp_path / "afile").write_text("x")
    assert reproduce(monkeypatch, "--quick", "--experiments", "main", "--workers", "1", "--quiet",
                     "--out", str(tmp_path / "afile" / "out"), "--report", str(tmp_path / "r.md")) == 2
    assert "--out" in one_error_line(capsys)
    assert no_stages == []


def test_a_report_that_fails_after_the_stages_says_where_they_are(tmp_path, monkeypatch, capsys):
    """The disk fills up while the stages run: one line naming OUT and --report-only, the old report whole."""
    doc = tmp_path / "docs" / "reproduction.md"
    doc.parent.mkdir()
    doc.write_text("the previous report\n")
    ran: list[str] = []

    def stage(self, r) -> None:
        if not ran:
            refuse_writes(monkeypatch, doc.parent, errno.ENOSPC)
        ran.append(r.key)

    monkeypatch.setattr(plan_mod.Reproduction, "_run", stage)
    out = tmp_path / "out"
    code = reproduce(monkeypatch, "--quick", "--experiments", "main", "--workers", "1", "--quiet",
                     "--out", str(out), "--report", str(doc))
    assert code == 1 and ran
    line = one_error_line(capsys)
    assert str(out) in line and "--report-only" in line and os.strerror(errno.ENOSPC) in line
    assert doc.read_text() == "the previous report\n"
    assert (out / "plan.json").is_file()


# ----------------------------------------------------------------------------- the other options


@pytest.mark.parametrize("option", ["--train-args", "--evaluate-args"])
def test_unbalanced_quotes_in_the_commands_options_are_one_line(tmp_path, monkeypatch, capsys, no_stages, option):
    assert reproduce(monkeypatch, "--quick", "--workers", "1", "--quiet", "--out", str(tmp_path / "out"),
                     "--report", str(tmp_path / "r.md"), option, '"--steps 3') == 2
    assert option in one_error_line(capsys)
    assert no_stages == [] and not (tmp_path / "out").exists()


@pytest.mark.parametrize(("option", "value"), [("--train-args", "--no-such-option 3"),
                                               ("--evaluate-args", "--size-steps many")])
def test_the_commands_options_are_checked_before_the_first_stage(tmp_path, monkeypatch, capsys, no_stages,
                                                                 option, value):
    assert reproduce(monkeypatch, "--quick", "--workers", "1", "--quiet", "--out", str(tmp_path / "out"),
                     "--report", str(tmp_path / "r.md"), option, value) == 2
    line = one_error_line(capsys)
    assert option in line and any(word in line for word in value.split()), line
    assert no_stages == []


@pytest.mark.parametrize(("text", "problem"), [("", "empty"), (",", "empty"), ("main,,rgb", "empty"),
                                               ("main,main", "twice"), ("main,mian", "mian")])
def test_a_wrong_experiments_list_is_one_line_naming_the_valid_ones(tmp_path, monkeypatch, capsys, no_stages,
                                                                    text, problem):
    assert reproduce(monkeypatch, "--quick", "--workers", "1", "--quiet", "--out", str(tmp_path / "out"),
                     "--report", str(tmp_path / "r.md"), "--experiments", text) == 2
    line = one_error_line(capsys)
    assert problem in line and all(e in line for e in EXPERIMENTS), line
    assert no_stages == [] and not (tmp_path / "out").exists()


def test_the_experiments_run_in_their_order(tmp_path, monkeypatch, no_stages):
    (tmp_path / "out" / "rgb-train").mkdir(parents=True)
    (tmp_path / "out" / "rgb-train" / "grasp.pt").write_bytes(b"")  # what the learning stage would train
    assert reproduce(monkeypatch, "--quick", "--workers", "1", "--quiet", "--out", str(tmp_path / "out"),
                     "--report", str(tmp_path / "r.md"), "--experiments", "rgb,learning") == 0
    assert no_stages[0] == "learning" and no_stages[1].startswith("rgb/")


# ----------------------------------------------------------------------------- plan.json's command


def _plan(out: Path) -> dict:
    return json.loads((out / "plan.json").read_text())


def test_plan_json_records_the_command_whose_stages_ran(made, tmp_path, monkeypatch, capsys, no_stages):
    first = _plan(made)
    assert first["command"].startswith("bedtask reproduce --quick --experiments main ")
    before = (made / "plan.json").read_text()
    doc = tmp_path / "docs" / "reproduction.md"
    # invocations that fail their checks leave plan.json as it was
    for argv in (["--experiments", "rgb"],  # no RGB network: the learning experiment must come first
                 ["--experiments", "main", "--report", str(tmp_path / "docs")],
                 ["--experiments", "main", "--train-args", "'"]):
        assert reproduce(monkeypatch, "--quick", "--workers", "1", "--quiet", "--out", str(made),
                         "--report", str(doc), *argv) == 2, argv
        one_error_line(capsys)
        assert (made / "plan.json").read_text() == before, argv
    assert no_stages == []
    assert f"Command: `{first['command']}`" in doc.read_text()
    # one that passes its checks and runs its stages is recorded
    argv = ["--quick", "--experiments", "main", "--workers", "1", "--out", str(made), "--report", str(doc)]
    assert reproduce(monkeypatch, *argv) == 0
    assert no_stages and _plan(made)["command"] == "bedtask reproduce " + " ".join(argv)


# ----------------------------------------------------------------------------- another size


def test_another_rollouts_is_refused_before_the_first_stage_with_options_that_exist(tmp_path, monkeypatch,
                                                                                   capsys):
    out = tmp_path / "out"
    run = out / "runs" / "main" / "hsr" / "oracle" / "net"  # the first run of the main experiment, 2 rollouts
    assert main(["run", str(ROOT / "trees" / "bed_making_learned.yaml"), "--driver", "stub", "--strategy", "oracle",
                 "--rollouts", "2", "--out", str(run), "--quiet"]) == 0
    config = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**config, "driver": "sim-hsr", "blanket": "white"}))
    capsys.readouterr()
    rows = (run / "results.jsonl").read_bytes()
    code = reproduce(monkeypatch, "--experiments", "main", "--rollouts", "3", "--workers", "1", "--quiet",
                     "--out", str(out), "--report", str(tmp_path / "r.md"))
    assert code == 2
    line = one_error_line(capsys)
    assert "--rollouts" in line and "2" in line and "--out" in line
    assert "--resume" not in line and "--overwrite" not in line
    assert (run / "results.jsonl").read_bytes() == rows and not (out / "plan.json").exists()


@pytest.mark.parametrize("argv", [["--frames", "20"], ["--train-args", "--steps 31"],
                                  ["--evaluate-args", "--size-steps 9"], ["--unseen-frames", "8"]])
def test_other_learning_sizes_are_refused_where_its_outputs_were_made(tmp_path, monkeypatch, capsys, no_stages,
                                                                       argv):
    """The learning experiment's finished outputs are kept, never made again: other frames (of the dataset or
    of the test set from unseen seeds) or train/evaluate options for them are refused (the report would cite
    sizes they were not made with)."""
    out = tmp_path / "out"
    base = ["--quick", "--experiments", "learning", "--workers", "1", "--quiet", "--out", str(out),
            "--report", str(tmp_path / "r.md")]
    assert reproduce(monkeypatch, *base) == 0
    assert reproduce(monkeypatch, *base) == 0  # the same sizes again: resumed
    (out / "evaluate").mkdir(parents=True)
    (out / "evaluate" / "evaluation.json").write_text("{}")
    before = (out / "plan.json").read_text()
    capsys.readouterr()
    no_stages.clear()
    assert reproduce(monkeypatch, *base, *argv) == 2
    line = one_error_line(capsys)
    assert "evaluation.json" in line and argv[0] in line and "--out" in line, line
    assert no_stages == [] and (out / "plan.json").read_text() == before
    assert reproduce(monkeypatch, *base) == 0 and no_stages == ["learning"]  # its own sizes still resume
