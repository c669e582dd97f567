"""bedtask.testing used wrongly: every misuse of the kit raises one ``ConfigError`` (bedtask's own error type, a
``ValueError``) whose message names the argument, what was given and what was expected -- never a raw
``AttributeError``/``TypeError``/``ValueError`` from deep inside, and never a silent acceptance."""

import re

import pytest

from bedtask.errors import ConfigError
from bedtask.pickpoints import make_strategy
from bedtask.testing import (
    PAPER_TREE,
    NotLiveError,
    SetupError,
    assert_actions,
    assert_attempts,
    assert_blackboard,
    assert_status,
    load_scenario,
    load_tree,
    make_stub,
    paper_tree,
    run_scenario,
    substitute,
    tick_until,
)
from bedtask.trees import load

TREE = str(PAPER_TREE)


@pytest.fixture(autouse=True)
def _clean(bedtask_blackboard):
    yield


def fresh():
    return load_tree(TREE, strategy="oracle")


def ended():
    run = load_tree(TREE, strategy="oracle", driver={"coverage": [0.6, 0.95]})
    run.tick_until("SUCCESS")
    return run


def _oracle():
    return make_strategy("oracle", {})


def _check(exc: BaseException, *words: str) -> None:
    """One sentence (one line) that contains every one of ``words``."""
    text = str(exc)
    assert "\n" not in text and "Traceback" not in text, text
    for w in words:
        assert re.search(w, text), f"{w!r} not in {text!r}"


