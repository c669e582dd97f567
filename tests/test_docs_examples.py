"""Every code example in README.md and docs/ runs as written (docs/reference/testing.md has its own test).

* ```python blocks run in a subprocess, from the repository root, with MUJOCO_GL=egl (a block that is a file,
  ```python file=PATH, or a test file, is run by the newcomer path's test below);
* in ```bash / ```sh blocks, every ``bedtask ...`` / ``.venv/bin/bedtask ...`` command is parsed by the
  real CLI parser; the quick ones (validate, show, nodes, test, --help) are also run; a
  ``python -m MODULE`` must name a module that exists, and ``python FILE`` a file that exists;
* every relative link of the pages resolves, to a file and, with ``#anchor``, to a heading of it;
* the newcomer path (README.md, then docs/quickstart.md, running, strategies, testing, robots, learning) runs
  whole, page by page, in a folder of its own: its files written, its commands run in order (those that need
  a robot, ROS, hours or a trained model are only parsed), its test files passed by pytest.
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

from bedtask.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").rglob("*.md") if p.relative_to(ROOT).as_posix()
                                    != "docs/reference/testing.md")]
#: the newcomer path, in reading order
NEWCOMER = [ROOT / "README.md", *(ROOT / "docs" / f"{n}.md" for n in ("quickstart", "running", "strategies",
                                                                        "testing", "robots", "learning"))]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
QUICK = {"validate", "show", "nodes", "test"}
ENV_WORD = re.compile(r"^[A-Z_][A-Z0-9_]*=")
#: python blocks that build a simulated robot take about 15 s or more on 2 cores
SLOW_PYTHON = ("bedtask_drivers.sim", "SimHSR", "SimFetch")


def _blocks(lang: set[str]):
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            if m.group(1) in lang and " file=" not in m.group(0).split("\n", 1)[0]:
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
            elif cmd or not ENV_WORD.match(w):  # an environment assignment before the command: not the command
                cmd.append(w)


def _cases():
    python, cli, files = [], [], []
    for where, block in _blocks({"python"}):
        if re.search(r"^def test_", block, re.M):
            continue  # a test file: the newcomer path's test runs it with pytest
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
        ns = build_parser().parse_args(_expand(args))
    except SystemExit as exc:  # --help exits 0; anything else is a parse error
        assert exc.code == 0, f"bedtask {' '.join(args)}: not accepted by the CLI"
        return
    assert ns.command is not None


QUICK_CLI = [p for p in CLI if p.values[0] and (p.values[0][0] in QUICK or "--help" in p.values[0])
             # a file the reader writes on the newcomer path (its test runs the command there)
             and not any(a.endswith(".yaml") and not _expand([a])[0].startswith("trees") for a in p.values[0])]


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


# ----------------------------------------------------------------------------- links

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")


def _anchors(page: Path) -> set[str]:
    """The #anchors of a Markdown page's headings, as GitHub makes them (a repeated one gets -1, -2...)."""
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub("", page.read_text(encoding="utf-8")).splitlines():
        if line.startswith("#"):
            slug = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _links():
    for page in PAGES:
        text = FENCE.sub("", page.read_text(encoding="utf-8"))
        for m in LINK.finditer(text):
            target = m.group(1) or m.group(2)
            if not re.match(r"^[a-z]+:", target):
                yield pytest.param(page, target, id=f"{page.relative_to(ROOT)}: {target}")


@pytest.mark.parametrize(("page", "target"), list(_links()))
def test_every_relative_link_resolves(page, target):
    path, _, anchor = target.partition("#")
    dest = (page.parent / path).resolve() if path else page
    assert dest.exists(), f"{page.relative_to(ROOT)}: the link {target} names no file"
    if anchor and dest.suffix == ".md":
        assert anchor in _anchors(dest), f"{page.relative_to(ROOT)}: {dest.name} has no heading #{anchor}"


def test_the_links_are_checked():
    assert len(list(_links())) >= 60


# ----------------------------------------------------------------------------- the newcomer path

#: commands of the path that are only parsed here: set-up, the robots over ROS, hours of learning, a person
ONLY_PARSED = {"ros-sim", "collect", "train", "finetune", "evaluate", "import-bag", "reproduce"}
FILE_FENCE = re.compile(r"^```\w+ file=(\S+)\n(.*?)^```", re.S | re.M)


