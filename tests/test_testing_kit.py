"""bedtask.testing: the scripted stub, TreeRun and tick_until, node substitution, scenarios and `bedtask test`,
the pytest plugin in a user's own repository."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from py_trees.common import Status

from bedtask.cli import main
from bedtask.errors import ConfigError
from bedtask.imageio import save_depth, save_rgb
from bedtask.testing import (
    PAPER_TREE,
    TreeRun,
    assert_actions,
    assert_attempts,
    assert_blackboard,
    assert_status,
    load_scenario,
    load_tree,
    make_stub,
    run_scenario,
    tick_until,
)
from bedtask.trees import TreeError

ROOT = Path(__file__).resolve().parent.parent
TREE = str(PAPER_TREE)
SCENARIOS = sorted((ROOT / "trees" / "scenarios").glob("*.yaml"))

ONE_SIDE = """
version: 1
tree:
  type: Retry
  name: Up to 3
  num_failures: 3
  child:
    type: RecordAttempt
    name: Attempt
    child:
      type: Sequence
      children:
        - {type: Perceive}
        - {type: SelectPickPoint}
        - {type: GraspPull}
        - {type: CheckCoverage, checker: image, threshold: 0.9}
"""


@pytest.fixture(autouse=True)
def _clean(bedtask_blackboard):
    yield


# ---------------------------------------------------------------- the scripted stub


def test_a_grasp_script_with_gains_and_coverages():
    d = make_stub({"outcomes": [{"outcome": "success", "gain": 0.15}, "miss", {"outcome": "success",
                                                                                "coverage": 0.97}],
                   "coverage": [0.5]})
    from bedtask.errors import GraspMissed
    from bedtask.manipulator import wait

    pick, goal = d.blanket_corner(), d.blanket_corner() + [0.05, -0.02, 0.0]
    wait(d.start_grasp_pull(pick, goal))
    assert d.coverage == pytest.approx(0.65)
    with pytest.raises(GraspMissed):
        wait(d.start_grasp_pull(d.blanket_corner(), goal))
    wait(d.start_grasp_pull(d.blanket_corner(), goal))
    assert d.coverage == pytest.approx(0.97) and d.outcomes_drawn == ["success", "miss", "success"]


@pytest.mark.parametrize("script, match", [
    ({"moves": ["teleport"]}, "unknown moves outcome 'teleport'"),
    ({"outcomes": [{"outcome": "miss", "gain": 0.1}]}, "only a success changes the coverage"),
    ({"outcomes": [{"outcome": "success", "gain": 2}]}, "gain must be a fraction"),
    ({"outcomes": [{"outcome": "success", "speed": 2}]}, "has no key 'speed'"),
    ({"observations": ["blurry"]}, "unknown observation 'blurry'"),
    ({"observations": [{"depth": "nowhere.png"}]}, "observation depth image nowhere.png"),
    ({"observations": [{"corner": "visible"}]}, "can only be 'hidden'"),
    ({"observations": []}, "at least one frame"),
])
def test_bad_scripts_are_one_line_config_errors(script, match):
    with pytest.raises(ConfigError, match=match):
        make_stub(script)


def test_a_saved_image_pair_is_the_head_cameras_frame(tmp_path, monkeypatch):
    depth = np.full((120, 160), 1.25, np.float32)
    rgb = np.zeros((120, 160, 3), np.uint8)
    rgb[..., 0] = 200
    save_depth(tmp_path / "d.png", depth)
    save_rgb(tmp_path / "c.png", rgb)
    d = make_stub({"observations": [{"rgb": "c.png", "depth": "d.png"}, "synthetic"]}, base=tmp_path)
    first = d.observe()
    assert first.depth.shape == (120, 160) and np.allclose(first.depth, 1.25) and first.rgb[0, 0, 0] == 200
    assert first.intrinsics.width == 160 and first.intrinsics.height == 120
    assert np.isnan(first.info["corner_uv"]).all()  # the stub knows no corner in a saved frame
    assert d.observe().depth.shape == (480, 640)  # the script's next entry: the synthetic frame
    monkeypatch.chdir(tmp_path)  # from Python, relative paths start at the working folder
    run = load_tree(TREE, driver={"observations": [{"rgb": "c.png", "depth": "d.png"}]}, strategy="oracle")
    assert run.driver.observe().depth.shape == (120, 160)


def test_a_timeout_move_fails_by_its_time_limit_and_stops_the_base():
    from bedtask.errors import DriverTimeout
    from bedtask.manipulator import wait

    d = make_stub({"moves": ["timeout"], "action_timeout": 40})
    with pytest.raises(DriverTimeout, match="within 40.0 s"):
        wait(d.start_move_to_side("top"))
    assert d.calls[-1] == ("cancel", "move_to_side") and d.side is None


def test_the_same_script_gives_the_same_run():
    script = {"outcomes": ["slip", "miss", {"outcome": "success", "gain": 0.2}], "coverage": [0.55]}
    runs = []
    for _ in range(2):
        run = load_tree(TREE, driver=script, strategy="analytic")
        run.tick_until()
        runs.append((run.driver.calls, run.attempt_records(), run.ticks))
        run.close()
    assert runs[0][0] == runs[1][0] and runs[0][2] == runs[1][2]
    strip = [{k: v for k, v in a.items() if k != "wall_time"} for a in runs[0][1]]
    assert strip == [{k: v for k, v in a.items() if k != "wall_time"} for a in runs[1][1]]


def test_the_image_checker_can_read_the_stubs_frames():
    run = load_tree(TREE, driver={"coverage": [0.6, 0.95]}, strategy="oracle")
    run.tick_until("SUCCESS")
    check = run.attempt_records("bottom")[0]["check"]
    assert check["checker"] == "image" and check["passed"] and check["value"] == pytest.approx(0.95, abs=0.03)
    assert run.covered("bottom") and run.covered("top")


# ---------------------------------------------------------------- TreeRun, tick_until, assertions


def test_a_tree_from_yaml_text_with_a_users_strategy_instance():
    from bedtask.pickpoints import PickPointResult, PickPointStrategy

    class Centre(PickPointStrategy):
        def propose(self, obs, side):
            u, v = obs.info["corner_uv"]
            return PickPointResult.found(u, v)

    run = load_tree(ONE_SIDE, strategy=Centre(), driver={"outcomes": ["miss", "success"], "coverage": [0.6, 1.0]})
    assert run.tick_until("SUCCESS") == run.ticks
    assert_attempts(run, "bottom", 2, covered=True)
    assert_actions(run, ["grasp_pull", "grasp_pull"])
    assert_status(run, "SUCCESS")
    with pytest.raises(AssertionError, match=r"1 attempt\(s\)|2 attempt\(s\) on the bottom side, expected 1"):
        assert_attempts(run, "bottom", 1)
    with pytest.raises(AssertionError, match=r"action 2 was 'grasp_pull', expected 'release'"):
        assert_actions(run, ["grasp_pull", "release"])


def test_tick_until_names_what_went_wrong():
    run = load_tree(ONE_SIDE, driver={"outcomes": ["miss"]}, strategy="oracle")
    with pytest.raises(AssertionError, match=r"ended FAILURE at tick \d+, expected SUCCESS .*grasp_missed"):
        run.tick_until("SUCCESS")
    run = load_tree(ONE_SIDE, driver={"outcomes": ["timeout"]}, strategy="oracle")
    with pytest.raises(AssertionError, match=r"still RUNNING after 3 ticks \(GraspPull"):
        tick_until(run, "SUCCESS", max_ticks=3)


def test_the_blackboard_and_call_ticks():
    run = load_tree(TREE, driver={"coverage": [0.6, 0.95]}, strategy="oracle")
    run.tick_until("SUCCESS")
    assert_blackboard(run, "/bed/side", "top")
    with pytest.raises(AssertionError, match="blackboard /bed/side is 'top', expected 'bottom'"):
        assert_blackboard(run, "/bed/side", "bottom")
    ticks = dict((a, t) for a, t in run.action_ticks() if a.startswith("move"))
    assert 0 < ticks["move bottom"] < ticks["move top"] <= run.ticks
    with pytest.raises(KeyError, match="is not set"):
        run.blackboard("/bed/nothing")


# ---------------------------------------------------------------- substitution


def test_substitution_forms_replace_nodes_by_name_type_or_path():
    run = load_tree(TREE, driver={"coverage": [0.6]}, strategy="oracle",
                    substitutions={"CheckCoverage": {"statuses": ["FAILURE", "SUCCESS"], "eventually": "SUCCESS"}})
    run.tick_until("SUCCESS")
    assert run.attempts("bottom") == 2 and run.attempts("top") == 2
    run = load_tree(TREE, strategy="oracle", substitutions={"Make the bed/Make the top side": "FAILURE"})
    run.tick_until("FAILURE")
    assert "move top" not in run.actions()
    run = load_tree(TREE, strategy="oracle", driver={"coverage": [0.6, 0.95]},
                    substitutions={"Move to the * side": {"running": 5, "then": "SUCCESS"}})
    run.tick_until("SUCCESS")
    assert "move top" not in run.actions() and run.node("Move to the top side").status == Status.SUCCESS


def test_a_substitution_that_matches_nothing_is_an_error():
    with pytest.raises(ConfigError, match="'GrapsPull' matches no node of the tree"):
        load_tree(TREE, substitutions={"GrapsPull": "SUCCESS"})
    with pytest.raises(ConfigError, match="unknown status 'SUCESS'"):
        load_tree(TREE, substitutions={"GraspPull": "SUCESS"})


# ---------------------------------------------------------------- scenarios


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_the_shipped_scenarios_pass(path):
    result = run_scenario(path)
    assert result.passed, result.message


def _mutations(sc):
    """For each expectation of a scenario, a changed value that cannot hold."""
    for e in sc.expect:
        if e.what == "status":
            yield e, Status.FAILURE if e.value == Status.SUCCESS else Status.SUCCESS
        elif e.what.startswith("attempts."):
            yield e, e.value + 1
        elif e.what.startswith("covered."):
            yield e, not e.value
        elif e.what == "actions":
            yield e, [*e.value, "release"]
        else:
            yield e, "something else"


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_each_shipped_scenario_fails_clearly_when_an_expectation_changes(path):
    sc = load_scenario(path)
    for e, wrong in _mutations(sc):
        original = e.value
        e.value = wrong
        result = run_scenario(sc)
        e.value = original
        assert not result.passed, f"{e.what} = {wrong!r} still passed"
        assert result.message.startswith(f"{sc.path}:{e.line}: expect.{e.what} failed at tick {result.tick}:")
        assert 0 < result.tick <= result.ticks


def test_an_expectation_fails_at_the_tick_it_goes_wrong():
    sc = load_scenario(ROOT / "trees" / "scenarios" / "grasp_always_misses.yaml")
    whole = run_scenario(sc)
    e = next(e for e in sc.expect if e.what == "attempts.bottom")
    e.value = 1
    early = run_scenario(sc)
    assert not early.passed and "attempt 2 ended" in early.message
    assert early.tick == early.ticks < whole.ticks / 2  # stopped when the second attempt ended, not at the end


def test_bad_scenarios_get_one_line_with_file_and_line(tmp_path):
    cases = {
        "version: 1\nexpect:\n  status: SUCESS\n": ":3: expect.status: unknown status 'SUCESS'",
        "version: 1\nexpect:\n  attempts: {left: 1}\n": ":3: expect.attempts: unknown side 'left'",
        "version: 1\nexpect:\n  colour: red\n": ":3: unknown expectation 'colour'",
        "version: 1\ndriver: {outcomes: [explode]}\nexpect: {status: SUCCESS}\n": ":2: driver: stub driver: unknown",
        "version: 1\nsubstitute: {Nope: SUCCESS}\nexpect: {status: SUCCESS}\n": ":2: substitution 'Nope' matches",
        "version: 1\nspeed: 3\nexpect: {status: SUCCESS}\n": ":2: unknown scenario key 'speed'",
        "version: 1\ndriver: {outcomes: [miss]}\n": ":1: a scenario needs 'expect:'",
    }
    for i, (text, want) in enumerate(cases.items()):
        f = tmp_path / f"s{i}.yaml"
        f.write_text(text)
        with pytest.raises(TreeError) as info:
            run_scenario(f, tree=TREE)
        assert str(info.value).startswith(str(f) + want), str(info.value)
        assert "\n" not in str(info.value)


def test_bedtask_test_exit_status_and_output(tmp_path, capsys):
    assert main(["test", TREE, "--scenario", *map(str, SCENARIOS)]) == 0
    out = capsys.readouterr().out
    assert f"{len(SCENARIOS)} passed, 0 failed" in out
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("version: 1\ndriver: {outcomes: [miss]}\nexpect:\n  covered: {bottom: true}\n")
    assert main(["test", TREE, "--scenario", str(wrong)]) == 1
    out = capsys.readouterr().out
    assert f"FAIL  wrong: {wrong}:4: expect.covered.bottom failed at tick" in out and "0 passed, 1 failed" in out
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nexpect: {status: MAYBE}\n")
    assert main(["test", TREE, "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown status 'MAYBE'" in err
    assert main(["test", "--scenario", str(wrong)]) == 2  # no tree: neither on the command line nor in the file
    assert "no tree" in capsys.readouterr().err


# ---------------------------------------------------------------- a user's own repository


USER_STRATEGY = '''
import numpy as np

from bedtask.pickpoints import PickPointResult, PickPointStrategy


class BottomRightStrategy(PickPointStrategy):
    name = "bottom-right"

    def propose(self, obs, side):
        blanket = np.all(obs.rgb > 200, axis=-1) & (obs.depth > 0)
        if not blanket.any():
            return PickPointResult.none("no blanket in view")
        v, u = np.nonzero(blanket)
        k = np.argmax(u + v){broken}
        return PickPointResult.found(float(u[k]), float(v[k]))
'''

USER_TEST = '''
from my_strategies import BottomRightStrategy

from bedtask.testing import PAPER_TREE, assert_attempts


def test_slip_then_land_covers_the_side_in_two_attempts(bedtask_tree):
    run = bedtask_tree(PAPER_TREE, strategy=BottomRightStrategy(),
                       driver={{"outcomes": ["slip", "success"], "coverage": [0.6, 0.95]}})
    run.tick_until("SUCCESS")
    assert_attempts(run, "bottom", 2, covered=True)


def test_the_pick_point_is_on_the_blanket(bedtask_stub):
    obs = bedtask_stub().observe()
    result = BottomRightStrategy().select(obs, "bottom")
    assert result.ok and obs.rgb[int(result.point.v), int(result.point.u)].min() > 200
'''


def _user_repo(root: Path, broken: str = "") -> Path:
    root.mkdir()
    (root / "my_strategies.py").write_text(USER_STRATEGY.replace("{broken}", broken))
    (root / "test_my_strategies.py").write_text(USER_TEST.replace("{{", "{").replace("}}", "}"))
    return root


def _pytest(folder: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(folder)],
                          cwd=folder, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_a_users_repository_tests_its_strategy_with_the_installed_plugin(tmp_path):
    good = _pytest(_user_repo(tmp_path / "good"))
    assert good.returncode == 0 and "2 passed" in good.stdout, good.stdout + good.stderr
    broken = _pytest(_user_repo(tmp_path / "broken", broken="\n        u = u - 600"))  # a bug: off the blanket
    assert broken.returncode == 1 and "failed" in broken.stdout, broken.stdout + broken.stderr


def test_the_plugin_is_registered_by_the_installed_package():
    from importlib.metadata import entry_points

    names = {ep.name: ep.value for ep in entry_points(group="pytest11")}
    assert names.get("bedtask") == "bedtask.testing.plugin"


def test_the_scenario_text_in_this_files_docstring_is_a_valid_scenario(tmp_path):
    from bedtask.testing import scenario

    doc = scenario.__doc__
    text = textwrap.dedent(doc[doc.index("    version: 1"):doc.index("``actions`` is compared")])
    f = tmp_path / "s.yaml"
    f.write_text(text.replace("tree: ../bed_making.yaml", f"tree: {TREE}"))
    result = run_scenario(f)
    assert result.passed, result.message


# ---------------------------------------------------------------- one live run, ended runs


def test_an_ended_run_is_not_ticked_again():
    run = load_tree(TREE, driver={"coverage": [0.6, 0.95]}, strategy="oracle")
    n = run.tick_until("SUCCESS")
    assert run.tick_until("SUCCESS") == 0 and run.ticks == n
    with pytest.raises(AssertionError, match=rf"ended SUCCESS at tick {n}, expected FAILURE"):
        run.tick_until("FAILURE")
    with pytest.raises(AssertionError, match=rf"the run has ended \(SUCCESS at tick {n}\)"):
        run.tick_once()


def test_a_second_run_detaches_the_first_which_keeps_its_values():
    first = load_tree(TREE, driver={"outcomes": ["miss"]}, strategy="oracle")
    first.tick(3)
    second = load_tree(TREE, driver={"coverage": [0.6, 0.95]}, strategy="oracle")
    with pytest.raises(AssertionError, match="no longer owns the blackboard"):
        first.tick_once()
    second.tick_until("SUCCESS")
    assert second.attempts("bottom") == 1
    one = run_scenario(SCENARIOS_BY_NAME["grasp_always_misses"])
    two = run_scenario(SCENARIOS_BY_NAME["side_covered_first_attempt"])
    assert one.run.attempts("bottom") == 4 and two.run.attempts("bottom") == 1  # each kept its own
    import py_trees

    from bedtask.run import ATTEMPTS_KEY

    assert ATTEMPTS_KEY not in py_trees.blackboard.Blackboard.storage  # run_scenario leaves it clean
    assert isinstance(two.run, TreeRun)


def test_the_task_files_own_stub_settings_are_used(tmp_path):
    f = tmp_path / "t.yaml"
    stub = "  driver: stub\n  drivers: {stub: {outcomes: [miss]}}\n"
    f.write_text(Path(TREE).read_text().replace("  driver: sim-hsr\n", stub))
    run = load_tree(f, strategy="oracle")
    run.tick_until()
    assert run.attempts("bottom") == 4 and run.attempt_records("bottom")[0]["failure_reason"] == "grasp_missed"
    run = load_tree(f, strategy="oracle", driver={"outcomes": ["success"], "coverage": [0.6, 0.95]})
    run.tick_until()
    assert run.attempts("bottom") == 1  # the test's script wins


SCENARIOS_BY_NAME = {p.stem: p for p in SCENARIOS}


@pytest.mark.parametrize("text, want", [
    ("version: 1\nstrategy: oracle\ndriver: {outcome: [miss]}\nexpect: {status: SUCCESS}\n",
     ":3: driver: driver 'stub' has no parameter 'outcome'"),
    ("version: 1\nsubstitute:\n  Perceive: SUCCESS\n  GraspPull: SUCESS\nexpect: {status: SUCCESS}\n",
     ":4: substitution 'GraspPull': unknown status 'SUCESS'"),
    ("version: 1\nsubstitute:\n  Make the bed: SUCCESS\n  GraspPull: FAILURE\nexpect: {status: SUCCESS}\n",
     ":4: substitution 'GraspPull' matches only nodes under a node that rule 'Make the bed' replaced"),
    ("version: 1\ntree: missing.yaml\nexpect: {status: SUCCESS}\n", ":2: tree: no such task file"),
    ("version: 1\nmax_ticks: 3\nexpect: {status: SUCCESS}\n", None),
    ("version: 1\nrun: {driver: stub}\ntree: {type: Success}\n", ":1: this is a task file, not a scenario"),
    ("version: 1\nexpect: {status: RUNNING}\n", ":2: expect.status: a tree ends SUCCESS or FAILURE"),
    ("version: 1\nexpect:\n  actions: [move bottom, grasp]\n", ":3: expect.actions: unknown action 'grasp'"),
    ("version: 1\nexpect:\n  actions: [move]\n", ":3: expect.actions: write 'move bottom|top', got 'move'"),
    ("version: 1\nexpect:\n  actions: []\n", ":3: expect.actions must list at least one action"),
    ("version: 1\nexpect:\n  failure: {nod: GraspPull}\n", ":3: expect.failure: /bed/failure has no field 'nod'"),
    ("version: 1\ndriver: {observations: [{depth: gone.png}]}\nexpect: {status: SUCCESS}\n",
     ":2: driver: stub driver: observation depth image"),
])
def test_scenario_problems_name_the_scenario_line(tmp_path, text, want, capfd):
    f = tmp_path / "s.yaml"
    f.write_text(text)
    tree = None if "tree:" in text else TREE
    if want is None:  # out of ticks: a failed result pointing at max_ticks
        result = run_scenario(f, tree=tree)
        assert not result.passed and result.message.startswith(f"{f}:2: max_ticks: Make the bed still RUNNING")
        return
    with pytest.raises(TreeError) as info:
        run_scenario(f, tree=tree)
    assert str(info.value).startswith(str(f) + want), str(info.value)
    assert "\n" not in str(info.value) and capfd.readouterr().err == ""  # nothing else printed (OpenCV)


def test_an_unset_blackboard_key_says_so(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("version: 1\nexpect:\n  blackboard: {/bed/sidee: top}\n")
    result = run_scenario(f, tree=TREE)
    assert not result.passed and "/bed/sidee is not set (keys this tree writes: " in result.message