# what a user writes, and the words the message must hold (the argument, what was given, what was expected)
MISUSES = {
    # --- load_tree / bedtask_tree
    "substitutions a list": (lambda: load_tree(TREE, substitutions=["a", "b"]),
                             r"^substitutions: expected a mapping of node name", r"got list \['a', 'b'\]"),
    "substitutions a string": (lambda: load_tree(TREE, substitutions="GraspPull"),
                               r"^substitutions: expected a mapping", r"got str 'GraspPull'"),
    "substitutions a list of pairs": (lambda: load_tree(TREE, substitutions=[("GraspPull", "FAILURE")]),
                                      r"^substitutions: expected a mapping", r"got list"),
    "seed a float": (lambda: load_tree(TREE, seed=1.5), r"^seed: expected an integer >= 0", r"got float 1\.5"),
    "seed a string": (lambda: load_tree(TREE, seed="1"), r"^seed: expected an integer >= 0", r"got str '1'"),
    "seed negative": (lambda: load_tree(TREE, seed=-1), r"^seed: expected an integer >= 0", r"got int -1"),
    "seed a bool": (lambda: load_tree(TREE, seed=True), r"^seed: expected an integer >= 0", r"got bool True"),
    "strategy_params with an instance": (
        lambda: load_tree(TREE, strategy=_oracle(), strategy_params={"x": 1}),
        r"^strategy_params: ", r"strategy given by name", r"OracleStrategy", r"\{'x': 1\}"),
    "strategy_params a list": (lambda: load_tree(TREE, strategy="oracle", strategy_params=["a"]),
                               r"^strategy_params: expected a mapping", r"got list \['a'\]"),
    "strategy_params a string": (lambda: load_tree(TREE, strategy="oracle", strategy_params="ab"),
                                 r"^strategy_params: expected a mapping", r"got str 'ab'"),
    "strategy a number": (lambda: load_tree(TREE, strategy=3),
                          r"^strategy: expected a strategy name .* or a PickPointStrategy instance", r"got int 3"),
    "strategy a class": (lambda: load_tree(TREE, strategy=type(_oracle())),
                         r"^strategy: expected .* instance", r"the class OracleStrategy", r"OracleStrategy\(\)"),
    "source a number": (lambda: load_tree(3), r"^source: expected a task file's path or YAML text", r"got int 3"),
    "source None": (lambda: load_tree(None), r"^source: expected a task file's path", r"got None"),
    "files_base a number": (lambda: load_tree(TREE, driver={"observations": [{"depth": "x.png"}]}, files_base=3),
                            r"^files_base: expected a folder", r"got int 3"),
    # --- the stub's script, through load_tree or make_stub: a string (or other wrong type) where a number belongs
    "coverage entries strings": (lambda: load_tree(TREE, driver={"coverage": ["0.9"]}),
                                 r"coverage\[0\]: expected a number in \[0, 1\]", r"got str '0\.9'"),
    "a grasp's gain a string": (
        lambda: load_tree(TREE, driver={"outcomes": [{"outcome": "success", "gain": "0.2"}]}),
        r"outcomes\[0\]\.gain: expected a number in \[0, 1\]", r"got str '0\.2'"),
    "a grasp's coverage a string": (
        lambda: make_stub({"outcomes": ["miss", {"outcome": "success", "coverage": "0.95"}]}),
        r"outcomes\[1\]\.coverage: expected a number in \[0, 1\]", r"got str '0\.95'"),
    "action_timeout a string": (lambda: load_tree(TREE, driver={"action_timeout": "abc"}),
                                r"action_timeout: expected a positive number of robot seconds", r"got str 'abc'"),
    "action_timeout a numeric string": (lambda: make_stub({"action_timeout": "40"}),
                                        r"action_timeout: expected a positive number", r"got str '40'"),
    "robot_times a list": (lambda: load_tree(TREE, driver={"robot_times": [1, 2]}),
                           r"robot_times: expected a mapping of action \(move, grasp\)", r"got list \[1, 2\]"),
    "robot_times a string value": (lambda: make_stub({"robot_times": {"move": "32"}}),
                                   r"robot_times\.move: expected a positive number", r"got str '32'"),
    "image_size floats": (lambda: make_stub({"image_size": (640.7, 480.2)}),
                          r"image_size: expected \(width, height\) in whole pixels", r"got tuple \(640\.7, 480\.2\)"),
    "image_size strings": (lambda: make_stub({"image_size": ("640", "480")}),
                           r"image_size: expected \(width, height\)", r"got tuple \('640', '480'\)"),
    "fail_observe a string": (lambda: load_tree(TREE, driver={"fail_observe": "no"}),
                              r"fail_observe: expected true or false", r"got str 'no'"),
    "bed a string": (lambda: make_stub({"bed": "big"}), r"bed: expected a BedGeometry", r"got str 'big'"),
    "files_base in the script a number": (
        lambda: make_stub({"observations": [{"depth": "x.png"}], "files_base": 3}),
        r"files_base: expected a folder", r"got int 3"),
    # --- make_stub / bedtask_stub
    "make_stub script a list": (lambda: make_stub(["miss"]),
                                r"^script: expected a mapping of the stub's parameters", r"got list \['miss'\]"),
    "make_stub script a string": (lambda: make_stub("miss"), r"^script: expected a mapping", r"got str 'miss'"),
    "make_stub seed a float": (lambda: make_stub({}, seed=1.5), r"^seed: expected an integer >= 0",
                               r"got float 1\.5"),
    "make_stub seed a string": (lambda: make_stub({}, seed="a"), r"^seed: expected an integer", r"got str 'a'"),
    "make_stub unknown side": (lambda: make_stub({}, side="left"), r"^side: ", r"'left'", r"bottom, top"),
    "make_stub base a number": (lambda: make_stub({"observations": [{"depth": "x.png"}]}, base=3),
                                r"^base: expected a folder", r"got int 3"),
    # --- substitute
    "substitute rules a list": (lambda: substitute(load(PAPER_TREE).tree, ["a", "b"]),
                                r"^rules: expected a mapping of node name", r"got list \['a', 'b'\]"),
    "substitute tree a string": (lambda: substitute("x", {"GraspPull": "SUCCESS"}),
                                 r"^tree: expected a TreeNode", r"got str 'x'"),
    # --- TreeRun
    "tick n a string": (lambda: fresh().tick("3"), r"^tick\(n\): expected .*integer >= 0", r"got str '3'"),
    "tick n a float": (lambda: fresh().tick(1.5), r"^tick\(n\): expected", r"got float 1\.5"),
    "tick n negative": (lambda: fresh().tick(-1), r"^tick\(n\): expected .*>= 0", r"got int -1"),
    "tick_until max_ticks a string": (lambda: fresh().tick_until("SUCCESS", max_ticks="100"),
                                      r"^max_ticks: expected an integer >= 1", r"got str '100'"),
    "tick_until max_ticks 0": (lambda: fresh().tick_until("SUCCESS", max_ticks=0),
                               r"^max_ticks: expected an integer >= 1", r"got int 0"),
    "tick_until max_ticks a float": (lambda: fresh().tick_until("SUCCESS", max_ticks=1.5),
                                     r"^max_ticks: expected an integer >= 1", r"got float 1\.5"),
    "tick_until an unknown status": (lambda: fresh().tick_until("DONE"), r"^status: unknown status 'DONE'",
                                     r"SUCCESS, FAILURE, RUNNING"),
    "tick_until on None": (lambda: tick_until(None),
                           r"^tree: expected a TreeRun, a BehaviourTree or a behaviour", r"got None"),
    "tick_until on a string": (lambda: tick_until("tree"), r"^tree: expected a TreeRun", r"got str 'tree'"),
    "attempts of an unknown side": (lambda: fresh().attempts("left"), r"^side: ", r"'left'", r"bottom, top"),
    "attempt_records of side 3": (lambda: fresh().attempt_records(3), r"^side: ", r"3", r"bottom, top"),
    "covered of an unknown side": (lambda: fresh().covered("left"), r"^side: ", r"'left'"),
    "actions kinds a string": (lambda: ended().actions("move"),
                               r"^kinds: expected a list of action kinds", r"got str 'move'"),
    "actions an unknown kind": (lambda: ended().actions(("teleport",)),
                                r"^kinds: unknown action kind 'teleport'", r"grasp_pull"),
    "node an unknown name": (lambda: fresh().node("nope"), r"^name: no node named 'nope'", r"GraspPull"),
    "node a number": (lambda: fresh().node(3), r"^name: expected a node's name", r"got int 3"),
    "blackboard key a number": (lambda: fresh().blackboard(3), r"^key: expected a blackboard key",
                                r"got int 3"),
    # --- asserts
    "assert_actions an unknown kind": (lambda: assert_actions(ended(), ["teleport"]),
                                       r"^expected\[0\]: unknown action 'teleport'", r"grasp_pull"),
    "assert_actions a wrong side": (lambda: assert_actions(ended(), ["move left"]),
                                    r"^expected\[0\]: write 'move bottom\|top'", r"got 'move left'"),
    "assert_actions a number": (lambda: assert_actions(ended(), ["grasp_pull", 3]),
                                r"^expected\[1\]: expected an action", r"got int 3"),
    "assert_actions an empty word": (lambda: assert_actions(ended(), [""]),
                                     r"^expected\[0\]: unknown action ''"),
    "assert_actions a string": (lambda: assert_actions(ended(), "grasp_pull"),
                                r"^expected: expected a list of actions", r"got str 'grasp_pull'"),
    "assert_actions an empty list": (lambda: assert_actions(ended(), []),
                                     r"^expected: expected at least one action", r"got list \[\]"),
    "assert_actions on None": (lambda: assert_actions(None, ["grasp_pull"]),
                               r"^run: expected a TreeRun", r"got None"),
    "assert_actions before ticking": (lambda: assert_actions(fresh(), ["grasp_pull"]),
                                      r"^run: .*not been ticked", r"tick"),
    "assert_attempts before ticking": (lambda: assert_attempts(fresh(), "bottom", 0),
                                       r"^run: .*not been ticked", r"tick"),
    "assert_attempts an unknown side": (lambda: assert_attempts(ended(), "left", 1), r"^side: ", r"'left'"),
    "assert_attempts count a string": (lambda: assert_attempts(ended(), "bottom", "1"),
                                       r"^count: expected an integer >= 0", r"got str '1'"),
    "assert_attempts count negative": (lambda: assert_attempts(ended(), "bottom", -1),
                                       r"^count: expected an integer >= 0", r"got int -1"),
    "assert_attempts covered a string": (lambda: assert_attempts(ended(), "bottom", 1, covered="yes"),
                                         r"^covered: expected true, false or None", r"got str 'yes'"),
    "assert_attempts on None": (lambda: assert_attempts(None, "bottom", 1), r"^run: expected a TreeRun",
                                r"got None"),
    "assert_status on None": (lambda: assert_status(None, "SUCCESS"),
                              r"^node: expected a TreeRun, a BehaviourTree or a behaviour", r"got None"),
    "assert_status on a string": (lambda: assert_status("run", "SUCCESS"), r"^node: expected a TreeRun",
                                  r"got str 'run'"),
    "assert_status an unknown status": (lambda: assert_status(ended(), "DONE"),
                                        r"^status: unknown status 'DONE'"),
    "assert_blackboard on None": (lambda: assert_blackboard(None, "/bed/side", "top"),
                                  r"^run: expected a TreeRun", r"got None"),
    "assert_blackboard key a number": (lambda: assert_blackboard(ended(), 3, 1),
                                       r"^key: expected a blackboard key", r"got int 3"),
    # --- paper_tree, scenarios
    "paper_tree a number": (lambda: paper_tree(3), r"^name: expected a task file's name", r"got int 3"),
    "run_scenario a number": (lambda: run_scenario(3), r"^scenario: expected a Scenario or a scenario file",
                              r"got int 3"),
    "run_scenario None": (lambda: run_scenario(None), r"^scenario: expected a Scenario", r"got None"),
    "run_scenario tree a number": (
        lambda: run_scenario(paper_tree("scenarios/grasp_always_misses.yaml"), tree=3),
        r"^tree: expected a task file's path", r"got int 3"),
    "load_scenario a number": (lambda: load_scenario(3), r"^path: expected a scenario file's path",
                               r"got int 3"),
}


