"""Fuzz the task-file loader: mutations of the project's own tree files (characters inserted, deleted,
lines duplicated or swapped, values exchanged, anchors and aliases, control characters), each checked with
``bedtask validate``: exit status 0 or 2, one line on stdout (ok) or stderr (``error: file:line: message``),
never a traceback, within a time (hypothesis's deadline) and memory bound (``RLIMIT_DATA`` during the call)."""

import contextlib
import io
import re
import resource
import shutil
import tempfile
from pathlib import Path

import py_trees
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from bedtask.cli import main  # noqa: E402
from bedtask.trees import load  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SEEDS = {p.name: p.read_text() for p in sorted((ROOT / "trees").glob("*.yaml"))}
MEMORY = 512 << 20  # bytes a validate may allocate

#: pieces a mutation inserts: YAML syntax, anchors and aliases, tags, odd numbers, control characters
PIECES = ["&a ", "*a", "&b [*a, *a, *a, *a]", "*b", "<<: *a", "{", "}", "[", "]", "- ", ": ", ", ", "? ", "!!int ",
          "!!binary ", "!!timestamp ", "!!set ", "!!python/object:os.system ", "1e3", "1e400", ".nan", "-.inf",
          "2001-13-45", "9" * 5000, "~", "'", '"', "\\", "${side}", "${nope}", "#", "\t", "\r", "\x00", "\x07",
          "\x1b", "\x85", "\ufeff", "\ud7ff", "\n", "\n  ", "---\n", "...\n", "%YAML 1.1\n", "|\n", ">-\n",
          "type: Subtree\n", "file: bed_making.yaml", "file: /dev/zero", "use: make_side", "children: []"]


def _mutate(text: str, ops: list) -> str:
    for op, a, b, piece in ops:
        lines = text.splitlines(keepends=True) or [""]
        n = len(text)
        if op == "insert":
            i = a % (n + 1)
            text = text[:i] + piece + text[i:]
        elif op == "delete":
            i = a % (n + 1)
            text = text[:i] + text[i + b % 40:]
        elif op == "dup_line":
            i = a % len(lines)
            text = "".join(lines[:i + 1] + [lines[i]] * (1 + b % 3) + lines[i + 1:])
        elif op == "swap_lines":
            i, j = a % len(lines), b % len(lines)
            lines[i], lines[j] = lines[j], lines[i]
            text = "".join(lines)
        elif op == "swap_values":
            values = [m.span(1) for m in re.finditer(r":[ \t]+([^\n#]+)", text)]
            if len(values) >= 2:
                (i0, i1), (j0, j1) = sorted([values[a % len(values)], values[b % len(values)]])
                if i1 <= j0:
                    text = text[:i0] + text[j0:j1] + text[i1:j0] + text[i0:i1] + text[j1:]
        elif op == "anchor":  # anchor a value, then alias it elsewhere
            values = [m.start(1) for m in re.finditer(r":[ \t]+([^\n#]+)", text)]
            if values:
                i = values[a % len(values)]
                text = text[:i] + "&x " + text[i:]
                j = text.find(": ", i + b % max(1, n - i))
                if j > 0:
                    text = text[:j + 2] + "*x" + text[text.find("\n", j) if "\n" in text[j:] else len(text):]
        elif op == "char":
            i = a % (n + 1)
            text = text[:i] + chr(b % 0x250) + text[i:]
    return text


OPS = st.tuples(st.sampled_from(["insert", "delete", "dup_line", "swap_lines", "swap_values", "anchor", "char"]),
                st.integers(0, 1 << 16), st.integers(0, 1 << 16), st.sampled_from(PIECES))


@contextlib.contextmanager
def bounded_memory(extra: int):
    """At most ``extra`` more bytes of data segment while inside (``MemoryError`` past it)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_DATA)
    status = Path("/proc/self/status")
    if not status.exists():
        yield
        return
    vm_data = int(re.search(r"VmData:\s+(\d+) kB", status.read_text()).group(1)) * 1024
    cap = vm_data + extra
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_DATA, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_DATA, (soft, hard))


@pytest.fixture(scope="module")
def workdir():
    d = Path(tempfile.mkdtemp(prefix="bedtask-fuzz-"))
    for name, text in SEEDS.items():
        (d / name).write_text(text)
        load(d / name)  # warm up: imports and models load once, not inside an example's deadline
        py_trees.blackboard.Blackboard.clear()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def validate(path: Path) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), bounded_memory(MEMORY):
        rc = main(["validate", str(path)])
    py_trees.blackboard.Blackboard.clear()
    return rc, out.getvalue(), err.getvalue()


def test_the_seeds_validate(workdir):
    for name in SEEDS:
        rc, out, err = validate(workdir / name)
        assert rc == 0 and err == "" and out.startswith(f"{workdir / name}: ok"), err


@pytest.mark.slow
@settings(max_examples=300, deadline=3000, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.sampled_from(sorted(SEEDS)), ops=st.lists(OPS, min_size=1, max_size=5))
def test_any_mutation_gives_ok_or_one_error_line(workdir, seed, ops):
    text = _mutate(SEEDS[seed], ops)
    path = workdir / "mutant.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    rc, out, err = validate(path)
    assert rc in (0, 2), (rc, out, err)
    if rc == 0:
        assert err == "" and re.fullmatch(rf"{re.escape(str(path))}: ok \(.*\)\n", out), (out, err)
    else:
        assert out == "", out
        assert "Traceback" not in err
        assert len(err.splitlines()) == 1 and err.endswith("\n"), err
        assert re.fullmatch(r"error: [^\n]+?:\d+: [^\n]+\n", err), err
        assert len(err) <= 1200, err


def test_the_mutations_do_mutate():
    text = SEEDS["bed_making.yaml"]
    assert _mutate(text, [("insert", 5, 0, "*a")]) != text
    assert _mutate(text, [("anchor", 3, 100, "")]).count("*x") == 1
