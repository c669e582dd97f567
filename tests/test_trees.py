"""YAML task files: every file in trees/ validates, malformed files give one clear file:line error,
sub-trees and includes expand, the text and dot renderings."""

import subprocess
import sys
from pathlib import Path

import py_trees
import pytest

from bedtask.errors import ConfigError
from bedtask.trees import NODE_TYPES, TreeError, load, to_dot

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "data" / "bad_trees"
GOOD = ROOT / "tests" / "data" / "trees"


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


@pytest.mark.parametrize("path", sorted((ROOT / "trees").glob("*.yaml")) + sorted(GOOD.glob("*.yaml")),
                         ids=lambda p: p.name)
def test_every_tree_file_validates_and_builds(path):
    task = load(path)
    if task.tree is not None:
        root = task.build()
        assert isinstance(root, py_trees.behaviour.Behaviour)


#: bad file -> (line, a fragment of the message)
EXPECTED = {
    "syntax_error.yaml": (6, "YAML syntax error: expected ',' or '}'"),
    "bad_indentation.yaml": (5, "YAML syntax error"),
    "bad_tab.yaml": (2, "found character '\\t'"),
    "unknown_node.yaml": (4, "unknown node type 'Percieve'; did you mean 'Perceive'?"),
    "wrong_parameter.yaml": (3, "Retry has no parameter 'num_failure'; did you mean 'num_failures'? (accepted: "
                                "num_failures, name"),
    "missing_parameter.yaml": (4, "Retry needs parameter 'num_failures'"),
    "wrong_type_int.yaml": (3, "parameter 'num_failures' must be an integer, got 'four'"),
    "wrong_type_float.yaml": (5, "parameter 'threshold' must be a number or null, got 'high'"),
    "wrong_type_bool.yaml": (3, "parameter 'memory' must be true or false"),
    "bad_choice.yaml": (3, "parameter 'side' must be one of bottom, top; got 'left'"),
    "decorator_two_children.yaml": (4, "Retry is a decorator and takes exactly one child, got 2"),
    "decorator_no_child.yaml": (5, "FailureIsSuccess is a decorator and takes exactly one child ('child:'), got none"),
    "decorator_child_list.yaml": (3, "Inverter is a decorator and takes exactly one child, got a list of 1"),
    "composite_no_children.yaml": (3, "Selector is a composite and needs at least one child"),
    "composite_with_child.yaml": (3, "give its children as a list under 'children:'"),
    "behaviour_with_children.yaml": (5, "Perceive is a behaviour and takes no children"),
    "key_never_written.yaml": (7, "SelectPickPoint reads blackboard key /bed/observation (port 'observation') but "
                                  "no node in the tree writes it"),
    "key_moved_away.yaml": (6, "reads blackboard key /bed/observation"),
    "unknown_port.yaml": (6, "Perceive has no blackboard port 'observaton'; did you mean 'observation'?"),
    "bad_key.yaml": (3, "must be a blackboard key (a string starting with '/'"),
    "missing_type.yaml": (4, "tree node has no 'type' key (write `type: Perceive`"),
    "node_not_mapping.yaml": (4, "a tree node must be a mapping with a 'type' key, got str 'Perceive'"),
    "duplicate_key.yaml": (4, "duplicate key 'num_failures' (first given on line 3)"),
    "unknown_top_level.yaml": (1, "unknown top-level key 'trees'; did you mean 'tree'?"),
    "empty.yaml": (1, "the file is empty"),
    "bad_version.yaml": (1, "unsupported version 2"),
    "unknown_run_option.yaml": (3, "unknown run option 'rollout'; did you mean 'rollouts'?"),
    "unknown_strategy.yaml": (2, "unknown pick-point strategy 'oracel'; did you mean 'oracle'?"),
    "unknown_driver.yaml": (2, "unknown driver 'sim-hrs'; did you mean 'sim-hsr'?"),
    "wrong_run_type.yaml": (2, "run option 'rollouts' must be >= 1, got 0"),
    "strategy_bad_param.yaml": (4, "strategy 'random' has no parameter 'margin'; did you mean 'margin_px'?"),
    "unknown_checker.yaml": (3, "unknown coverage checker 'imag'; did you mean 'image'?"),
    "unknown_subtree.yaml": (7, "unknown sub-tree 'make_sid'; did you mean 'make_side'?"),
    "missing_subtree_arg.yaml": (8, "sub-tree 'make_side' needs argument 'side'"),
    "unknown_subtree_arg.yaml": (10, "sub-tree 'make_side' has no argument 'sde'; did you mean 'side'?"),
    "unknown_placeholder.yaml": (6, "unknown placeholder ${sid}"),
    "subtree_arg_wrong_type.yaml": (6, "parameter 'num_failures' must be an integer, got 'many'"),
    "subtree_cycle.yaml": (6, "Subtree includes itself"),
    "subtree_missing_file.yaml": (3, "Subtree file 'no_such_tree.yaml' not found"),
}


def test_there_are_enough_bad_files_and_each_is_expected():
    files = sorted(p.name for p in BAD.glob("*.yaml"))
    assert len(files) >= 15
    assert set(files) == set(EXPECTED), set(files) ^ set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_file_gives_one_line_with_file_and_line(name):
    line, fragment = EXPECTED[name]
    path = BAD / name
    with pytest.raises(TreeError) as info:
        load(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}:{line}: "), msg
    assert fragment in msg, msg
    assert isinstance(info.value, ConfigError) and info.value.line == line and info.value.file == str(path)