@pytest.mark.parametrize("name", list(MISUSES))
def test_a_misuse_is_one_config_error_naming_the_mistake(name):
    call, *words = MISUSES[name]
    with pytest.raises(ConfigError) as info:
        call()
    _check(info.value, *words)


def test_load_trees_misuses_name_their_step():
    with pytest.raises(SetupError) as info:
        load_tree(TREE, substitutions=["a", "b"])
    assert info.value.step == "substitute"
    with pytest.raises(SetupError) as info:
        load_tree(TREE, seed=1.5)
    assert info.value.step == "seed"
    with pytest.raises(SetupError) as info:
        load_tree(TREE, driver={"coverage": ["0.9"]})
    assert info.value.step == "driver"


def test_the_issues_example_message_word_for_word():
    with pytest.raises(ConfigError) as info:
        substitute(load(PAPER_TREE).tree, ["a", "b"])
    assert str(info.value) == "rules: expected a mapping of node name -> test double, got list ['a', 'b']"


# ---------------------------------------------------------------- lifecycle


def test_ticking_a_closed_run_is_an_error():
    run = fresh()
    run.tick(3)
    run.close()
    for tick in (run.tick_once, lambda: run.tick(2), lambda: run.tick_until("SUCCESS"),
                 lambda: tick_until(run, "SUCCESS")):
        with pytest.raises(NotLiveError) as info:
            tick()
        _check(info.value, r"closed", r"load_tree")
    assert isinstance(info.value, ConfigError) and isinstance(info.value, AssertionError)