def _runnable(cmd: list[str]) -> bool:
    """Whether the path's test runs ``cmd`` (else it is only parsed, above)."""
    exe, args = Path(cmd[0]).name, cmd[1:]
    if exe == "bedtask":
        if not args or args[0] in ONLY_PARSED or any(("runs/" in a or "data/" in a) for a in args):
            return False
        if args[0] == "run":  # tiny runs only; no robot over ROS, no person to click
            return ("--rollouts" in args and args[args.index("--rollouts") + 1] == "1" and "--dry-run" not in args
                    and not {"hsr", "fetch", "human"} & set(args))
        return True
    if exe.startswith("python") and args[:2] == ["-m", "pytest"]:  # the reader's tests, not the project's suite
        paths, rest = [], iter(args[2:])
        for a in rest:
            if a in ("-n", "--dist", "-m", "-k", "-p"):  # an option and its value
                next(rest, None)
            elif not a.startswith("-"):
                paths.append(a)
        return bool(paths) and not any(a.startswith("tests") for a in paths)
    return exe == "pip" and args[:2] == ["install", "-e"]


def _install(folder: Path, env: dict) -> None:
    """``pip install -e FOLDER`` without pip: its src/ on the path and a dist-info with its entry points, which
    is what bedtask's registries read."""
    import tomllib

    project = tomllib.loads((folder / "pyproject.toml").read_text())["project"]
    info = folder / "src" / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n")
    groups = project.get("entry-points", {})
    (info / "entry_points.txt").write_text("".join(
        f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) + "\n" for g, eps in groups.items()))
    env["PYTHONPATH"] += os.pathsep + str(folder / "src")


def _run(cmd: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    exe, args = Path(cmd[0]).name, cmd[1:]
    argv = ([sys.executable, "-m", "bedtask.cli"] if exe == "bedtask" else [sys.executable]) + _expand_in(args, cwd)
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _expand_in(args: list[str], cwd: Path) -> list[str]:
    out = []
    for a in args:
        hits = sorted(glob.glob(str(cwd / a))) if any(c in a for c in "*?[") else []
        out += [os.path.relpath(h, cwd) for h in hits] or [a]
    return out


def _command_env(raw: str, env: dict, cwd: Path) -> dict:
    """``env`` with the assignments that precede a command line (``PYTHONPATH=my-plugin/src bedtask ...``)."""
    env = dict(env)
    for w in shlex.split(raw, comments=True):
        if not ENV_WORD.match(w):
            break
        k, v = w.split("=", 1)
        env[k] = os.pathsep.join([str(cwd / v), env.get(k, "")]) if k == "PYTHONPATH" else v
    return env


def test_the_newcomer_path_is_short():
    words = sum(len(p.read_text(encoding="utf-8").split()) for p in NEWCOMER)
    assert words <= 5000, f"the newcomer path is {words} words (wc -w): at most 5000"


@pytest.mark.slow
@pytest.mark.parametrize("page", NEWCOMER, ids=lambda p: p.name)
def test_the_newcomer_path_runs(page, tmp_path):
    """The page's files written, its commands run in order in a folder of its own (the checkout's trees/ and
    examples/ beside them), and its test files passed, as a reader would."""
    text = page.read_text(encoding="utf-8")
    for name in ("trees", "examples", "bedtask"):
        (tmp_path / name).symlink_to(ROOT / name)
    for m in FILE_FENCE.finditer(text):
        (tmp_path / m.group(1)).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / m.group(1)).write_text(m.group(2), encoding="utf-8")
    env = _env()
    ran = 0
    for m in FENCE.finditer(text):
        if m.group(1) not in ("bash", "sh"):
            continue
        for raw in m.group(2).replace("\\\n", " ").splitlines():
            if "scripts/setup.sh" in raw:
                continue  # the set-up installs system packages: this checkout is set up already
            for cmd in _commands(raw):
                if not _runnable(cmd):
                    continue
                if Path(cmd[0]).name == "pip":
                    _install(tmp_path / cmd[3], env)
                    continue
                r = _run(cmd, tmp_path, _command_env(raw, env, tmp_path))
                assert r.returncode == 0, f"{page.name}: {raw.strip()}\n{r.stdout[-2000:]}{r.stderr[-3000:]}"
                ran += 1
    tests = [m.group(2) for m in FENCE.finditer(text) if m.group(1) == "python"  # test files that are no file=
             and " file=" not in m.group(0).split("\n", 1)[0] and re.search(r"^def test_", m.group(2), re.M)]
    for i, code in enumerate(tests):
        (tmp_path / f"test_page_example_{i}.py").write_text(code, encoding="utf-8")
    if tests:
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                            *(f"test_page_example_{i}.py" for i in range(len(tests)))], cwd=tmp_path,
                           env={k: v for k, v in env.items() if not k.startswith("PYTEST")}, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    # README's commands are the set-up's (its Python runs in test_python_example_runs); robots.md's need ROS
    assert ran or tests or page.name in ("README.md", "robots.md"), f"{page.name}: nothing on it was run"


def test_the_citation_names_the_packages_version():
    import bedtask

    text = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(r"^version: (\S+)$", text, re.M).group(1) == bedtask.__version__