@pytest.mark.parametrize("name", ["unknown_node.yaml", "syntax_error.yaml", "key_never_written.yaml"])
def test_cli_validate_reports_one_line_without_traceback(name):
    path = BAD / name
    p = subprocess.run([sys.executable, "-m", "bedtask.cli", "validate", str(path)], capture_output=True, text=True,
                       cwd=ROOT)
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert lines[0].startswith(f"error: {path}:{EXPECTED[name][0]}: ")


def test_missing_file_is_one_clear_line(tmp_path):
    with pytest.raises(TreeError, match=r"nope\.yaml: no such file"):
        load(tmp_path / "nope.yaml")


def test_not_a_mapping_file(tmp_path):
    f = tmp_path / "list.yaml"
    f.write_text("- type: Success\n")
    with pytest.raises(TreeError, match=r"list\.yaml:1: a task file must be a mapping"):
        load(f)


# ---------------------------------------------------------------- the paper's tree


def test_the_paper_tree_shape():
    task = load(ROOT / "trees" / "bed_making.yaml")
    root = task.build()
    assert isinstance(root, py_trees.composites.Sequence) and root.memory
    names = [c.name for c in root.children]
    assert names == ["Coverage at start", "Make the bottom side", "Make the top side", "Coverage at end"]
    for side, sub in zip(("bottom", "top"), root.children[1:3], strict=True):
        move, give_up = sub.children
        assert move.side.value == side
        assert isinstance(give_up, py_trees.decorators.FailureIsSuccess)
        retry = give_up.decorated
        assert isinstance(retry, py_trees.decorators.Retry) and retry.num_failures == 4
        attempt = retry.decorated.decorated
        assert [type(c).__name__ for c in attempt.children] == ["Perceive", "SelectPickPoint", "GraspPull",
                                                                "CheckCoverage"]
        assert attempt.children[3].checker.threshold == 0.9 and attempt.children[3].checker_name == "image"
    assert task.run.driver == "sim-hsr" and task.run.strategy == "oracle" and task.run.rollouts == 3
    wiring = task.wiring()
    assert wiring["/bed/observation"]["writers"] == ["Perceive", "Perceive"]
    assert "GraspPull" in wiring["/bed/pick"]["readers"]


def test_subtree_from_another_file_with_arguments_and_defaults():
    task = load(GOOD / "stub_truth.yaml")
    root = task.build()
    bottom, top = root.children[1:3]
    assert bottom.name == "Bottom side" and top.name == "Make the top side"
    assert bottom.children[1].decorated.num_failures == 4 and top.children[1].decorated.num_failures == 2
    check = top.children[1].decorated.decorated.decorated.children[3]
    assert check.checker_name == "truth" and check.checker.threshold == 0.75


def test_library_file_of_templates():
    task = load(GOOD / "library.yaml")
    assert task.tree is None and task.subtrees == ["look_and_pick"]
    with pytest.raises(TreeError, match="nothing to build"):
        task.build()


def test_template_errors_are_found_without_arguments(tmp_path):
    f = tmp_path / "lib.yaml"
    f.write_text("subtrees:\n  s:\n    args: [x]\n    tree:\n      type: Retry\n      num_failures: 2\n"
                 "      child: {type: Sucess}\n")
    with pytest.raises(TreeError, match=r"lib\.yaml:7: unknown node type 'Sucess'; did you mean 'Success'"):
        load(f)


def test_names_and_placeholders_inside_strings(tmp_path):
    f = tmp_path / "t.yaml"
    f.write_text("subtrees:\n  s:\n    args: [side, {n: 3}]\n    tree:\n      type: Retry\n"
                 "      name: 'retry ${side} x${n}'\n      num_failures: '${n}'\n      child: {type: Failure}\n"
                 "tree: {type: Subtree, use: s, args: {side: top}}\n")
    root = load(f).build()
    assert root.name == "retry top x3" and root.num_failures == 3


def test_text_and_dot_renderings():
    root = load(ROOT / "trees" / "bed_making.yaml").build()
    text = py_trees.display.unicode_tree(root)
    assert "Make the bottom side" in text and "CheckCoverage" in text
    dot = to_dot(root, "bed_making")
    assert dot.startswith('digraph "bed_making" {') and dot.rstrip().endswith("}")
    assert dot.count("->") == sum(1 for _ in root.iterate()) - 1
    assert "(max 4 failures)" in dot and 'label="→ Make the bed"' in dot


def test_every_node_type_is_documented():
    for name in NODE_TYPES.names():
        nt = NODE_TYPES.get(name)
        assert nt.summary(), name
        for pname, p in nt.params.items():
            assert p.doc, f"{name}.{pname}"
    doc = (ROOT / "docs" / "reference" / "parameters.md").read_text()
    for name in NODE_TYPES.names():
        assert f"`{name}`" in doc, f"{name} is missing from docs/reference/parameters.md"


def test_the_task_node_types_are_registered_by_name_and_loaded_as_a_plugins_are():
    """The task's behaviours and RecordAttempt are lazy module:Class entries of NODE_TYPES (as the strategies
    are), each naming the class bedtask.behaviours lists, loaded and checked when first used."""
    from bedtask.behaviours import BEHAVIOURS, DECORATORS
    from bedtask.trees.nodetypes import TASK_NODES

    classes = {**BEHAVIOURS, **DECORATORS}
    assert TASK_NODES == {name: f"{cls.__module__}:{cls.__qualname__}" for name, cls in classes.items()}
    for name, cls in classes.items():
        nt = NODE_TYPES.get(name)
        assert nt.constructor is cls and nt.kind == ("decorator" if name in DECORATORS else "behaviour")
    ra = NODE_TYPES.get("RecordAttempt")
    assert ra.clears == DECORATORS["RecordAttempt"].CLEARS and "attempts" in ra.writes and not ra.reads
