"""The core runs without the extras: a stub run of the paper's tree where MuJoCo and torch are not installed.

A virtual environment is made in a temporary folder with only the core's
distributions (numpy, opencv-python-headless, pyyaml, py_trees and what they
need, found from their metadata) linked into its site-packages, and the bedtask
checkout on its path; torch, MuJoCo and matplotlib are really absent there.  The
core commands must work; a simulated driver or the learned strategy must fail
with one line that names the missing package and the extra that installs it.
"""

from __future__ import annotations

import ast
import glob
import importlib.metadata
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: The core's dependencies (pyproject.toml [project] dependencies), as distribution names.
CORE = ["numpy", "opencv-python-headless", "pyyaml", "py_trees", "tqdm"]
EXTRA_ONLY = {"torch", "mujoco", "matplotlib"}


def _closure(names: list[str]) -> list[importlib.metadata.Distribution]:
    """The installed distributions ``names`` and, recursively, those they require (markers evaluated)."""
    from packaging.requirements import Requirement

    seen: dict[str, importlib.metadata.Distribution] = {}
    todo = list(names)
    while todo:
        name = todo.pop()
        key = re.sub(r"[-_.]+", "-", name).lower()
        if key in seen:
            continue
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            if name == "tqdm":  # an optional member of the core list while it is being adopted
                continue
            raise
        seen[key] = dist
        for spec in dist.requires or []:
            req = Requirement(spec)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return list(seen.values())


def _top_levels(dist: importlib.metadata.Distribution) -> set[Path]:
    """The top-level files and folders a distribution installed into site-packages (its dist-info included)."""
    site = Path(dist.locate_file(""))
    return {site / f.parts[0] for f in dist.files or [] if f.parts[0] != ".."}


@pytest.fixture(scope="module")
def core_python(tmp_path_factory) -> Path:
    """The python of a venv with the core's packages and bedtask, and nothing else."""
    venv = tmp_path_factory.mktemp("core-venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    dists = _closure(CORE)
    assert not EXTRA_ONLY & {d.metadata["Name"].lower() for d in dists}
    for dist in dists:
        for src in _top_levels(dist):
            if src.exists() and not (site / src.name).exists():
                (site / src.name).symlink_to(src)
    # bedtask from the checkout, and its metadata so that its entry points (the drivers) are found
    (site / "bedtask-checkout.pth").write_text(str(ROOT) + "\n")
    (site / "bedtask_drivers").symlink_to(ROOT / "drivers")  # the checkout's drivers/, by its installed name
    bedtask = importlib.metadata.distribution("bedtask")
    (site / Path(bedtask._path).name).symlink_to(bedtask._path)  # noqa: SLF001 - the dist-info folder
    return py


def _run(py: Path, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    return subprocess.run([str(py), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def _bedtask(py: Path, *args: str) -> subprocess.CompletedProcess:
    return _run(py, "-m", "bedtask.cli", *args)


@pytest.mark.slow
def test_extras_are_really_absent(core_python):
    for module in sorted(EXTRA_ONLY):
        r = _run(core_python, "-c", f"import {module}")
        assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr, (module, r.stderr)
    r = _run(core_python, "-c", "import bedtask, bedtask_drivers.stub, numpy, cv2, yaml, py_trees; "
             "print(bedtask.__version__)")
    assert r.returncode == 0, r.stderr
    r = _run(core_python, "-c", "import sys, bedtask.cli; print(sorted(m for m in sys.modules if m in "
                                f"{sorted(EXTRA_ONLY)!r}))")
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr


@pytest.mark.slow
def test_core_commands_run_on_the_stub_without_extras(core_python, tmp_path):
    r = _bedtask(core_python, "validate", "trees/bed_making.yaml")
    assert r.returncode == 0 and "ok" in r.stdout, r.stdout + r.stderr
    out = tmp_path / "run"
    r = _bedtask(core_python, "run", "trees/bed_making.yaml", "--driver", "stub", "--rollouts", "2", "--quiet",
                 "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    rows = [line for line in (out / "results.jsonl").read_text().splitlines() if line.strip()]
    assert len(rows) >= 2
    r = _bedtask(core_python, "show", "trees/bed_making.yaml")
    assert r.returncode == 0 and "GraspPull" in r.stdout, r.stdout + r.stderr
    r = _bedtask(core_python, "nodes")
    assert r.returncode == 0 and "stub" in r.stdout and "sim-hsr" in r.stdout, r.stdout + r.stderr
    scenarios = sorted(glob.glob(str(ROOT / "trees" / "scenarios" / "*.yaml")))
    assert scenarios
    r = _bedtask(core_python, "test", "trees/bed_making.yaml", "--scenario", *scenarios)
    assert r.returncode == 0, r.stdout + r.stderr


def _one_clear_line(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode != 0
    err = r.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


@pytest.mark.slow
def test_sim_driver_and_learned_strategy_name_their_extra(core_python, tmp_path):
    r = _bedtask(core_python, "run", "trees/bed_making.yaml", "--driver", "sim-hsr", "--rollouts", "1", "--quiet",
                 "--out", str(tmp_path / "sim"))
    _one_clear_line(r, "mujoco", "pip install 'bedtask[sim]'")
    r = _bedtask(core_python, "run", "trees/bed_making.yaml", "--driver", "stub", "--strategy", "learned",
                 "--rollouts", "1", "--quiet", "--out", str(tmp_path / "learned"))
    _one_clear_line(r, "torch", "pip install 'bedtask[learning]'")


def test_bedtask_never_imports_drivers():
    """The core names no driver module: drivers are found through the ``bedtask.drivers`` entry points."""
    offenders = []
    for path in sorted((ROOT / "bedtask").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            if any(n == "drivers" or n.startswith("drivers.") for n in names):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders


def test_drivers_come_from_the_entry_point_group():
    eps = {ep.name: ep.value for ep in importlib.metadata.entry_points(group="bedtask.drivers")}
    assert {"sim-hsr", "sim-fetch", "stub"} <= set(eps)
    assert eps["stub"] == "bedtask_drivers.stub:StubDriver"
