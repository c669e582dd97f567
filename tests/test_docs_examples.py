"""Every code example in README.md and docs/*.md runs as written (docs/testing.md has its own test).

* ```python blocks run in a subprocess, from the repository root, with MUJOCO_GL=egl;
* in ```bash / ```sh blocks, every ``bedtask ...`` / ``.venv/bin/bedtask ...`` command is parsed by the
  real CLI parser; the quick ones (validate, show, nodes, test, --help) are also run; a
  ``python -m MODULE`` must name a module that exists, and ``python FILE`` a file that exists.
"""
from __future__ import annotations

import glob
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from bedtask.cli import _parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").glob("*.md") if p.name != "testing.md")]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
QUICK = {"validate", "show", "nodes", "test"}
#: python blocks that build a simulated robot take about 15 s or more on 2 cores
SLOW_PYTHON = ("bedtask_drivers.sim", "SimHSR", "SimFetch")


def _blocks(lang: set[str]):
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            if m.group(1) in lang:
                line = text.count("\n", 0, m.start()) + 1
                yield f"{page.relative_to(ROOT)}:{line}", m.group(2)


def _commands(block: str):
    """Shell command lines of a block: continuations joined, comments dropped, split at && ; |."""
    for raw in block.replace("\\\n", " ").splitlines():
        try:
            words = shlex.split(raw, comments=True)
        except ValueError:
            continue
        cmd: list[str] = []
        for w in [*words, "&&"]:
            if w in ("&&", ";", "|", "||"):
                if cmd:
                    yield cmd
                cmd = []
            else:
                cmd.append(w)


def _cases():
    python, cli, files = [], [], []
    for where, block in _blocks({"python"}):
        slow = any(s in block for s in SLOW_PYTHON)
        python.append(pytest.param(block, id=where, marks=[pytest.mark.slow] if slow else []))
    for where, block in _blocks({"bash", "sh", "shell"}):
        for cmd in _commands(block):
            exe, args = Path(cmd[0]).name, cmd[1:]
            if exe == "bedtask":
                cli.append(pytest.param(args, id=f"{where}: bedtask {' '.join(args)}"[:150]))
            elif exe.startswith("python") and args[:1] == ["-m"]:
                files.append(pytest.param(("module", args[1]), id=f"{where}: -m {args[1]}"))
            elif exe.startswith("python") and args and args[0].endswith(".py"):
                files.append(pytest.param(("file", args[0]), id=f"{where}: {args[0]}"))
            elif exe == "bash" and args and args[0].endswith(".sh"):
                files.append(pytest.param(("file", args[0]), id=f"{where}: {args[0]}"))
    return python, cli, files


PYTHON, CLI, FILES = _cases()


def _env():
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(ROOT))
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def test_the_pages_have_examples():
    assert len(PYTHON) >= 4 and len(CLI) >= 20, (len(PYTHON), len(CLI))


@pytest.mark.slow
@pytest.mark.parametrize("code", PYTHON)
def test_python_example_runs(code, tmp_path):
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=_env(), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]


def _expand(args: list[str]) -> list[str]:
    out = []
    for a in args:
        hits = sorted(glob.glob(str(ROOT / a))) if any(c in a for c in "*?[") else []
        out += [os.path.relpath(h, ROOT) for h in hits] or [a]
    return out


@pytest.mark.parametrize("args", CLI)
def test_bedtask_command_parses(args):
    try:
        ns = _parser().parse_args(_expand(args))
    except SystemExit as exc:  # --help exits 0; anything else is a parse error
        assert exc.code == 0, f"bedtask {' '.join(args)}: not accepted by the CLI"
        return
    assert ns.command is not None


QUICK_CLI = [p for p in CLI if p.values[0] and (p.values[0][0] in QUICK or "--help" in p.values[0])]


@pytest.mark.slow
@pytest.mark.parametrize("args", QUICK_CLI)
def test_quick_bedtask_command_runs(args, tmp_path):
    exe = ROOT / ".venv" / "bin" / "bedtask"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "bedtask.cli"]
    r = subprocess.run([*cmd, *_expand(args)], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]


@pytest.mark.parametrize("what", FILES)
def test_named_script_or_module_exists(what):
    kind, name = what
    if kind == "module":
        import importlib.util
        assert importlib.util.find_spec(name) is not None, f"python -m {name}: no such module"
    else:
        if name.startswith("experiments/") and not (ROOT / "experiments").is_dir():
            pytest.skip("experiments/ is not in this checkout yet")
        assert (ROOT / name).is_file(), f"{name}: no such file"
