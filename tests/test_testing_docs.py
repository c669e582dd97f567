"""docs/reference/testing.md's examples run as written: its Python blocks as a user's test files in a folder of
their own (outside the project), its scenario and its `bedtask test` command."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from bedtask.cli import main
from bedtask.testing import run_scenario

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "reference" / "testing.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


@pytest.mark.slow
def test_the_python_examples_pass_as_a_users_test_files(tmp_path):
    blocks = _blocks("python")
    assert len(blocks) >= 4
    for i, code in enumerate(blocks):
        (tmp_path / f"test_doc_example_{i}.py").write_text(code)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-c",
                           str(tmp_path / "pytest.ini"), "--rootdir", str(tmp_path), str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    tests = sum(len(re.findall(r"^def test_", code, flags=re.M)) for code in blocks)
    assert proc.returncode == 0 and f"{tests} passed" in proc.stdout, proc.stdout + proc.stderr


def test_the_scenario_example_passes(tmp_path):
    (scenario,) = [b for b in _blocks("yaml") if b.startswith("# slip_then_land.yaml")]
    f = tmp_path / "slip_then_land.yaml"
    f.write_text(scenario)
    result = run_scenario(f, tree=ROOT / "trees" / "bed_making.yaml")
    assert result.passed, result.message


def test_the_bedtask_test_command_passes(monkeypatch, capsys):
    (command,) = [line for b in _blocks("bash") for line in b.splitlines() if line.startswith("bedtask test")]
    monkeypatch.chdir(ROOT)
    args = shlex.split(command)[1:]
    files = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "trees" / "scenarios").glob("*.yaml"))]
    args = [a for a in args if "*" not in a] + files  # the shell's glob
    assert main(args) == 0
    assert f"{len(files)} passed, 0 failed" in capsys.readouterr().out
