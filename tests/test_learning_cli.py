"""`bedtask collect / train / evaluate` from the command line: user errors are one line and exit status 2."""

from __future__ import annotations

import pytest

from bedtask.cli import main


@pytest.mark.parametrize("argv, message", [
    (["train", "--data", "{tmp}/nowhere"], "no manifest.csv"),
    (["train", "--data", "{tmp}", "--kinds", "grasp,colour"], "--kinds takes grasp and/or success"),
    (["train", "--data", "{tmp}", "--lrs", "fast"], "--lrs must be comma-separated numbers"),
    (["train", "--data", "{tmp}", "--folds", "1"], "folds must be at least 2"),
    (["train", "--data", "{tmp}", "--grasp-head", "regression", "--members", "3"],
     "--members needs the heatmap grasp head"),
    (["evaluate", "--data", "{tmp}", "--models", "{tmp}/none"], "does not exist"),
    (["collect", "--out", "{tmp}/d", "--robots", "pr2"], "unknown robot 'pr2'"),
    (["collect", "--out", "{tmp}/d", "--per-robot", "0"], "per_robot must be at least 1"),
])
def test_user_errors_are_one_line(argv, message, tmp_path, capsys):
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.slow
def test_collect_prints_its_summary_and_writes_the_label_report(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["collect", "--out", str(out), "--robots", "hsr", "--per-robot", "1", "--pulls", "0", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "1 samples in" in text and "labels: " in text
    assert (out / "labels.json").is_file() and (out / "manifest.csv").is_file()


def test_relabel_prints_what_changed(tmp_path, capsys):
    from learning_data import make_dataset

    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    assert main(["relabel", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "1 labels would change" in out and "labelled 3 -> 4" in out
    assert main(["relabel", str(tmp_path)]) == 0
    assert "the old manifest is" in capsys.readouterr().out
    assert main(["relabel", str(tmp_path / "missing")]) == 2
    assert "no manifest.csv" in capsys.readouterr().err
