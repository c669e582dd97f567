"""Hostile task files: each is refused with one line ``file:line: message``, quickly and in little memory,
never with a traceback, and never echoing another file's contents (issue 22, items 3 and 4)."""

import inspect
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import py_trees
import pytest

from bedtask.cli import main
from bedtask.pickpoints import STRATEGIES
from bedtask.trees import TreeError, load, load_yaml

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def _too_slow(signum, frame):
    raise TimeoutError("load() took too long")


def refused(path: Path, line: int | None, fragment: str, seconds: float = 10.0) -> str:
    """Assert that ``load(path)`` raises a one-line TreeError at ``line`` within ``seconds``; the message."""
    previous = signal.signal(signal.SIGALRM, _too_slow)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        with pytest.raises(TreeError) as info:
            load(path)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    msg = str(info.value)
    assert "\n" not in msg and len(msg) <= 1100, msg
    where = f"{path}:{line}: " if line is not None else f"{path}"
    assert msg.startswith(where), msg
    assert fragment in msg, msg
    return msg


def laughs(levels: int = 9, indent: str = "      ") -> str:
    out = [f'{indent}l0: &l0 ["x","x","x","x","x","x","x","x","x","x"]']
    for i in range(1, levels):
        out.append(f"{indent}l{i}: &l{i} [" + ",".join([f"*l{i - 1}"] * 10) + "]")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------- 3: memory


def test_billion_laughs_in_copied_parameters_is_refused_at_its_line(tmp_path):
    f = tmp_path / "laughs.yaml"
    f.write_text("tree:\n  type: CheckCoverage\n  params:\n" + laughs())
    # the alias that crosses the limit: l4 expands to 10**5 values
    msg = refused(f, 8, "expands to more than", seconds=5)
    assert "alias" in msg


def test_billion_laughs_in_a_subprocess_stays_small(tmp_path):
    f = tmp_path / "laughs.yaml"
    f.write_text("tree:\n  type: CheckCoverage\n  params:\n" + laughs())
    limit = 1 << 30  # address space: the interpreter, numpy and py_trees fit; an expansion does not

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    p = subprocess.run([sys.executable, "-m", "bedtask.cli", "validate", str(f)], capture_output=True, text=True,
                       cwd=ROOT, preexec_fn=cap, timeout=60)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert re.match(rf"error: {re.escape(str(f))}:\d+: the file expands to more than", p.stderr)


def test_merge_keys_of_aliases_are_counted_too(tmp_path):
    f = tmp_path / "merge.yaml"
    body = ["tree: {type: Success}", "description:", "  m0: &m0 {a: 1, b: 2, c: 3, d: 4, e: 5, f: 6}"]
    for i in range(1, 9):
        body.append(f"  m{i}: &m{i} [" + ", ".join([f"{{<<: *m{i - 1}}}" if i == 1 else f"*m{i - 1}"] * 10) + "]")
    f.write_text("\n".join(body) + "\n")
    refused(f, None, "expands to more than", seconds=5)


def test_a_recursive_alias_is_refused(tmp_path):
    f = tmp_path / "rec.yaml"
    f.write_text("tree: &a {type: Sequence, children: [*a]}\n")
    refused(f, 1, "recursive")


def test_a_file_over_the_size_limit_is_refused_without_reading_it_all(tmp_path):
    f = tmp_path / "big.yaml"
    line = "# " + "x" * 1000 + "\n"
    with open(f, "w") as out:
        out.write("tree: {type: Success}\n")
        for _ in range(100 * 1024):  # 100 MB
            out.write(line)
    t0 = time.perf_counter()
    msg = refused(f, None, "larger than")
    assert time.perf_counter() - t0 < 5
    assert re.match(rf"{re.escape(str(f))}:\d+: ", msg)


def test_a_device_that_never_ends_is_refused():
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    with pytest.raises(TreeError, match="larger than"):
        load_yaml("/dev/zero")


def test_sub_trees_that_expand_exponentially_are_refused(tmp_path):
    f = tmp_path / "subs.yaml"
    lines = ["subtrees:", "  s0: {tree: {type: Success}}"]
    for i in range(1, 9):
        kids = ", ".join([f"{{type: Subtree, use: s{i - 1}}}"] * 6)
        lines.append(f"  s{i}: {{tree: {{type: Sequence, children: [{kids}]}}}}")
    lines.append("tree: {type: Subtree, use: s8}")
    f.write_text("\n".join(lines) + "\n")
    refused(f, None, "the tree expands to more than", seconds=10)


