"""Plug-ins: strategies, checkers and node types from other packages (entry points, or ``package.module:Name``).

The fast tests put a module (and, for entry points, a distribution's ``.dist-info``) on the path of this process
or of a ``bedtask`` subprocess; the slow one installs ``examples/bedtask-example-plugin`` with pip into a fresh
virtual environment next to bedtask and runs it from a task file and the command line.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import textwrap
import venv
from pathlib import Path

import pytest

from bedtask.checkers import CHECKERS
from bedtask.errors import ConfigError
from bedtask.pickpoints import STRATEGIES
from bedtask.trees import NODE_TYPES, TreeError, load

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "bedtask-example-plugin"

PLUGIN = '''
from py_trees.common import Status

from bedtask.behaviours import BedBehaviour
from bedtask.checkers import TruthChecker
from bedtask.nodespec import Param, at_least
from bedtask.pickpoints.random import RandomStrategy


class Pick(RandomStrategy):
    name = "plug-pick"


class Check(TruthChecker):
    name = "plug-check"


class Wait(BedBehaviour):
    """Wait some ticks."""

    PARAMS = {"ticks": Param("int", 1, "ticks to wait", check=at_least(0))}

    def __init__(self, name="Wait", ticks=1, keys=None):
        super().__init__(name, keys)
        self.ticks = ticks

    def update(self):
        return Status.SUCCESS


class NotAStrategy:
    pass


class BadParams(RandomStrategy):
    PARAMS = {"speed": 3}


PARAMS = "not a class"


class UnknownParam(RandomStrategy):
    PARAMS = {"speed": Param("float", 1.0)}
'''


@pytest.fixture(scope="module")
def plugmod(tmp_path_factory):
    """A module ``bedtask_plugmod`` on the path, with a strategy, a checker, a node and broken ones."""
    folder = tmp_path_factory.mktemp("plug")
    (folder / "bedtask_plugmod.py").write_text(PLUGIN)
    sys.path.insert(0, str(folder))
    yield folder
    sys.path.remove(str(folder))
    sys.modules.pop("bedtask_plugmod", None)


def _tree(strategy="bedtask_plugmod:Pick", checker="bedtask_plugmod:Check", node="bedtask_plugmod:Wait",
          extra="") -> str:
    return textwrap.dedent("""\
        version: 1
        run:
          driver: stub
          strategy: "{strategy}"
        tree:
          type: Sequence
          children:
            - type: MoveToSide
              side: bottom
            - type: Perceive
            - type: SelectPickPoint
            - type: "{node}"{extra}
            - type: CheckCoverage
              checker: "{checker}"
        """).format(strategy=strategy, checker=checker, node=node, extra=extra)


def test_module_name_is_taken_wherever_a_registered_name_is(plugmod):
    task = load("t.yaml", text=_tree())
    assert task.run.strategy == "bedtask_plugmod:Pick"
    types = [n.type.name for n in task.tree.walk()]
    assert "bedtask_plugmod:Wait" in types
    import bedtask_plugmod

    assert STRATEGIES.get("bedtask_plugmod:Pick") is bedtask_plugmod.Pick
    assert CHECKERS.get("bedtask_plugmod:Check") is bedtask_plugmod.Check
    assert NODE_TYPES.get("bedtask_plugmod:Wait").constructor is bedtask_plugmod.Wait
    assert "bedtask_plugmod:Pick" not in STRATEGIES.names()  # found by its path, not listed as registered


@pytest.mark.parametrize("field, value, line, message", [
    ("strategy", "bedtask_plugmod:Nope", 4, "module 'bedtask_plugmod' has no attribute 'Nope'"),
    ("strategy", "bedtask_no_such_plugin:Pick", 4, "needs bedtask_no_such_plugin, which is not installed"),
    ("strategy", "bedtask_plugmod:NotAStrategy", 4, "NotAStrategy is a class, not a PickPointStrategy subclass"),
    ("strategy", "bedtask_plugmod:BadParams", 4, "declares PARAMS['speed'] as int, not a bedtask.nodespec.Param"),
    ("strategy", "bedtask_plugmod:UnknownParam", 4, "declares PARAMS 'speed' that its constructor does not take"),
    ("checker", "bedtask_plugmod:Pick", 14, "Pick is a class, not a CoverageChecker subclass"),
    ("checker", "bedtask_plugmod:PARAMS", 14, "PARAMS is a str, not a CoverageChecker subclass"),
    ("node", "bedtask_plugmod:Check", 12, "Check is a class, not a NodeType or a bedtask.behaviours.BedBehaviour"),
    ("node", "bedtask_plugmod", 12, "unknown node type 'bedtask_plugmod'"),
])
def test_a_bad_module_name_is_one_line_at_its_line(plugmod, field, value, line, message):
    with pytest.raises(TreeError) as info:
        load("t.yaml", text=_tree(**{field: value}))
    assert f"t.yaml:{line}:" in str(info.value) and message in str(info.value)
    assert "\n" not in str(info.value)


def test_a_plugins_parameters_are_checked_at_their_line(plugmod):
    with pytest.raises(TreeError, match=r"t.yaml:13: bedtask_plugmod:Wait: parameter 'ticks' must be >= 0"):
        load("t.yaml", text=_tree(extra="\n      ticks: -1"))
    text = _tree().replace('checker: "bedtask_plugmod:Check"',
                           'checker: "bedtask_plugmod:Check"\n      params: {margin: 1}')
    with pytest.raises(TreeError, match=r"t.yaml:15: coverage checker 'bedtask_plugmod:Check' has no parameter "
                                        r"'margin' \(accepted: threshold\)"):
        load("t.yaml", text=text)
    text = _tree().replace("  strategy:",
                           "  strategies:\n    bedtask_plugmod:Pick: {min_pixels: many}\n  strategy:")
    with pytest.raises(TreeError, match=r"t.yaml:5: strategy 'bedtask_plugmod:Pick': parameter 'min_pixels' must "
                                        r"be an integer"):
        load("t.yaml", text=text)


def _fake_distribution(folder: Path, name: str, groups: dict[str, dict[str, str]]) -> None:
    """A distribution's metadata as pip leaves it: ``NAME-0.1.dist-info`` with ``entry_points.txt``."""
    info = folder / f"{name.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in entries.items()) for group, entries in groups.items()))