def test_ticking_a_closed_run_after_another_was_built_leaves_the_live_one_alone():
    old = fresh()
    old.close()
    live = load_tree(TREE, strategy="oracle", driver={"coverage": [0.6, 0.95]})
    with pytest.raises(NotLiveError):
        old.tick_once()
    live.tick_until("SUCCESS")
    assert live.attempts("bottom") == 1 and old.ticks == 0


def test_a_closed_ended_run_says_closed():
    run = ended()
    run.close()
    with pytest.raises(NotLiveError, match="closed"):
        run.tick_once()


def test_a_detached_run_is_a_not_live_error_too():
    first = fresh()
    first.tick(2)
    load_tree(TREE, strategy="oracle")
    with pytest.raises(NotLiveError, match="no longer owns the blackboard") as info:
        first.tick_once()
    assert isinstance(info.value, ConfigError) and isinstance(info.value, AssertionError)


def test_closing_and_stopping_twice_are_harmless_and_a_closed_run_still_answers():
    run = fresh()
    run.tick(5)
    run.close()
    run.close()
    run.stop()
    calls = list(run.driver.calls)
    run.stop()
    assert run.driver.calls == calls  # stop on a closed run does nothing
    assert run.attempts("bottom") >= 0 and run.actions()  # inspecting it still works