def test_sub_trees_that_copy_a_big_parameter_are_refused(tmp_path):
    f = tmp_path / "copies.yaml"
    big = ", ".join(f"k{i}: [{','.join(['1'] * 40)}]" for i in range(300))
    lines = ["subtrees:", f"  s0: {{tree: {{type: CheckCoverage, params: {{{big}}}}}}}"]
    for i in range(1, 6):
        kids = ", ".join([f"{{type: Subtree, use: s{i - 1}}}"] * 6)
        lines.append(f"  s{i}: {{tree: {{type: Sequence, children: [{kids}]}}}}")
    lines.append("tree: {type: Subtree, use: s5}")
    f.write_text("\n".join(lines) + "\n")
    refused(f, 2, "copies more than", seconds=10)


# ---------------------------------------------------------------- 4: tracebacks


@pytest.mark.parametrize("char", ["\x00", "\x01", "\x07", "\x1b", "\x7f", "\ufffe"])
def test_control_characters_give_file_and_line(tmp_path, char):
    f = tmp_path / "ctl.yaml"
    f.write_text(f"version: 1\ntree: {{type: Success, name: 'a{char}b'}}\n", encoding="utf-8")
    refused(f, 2, f"U+{ord(char):04X} is not allowed")


def test_not_utf8_gives_the_line(tmp_path):
    f = tmp_path / "latin1.yaml"
    f.write_bytes(b"version: 1\n\ntree: {type: Success, name: caf\xe9}\n")
    refused(f, 3, "not a UTF-8 text file")


@pytest.mark.parametrize("opening,closing", [("[", "]"), ("{a: ", "}"), ("- ", "")])
def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path, opening, closing):
    f = tmp_path / "deep.yaml"
    if opening == "- ":
        f.write_text("tree:\n" + "- " * 2000 + "1\n")  # block lists in block lists
    else:
        f.write_text("tree: " + opening * 10000 + "1" + closing * 10000 + "\n")
    refused(f, None, "lists and mappings are nested deeper than")


def test_deep_tree_through_sub_trees_is_refused(tmp_path):
    f = tmp_path / "chain.yaml"
    nest = "{type: Inverter, child: " * 40 + "{type: Success}" + "}" * 40
    lines = ["subtrees:", f"  s0: {{tree: {nest}}}"]
    for i in range(1, 40):
        lines.append(f"  s{i}: {{tree: {{type: Inverter, child: {{type: Subtree, use: s{i - 1}}}}}}}")
    lines.append("tree: {type: Subtree, use: s39}")
    f.write_text("\n".join(lines) + "\n")
    refused(f, None, "nested deeper than")


@pytest.mark.parametrize("value,fragment", [
    ("!!int abc", "cannot read 'abc' as a YAML int"),
    ("!!float abc", "cannot read 'abc' as a YAML float"),
    ("!!bool abc", "cannot read 'abc' as a YAML bool"),
    ("!!timestamp abc", "cannot read 'abc' as a YAML timestamp"),
    ("2001-13-45", "cannot read '2001-13-45' as a YAML timestamp (month must be in 1..12)"),
    ("9" * 5000, "as a YAML int (too many digits)"),
])
def test_scalars_that_do_not_read_give_the_line(tmp_path, value, fragment):
    f = tmp_path / "scalar.yaml"
    f.write_text(f"version: 1\ntree:\n  type: Success\n  name: {value}\n")
    refused(f, 4, fragment)


@pytest.mark.parametrize("key", ["[a, b]", "{a: 1}", "2001-01-01", "!!binary aGVsbG8=", "!!set {a, b}",
                                 "[" + ", ".join(["a long key"] * 5000) + "]"], ids=lambda k: k[:12])
def test_keys_of_odd_shapes(tmp_path, key):  # the long one was quoted whole
    f = tmp_path / "key.yaml"
    f.write_text(f"tree: {{type: Success}}\n? {key}\n: 1\n")
    refused(f, 2, "mapping keys must be plain words")


def test_a_long_value_is_not_quoted_whole(tmp_path):
    f = tmp_path / "long.yaml"
    f.write_text("tree: {type: Retry, num_failures: '" + "x" * 100_000 + "', child: {type: Success}}\n")
    msg = refused(f, 1, "must be an integer")
    assert len(msg) < 300