def _bedtask(args: list[str], pythonpath: list[Path], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(map(str, [*pythonpath, ROOT]))}
    return subprocess.run([sys.executable, "-m", "bedtask.cli", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=120)


def test_entry_points_are_listed_with_their_distribution_and_a_broken_one_is_one_line(plugmod, tmp_path):
    _fake_distribution(tmp_path, "good-plugin", {
        "bedtask.strategies": {"plug-pick": "bedtask_plugmod:Pick", "oracle": "bedtask_plugmod:Pick"},
        "bedtask.checkers": {"plug-check": "bedtask_plugmod:Check"},
        "bedtask.nodes": {"Wait": "bedtask_plugmod:Wait"}})
    _fake_distribution(tmp_path, "broken-plugin", {"bedtask.nodes": {"Broken": "bedtask_plugmod:NotAStrategy"},
                                                   "bedtask.strategies": {"gone": "bedtask_gone_module:X"}})
    path = [plugmod, tmp_path]
    r = _bedtask(["nodes"], path, tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "  strategy   plug-pick          good-plugin 0.1" in lines
    assert "  checker    plug-check         good-plugin 0.1" in lines
    assert "  node type  Wait               good-plugin 0.1" in lines
    broken = [ln for ln in lines if ln.startswith("  broken:")]
    assert broken == [
        "  broken: pick-point strategy 'gone' (plug-in from broken-plugin 0.1) needs bedtask_gone_module, which is "
        "not installed: No module named 'bedtask_gone_module'",
        "  broken: pick-point strategy 'oracle' (plug-in from good-plugin 0.1): the name is bedtask's own; not used",
        "  broken: node type 'Broken' (plug-in from broken-plugin 0.1): NotAStrategy is a class, not a NodeType or "
        "a bedtask.behaviours.BedBehaviour subclass",
    ]
    assert any(ln.startswith("  Wait ") for ln in lines) and not any(ln.startswith("  Broken ") for ln in lines)
    assert "pick-point strategies: analytic, harris, human, learned, lookahead, oracle, plug-pick, random" in lines
    # the built-ins and the good plug-ins work; the broken one by name is one line
    (tmp_path / "t.yaml").write_text(_tree(strategy="oracle", checker="plug-check", node="Wait"))
    r = _bedtask(["run", "t.yaml", "--strategy", "plug-pick", "--quiet", "--out", "out"], path, tmp_path)
    assert r.returncode == 0, r.stderr
    assert '"strategy": "plug-pick"' in (tmp_path / "out" / "results.jsonl").read_text()
    (tmp_path / "b.yaml").write_text(_tree(strategy="oracle", checker="plug-check", node="Broken"))
    r = _bedtask(["validate", "b.yaml"], path, tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("error: b.yaml:12: node type 'Broken' (plug-in from broken-plugin 0.1): ")
    r = _bedtask(["run", "t.yaml", "--strategy", "gone", "--quiet", "--out", "out2"], path, tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "'gone' (plug-in from broken-plugin 0.1)" in r.stderr


def test_a_registry_reads_its_group_only_when_consulted_and_code_names_win(plugmod, tmp_path, monkeypatch):
    from bedtask.registry import Registry

    _fake_distribution(tmp_path, "good-plugin", {"bedtask.strategies": {"a": "bedtask_plugmod:Pick",
                                                                        "b": "bedtask_plugmod:Pick"}})
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry("pick-point strategy", group="bedtask.strategies")
    reg.register("a", "bedtask.pickpoints.random:RandomStrategy")  # registered before the group is read: it wins
    import bedtask_plugmod

    from bedtask.pickpoints.random import RandomStrategy

    assert reg.names() == ["a", "b"]
    assert reg.get("a") is RandomStrategy and reg.get("b") is bedtask_plugmod.Pick
    rows = reg.plugins()
    assert rows[0][0] == "a" and "the name is bedtask's own" in rows[0][2] and rows[1] == ("b", "good-plugin 0.1",
                                                                                           None)
    with pytest.raises(ConfigError, match="unknown pick-point strategy 'c'"):
        reg.get("c")


# --------------------------------------------------------------------------- the example package, pip-installed


def _venv_next_to_bedtask(folder: Path) -> Path:
    """A fresh virtual environment that sees this interpreter's packages and this checkout (a .pth file)."""
    venv.create(folder, with_pip=False)
    py = folder / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    parent = sysconfig.get_paths()["purelib"]
    Path(site, "_bedtask_parent.pth").write_text(f"import site; site.addsitedir({parent!r})\n{ROOT}\n")
    return py


def _pip_install(py: Path, package: Path) -> None:
    r = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                        "--no-index", str(package)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_the_example_plugin_installed_with_pip_runs_from_a_task_file_and_the_cli(tmp_path):
    py = _venv_next_to_bedtask(tmp_path / "venv")
    _pip_install(py, EXAMPLE)
    broken = tmp_path / "broken"
    (broken / "bedtask_broken_plugin").mkdir(parents=True)
    (broken / "bedtask_broken_plugin" / "__init__.py").write_text("raise RuntimeError('half-written plug-in')\n")
    (broken / "pyproject.toml").write_text(textwrap.dedent("""\
        [build-system]
        requires = ["setuptools"]
        build-backend = "setuptools.build_meta"
        [project]
        name = "bedtask-broken-plugin"
        version = "0.2"
        [project.entry-points."bedtask.checkers"]
        half = "bedtask_broken_plugin:Half"
        """))
    _pip_install(py, broken)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}

    def cli(*args):
        return subprocess.run([str(py), "-m", "bedtask.cli", *args], capture_output=True, text=True, env=env,
                              cwd=tmp_path, timeout=300)

    r = cli("nodes")
    assert r.returncode == 0, r.stderr
    for line in ("  strategy   nearest-corner     bedtask-example-plugin 0.1.0",
                 "  checker    blanket-depth      bedtask-example-plugin 0.1.0",
                 "  node type  Settle             bedtask-example-plugin 0.1.0",
                 "  broken: coverage checker 'half' (plug-in from bedtask-broken-plugin 0.2): importing "
                 "bedtask_broken_plugin failed: RuntimeError: half-written plug-in"):
        assert line in r.stdout.splitlines()
    # by entry-point name, from the task file
    r = cli("run", str(EXAMPLE / "tree.yaml"), "--quiet", "--out", "by-name")
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "by-name" / "results.jsonl").read_text()
    assert '"strategy": "nearest-corner"' in rows and '"checker": "blanket-depth"' in rows
    # as module:Name, from a task file (node type, checker) and the command line (strategy)
    text = (EXAMPLE / "tree.yaml").read_text().replace("type: Settle", "type: bedtask_example_plugin.nodes:Settle")
    text = text.replace("checker: blanket-depth", "checker: bedtask_example_plugin.checker:BlanketDepthChecker")
    (tmp_path / "paths.yaml").write_text(text)
    r = cli("run", "paths.yaml", "--strategy", "bedtask_example_plugin.strategy:NearestCornerStrategy",
            "--quiet", "--out", "by-path")
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "by-path" / "results.jsonl").read_text()
    assert '"strategy": "nearest-corner"' in rows
    assert '"checker": "bedtask_example_plugin.checker:BlanketDepthChecker"' in rows
    assert '"success"' in rows
    # the broken plug-in by name: one line; the plug-in's own tests pass
    text = text.replace("checker: bedtask_example_plugin.checker:BlanketDepthChecker", "checker: half")
    (tmp_path / "half.yaml").write_text(text)
    r = cli("validate", "half.yaml")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "(plug-in from bedtask-broken-plugin 0.2)" in r.stderr
    r = subprocess.run([str(py), "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=", "-n", "0",
                        str(EXAMPLE / "tests")], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and "5 passed" in r.stdout, r.stdout + r.stderr