# ---------------------------------------------------------------- the pytest fixtures


def test_bedtask_tree_names_an_unknown_keyword(bedtask_tree):
    with pytest.raises(ConfigError) as info:
        bedtask_tree(TREE, substitution={"GraspPull": "FAILURE"})
    _check(info.value, r"^bedtask_tree: unknown argument 'substitution'", r"did you mean 'substitutions'")


def test_bedtask_stub_takes_the_script_checks(bedtask_stub):
    with pytest.raises(ConfigError) as info:
        bedtask_stub(coverage=["0.9"])
    _check(info.value, r"coverage\[0\]: expected a number in \[0, 1\]", r"got str '0\.9'")
    with pytest.raises(ConfigError) as info:
        bedtask_stub(seed=1.5)
    _check(info.value, r"^seed: expected an integer >= 0")


def test_a_scenarios_driver_script_is_checked_at_its_line(tmp_path):
    from bedtask.trees import TreeError

    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"version: 1\ntree: {TREE}\ndriver:\n  coverage: ['0.9']\nexpect: {{status: SUCCESS}}\n")
    with pytest.raises(TreeError) as info:
        run_scenario(scenario)
    _check(info.value, r"s\.yaml:4: driver: ", r"coverage\[0\]: expected a number", r"got str '0\.9'")


# ---------------------------------------------------------------- valid uses, unchanged


def test_valid_uses_still_work(bedtask_stub):
    import numpy as np

    d = bedtask_stub(coverage=0.8, seed=np.int64(2), side="top", image_size=(160, 120), action_timeout=40,
                     robot_times={"move": 10, "grasp": 5.5}, fail_observe=False,
                     outcomes=[{"outcome": "success", "gain": 0.1}, {"outcome": "success", "coverage": 1}])
    assert d.coverage == 0.8 and d.side.value == "top"
    run = load_tree(TREE, strategy=_oracle(), seed=3, substitutions={}, driver={"coverage": [0.6, 0.95]})
    run.tick(0)
    assert run.tick_until("SUCCESS", max_ticks=1000) > 0
    assert_actions(run, ("move bottom", "move top"))
    assert run.actions(["move"]) == ["move bottom", "move top"] and run.actions({"grasp_pull"})
    assert_attempts(run, "bottom", 1, covered=True)
    run.close()
    run = load_tree(TREE, strategy="random", strategy_params={}, substitutions={"GraspPull": "FAILURE"})
    run.tick_until("SUCCESS")
    assert run.attempts("top") == 4


def test_list_likes_and_whole_numbers_in_a_script_still_work():
    import numpy as np

    d = make_stub({"coverage": np.array([0.5, 0.9]), "image_size": np.array([160, 120]), "fail_observe": 0})
    assert d.coverage == 0.5 and d.image_size == (160, 120) and d.fail_observe is False
    assert make_stub({"image_size": [160.0, 120.0]}).image_size == (160, 120)


def test_tick_until_on_a_closed_ended_run_still_only_checks_its_status():
    run = ended()
    run.close()
    assert run.tick_until("SUCCESS") == 0
    with pytest.raises(AssertionError, match="expected FAILURE"):
        run.tick_until("FAILURE")