def test_an_include_of_a_text_file_does_not_echo_it(tmp_path):
    (tmp_path / "notes.txt").write_text("SECRET " * 2000 + "\n")
    f = tmp_path / "inc.yaml"
    f.write_text("version: 1\ntree:\n  type: Subtree\n  file: notes.txt\n")
    msg = refused(f, 4, "Subtree file 'notes.txt' is not a task file: it holds a string")
    assert "SECRET" not in msg


def test_an_include_of_a_yaml_list_does_not_echo_it(tmp_path):
    (tmp_path / "list.yaml").write_text("- SECRET\n- SECRET\n")
    f = tmp_path / "inc.yaml"
    f.write_text("version: 1\ntree:\n  type: Subtree\n  file: list.yaml\n")
    msg = refused(f, 4, "is not a task file: it holds a list")
    assert "SECRET" not in msg


def test_a_file_name_with_a_newline_stays_on_one_line(tmp_path):
    f = tmp_path / "inc.yaml"
    f.write_text('tree: {type: Subtree, file: "no\\nsuch.yaml"}\n')
    msg = refused(f, 1, "not found")
    assert "no\\nsuch" in msg


# ---------------------------------------------------------------- 4: validate catches what run refuses


@pytest.mark.parametrize("params,line,fragment", [
    ('{min_height: "wrong type"}', 4, "strategy 'analytic': parameter 'min_height' must be a number, got 'wrong"),
    ("{filter_px: 4}", 4, "parameter 'filter_px' must be one of 1, 3, 5, got 4"),
    ("{min_pixels: 2.5}", 4, "parameter 'min_pixels' must be an integer"),
    ("{min_height: .inf}", 4, "parameter 'min_height' must be a finite number"),
    ("{min_height: .nan}", 4, "parameter 'min_height' must be a finite number"),
    ("{min_height: 0.2, max_height: 0.1}", 4, "max_height must be a number in (0.2, inf]"),  # a combination
])
def test_validate_checks_strategy_parameter_values_at_their_line(tmp_path, params, line, fragment):
    f = tmp_path / "strat.yaml"
    f.write_text(f"run:\n  strategy: analytic\n  strategies:\n    analytic: {params}\ntree: {{type: Success}}\n")
    refused(f, line, fragment)


def test_a_strategy_value_on_its_own_line(tmp_path):
    f = tmp_path / "strat.yaml"
    f.write_text("run:\n  strategies:\n    harris:\n      k: 0.01\n      fill_holes: 'yes'\ntree: {type: Success}\n")
    refused(f, 5, "strategy 'harris': parameter 'fill_holes' must be true or false, got 'yes'")


def test_a_learned_model_that_does_not_exist_is_caught_by_validate(tmp_path):
    f = tmp_path / "strat.yaml"
    f.write_text("run:\n  strategies:\n    learned:\n      model: no/such.pt\ntree: {type: Success}\n")
    refused(f, 4, "model checkpoint no/such.pt does not exist")


def test_human_parameters_are_checked(tmp_path):
    f = tmp_path / "strat.yaml"
    f.write_text("run:\n  strategies:\n    human: {port: 70000}\ntree: {type: Success}\n")
    refused(f, 3, "parameter 'port' must be an integer >= 0 and <= 65535")
    f.write_text("run:\n  strategies:\n    human: {depth_near: 0.5}\ntree: {type: Success}\n")
    refused(f, 3, "give both depth_near and depth_far")


def test_a_select_pick_point_nodes_own_strategy_parameters_are_checked(tmp_path):
    f = tmp_path / "node.yaml"
    f.write_text("tree:\n  type: Sequence\n  children:\n    - type: Perceive\n    - type: SelectPickPoint\n"
                 "      strategy: harris\n      params:\n        ksize: 2\n")
    refused(f, 8, "strategy 'harris': parameter 'ksize' must be one of 1, 3, 5, 7")


def test_driver_parameter_names_are_checked(tmp_path):
    f = tmp_path / "drv.yaml"
    f.write_text("run:\n  driver: stub\n  drivers:\n    stub: {grasp_pols: 5}\ntree: {type: Success}\n")
    refused(f, 4, "driver 'stub' has no parameter 'grasp_pols'; did you mean 'grasp_polls'?")


def test_good_strategy_parameters_still_pass(tmp_path):
    f = tmp_path / "good.yaml"
    f.write_text("run:\n  strategy: analytic\n  strategies:\n    analytic: {min_height: 2e-2, filter_px: 3}\n"
                 "    random: {seed: 1}\n    harris: {k: 0.04}\n    human: {depth_near: 0.5, depth_far: 1.5}\n"
                 "tree: {type: Success}\n")
    task = load(f)
    assert task.run.strategies["analytic"] == {"min_height": 0.02, "filter_px": 3}


@pytest.mark.parametrize("name", STRATEGIES.names())
def test_every_strategy_declares_its_parameters_as_its_constructor_takes_them(name):
    cls = STRATEGIES.get(name)
    assert isinstance(cls.PARAMS, dict), f"{name} declares no PARAMS"
    sig = inspect.signature(cls)
    assert list(cls.PARAMS) == list(sig.parameters), name
    for pname, spec in cls.PARAMS.items():
        assert spec.default == sig.parameters[pname].default, f"{name}.{pname}"
        assert spec.problem(spec.default) is None, f"{name}.{pname}"
        assert spec.doc, f"{name}.{pname}"
        assert spec.problem("a string" if spec.type != "str" else 12) is not None, f"{name}.{pname}"


# ---------------------------------------------------------------- 4: 1e3


@pytest.mark.parametrize("text,value", [("1e3", 1000.0), ("1E-3", 0.001), ("2.5e2", 250.0), ("-1e0", -1.0),
                                        (".5e1", 5.0), ("1_000e-3", 1.0)])
def test_exponent_floats_are_numbers(tmp_path, text, value):
    f = tmp_path / "num.yaml"
    f.write_text(f"tree: {{type: Success}}\ndescription: {{x: {text}}}\n")
    got = load_yaml(f)["description"]["x"]
    assert isinstance(got, float) and got == value


def test_exponent_float_in_a_parameter(tmp_path):
    f = tmp_path / "num.yaml"
    f.write_text("tree: {type: Sequence, children: [{type: Perceive}, {type: GraspPull, beyond: 3e-2},"
                 " {type: Success}]}\n")
    f.write_text("tree: {type: CheckCoverage, threshold: 9e-1}\n")
    assert load(f).tree.params["threshold"] == 0.9
    f.write_text("tree: {type: Retry, num_failures: 1e3, child: {type: Success}}\n")
    refused(f, 1, "parameter 'num_failures' must be an integer, got 1000.0 (float): write 1000")


def test_words_that_look_a_little_like_numbers_stay_strings(tmp_path):
    f = tmp_path / "num.yaml"
    f.write_text("tree: {type: Success}\ndescription: {a: e3, b: 1e, c: 1e3x, d: 0x1e3}\n")
    got = load_yaml(f)["description"]
    assert got == {"a": "e3", "b": "1e", "c": "1e3x", "d": 0x1E3}


# ---------------------------------------------------------------- the command line


def test_cli_validate_of_hostile_files_is_one_line(tmp_path, capsys):
    files = {
        "nul.yaml": "tree: {type: Success, name: 'a\x00b'}\n",
        "deep.yaml": "tree: " + "[" * 5000 + "]" * 5000 + "\n",
        "strat.yaml": "run:\n  strategies: {analytic: {min_height: 'wrong type'}}\ntree: {type: Success}\n",
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
        assert main(["validate", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and re.match(rf"error: {re.escape(str(tmp_path / name))}:\d+: ", err), err


@pytest.mark.parametrize("params, want", [
    ("{grasp_polls: abc}", "grasp_polls must be an integer >= 1, got 'abc'"),
    ("{coverage: 5}", "coverage must be a non-empty list of fractions in [0, 1], got [5]"),
    ("{outcomes: [explode]}", "unknown grasp outcome 'explode'"),
])
def test_validate_refuses_the_driver_values_run_would_refuse(tmp_path, capsys, params, want):
    f = tmp_path / "t.yaml"
    f.write_text(f"version: 1\nrun:\n  driver: stub\n  drivers:\n    stub: {params}\ntree: {{type: Success}}\n")
    assert main(["validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {f}:5: driver 'stub': stub driver: ") and want in err and err.count("\n") == 1
