"""``bedtask causes`` and the simulation's settings as mappings: the same seeds paired, a factor that changes
nothing has an interval holding 0 and one that matters moves the figure, the mappings reach the simulation (an
unknown field is one line) and no mapping leaves the default simulation as it was."""

from __future__ import annotations

import json

import pytest

from bedtask.calibrate import FACTORS, Arm, Causes, driver_params, factor, paired_interval
from bedtask.calibrate.causes import markdown
from bedtask.calibrate.factors import parse_factors
from bedtask.cli import main
from bedtask.errors import ConfigError

pytest.importorskip("scipy")


def _rows(seeds, coverage, grasps=3):
    return [{"seed": s, "status": "success", "coverage_end": coverage(s), "grasps": grasps, "attempts": []}
            for s in seeds]


class FakeRunner:
    """Rows of a made-up simulation: end coverage varies by seed; ``grasp.stop_force`` lowers it by 0.01 per
    newton below 9; ``physics.sheet_friction`` changes nothing.  Records the seeds each arm ran."""

    def __init__(self):
        self.calls: list[tuple[Arm, list[int]]] = []

    def __call__(self, arm, seed, rollouts):
        seeds = list(range(seed, seed + rollouts))
        self.calls.append((arm, seeds))
        drop = 0.01 * (9 - arm.values.get("grasp.stop_force", 9))
        return _rows(seeds, lambda s: 0.6 + 0.03 * (s % 5) - drop)


def test_every_arm_runs_the_same_seeds_and_the_effects_are_paired():
    runner = FakeRunner()
    study = Causes(parse_factors(["stop_force=6", "sheet_friction=0.7"]), ["hsr", "fetch"], ["oracle"], 10, 6,
                   runner)
    study.run()
    assert {tuple(s) for _, s in runner.calls} == {tuple(range(10, 16))}
    assert len(runner.calls) == 2 * 3  # the default arm and one per level, per robot
    by = {(lv.factor, lv.robot): lv.effects for lv in study.levels}
    # the seed-to-seed spread (±6 pp) cancels in the pairs: the effect is exactly -3 pp
    stop = by[("stop_force", "hsr")]["coverage_end"]
    assert stop.n == 6 and stop.mean == pytest.approx(-3.0) and stop.high < 0 and stop.moves
    same = by[("sheet_friction", "fetch")]["coverage_end"]
    assert same.mean == 0 and same.low <= 0 <= same.high and not same.moves
    doc = study.to_json("bedtask causes --factor stop_force=6")
    assert doc["seeds"] == list(range(10, 16)) and doc["command"].startswith("bedtask causes")
    assert "| hsr | oracle | `stop_force` | 6 | 6 |" in markdown(study, "cmd")


def test_a_noisy_factor_that_changes_nothing_on_average_has_an_interval_holding_zero():
    a = {s: 0.5 + (0.02 if s % 2 else -0.02) for s in range(8)}
    b = {s: 0.5 for s in range(8)}
    e = paired_interval(a, b, 100)
    assert e.mean == pytest.approx(0) and e.low < 0 < e.high
    # a faulted rollout (None) leaves its seed out of the pairs
    e = paired_interval({**a, 3: None}, b, 100)
    assert e.n == 7


def test_bad_factors_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown factor 'friction'"):
        parse_factors(["friction=1"])
    with pytest.raises(ConfigError, match="is its default"):
        parse_factors(["stop_force=9"])
    with pytest.raises(ConfigError, match="no default levels"):
        parse_factors(["grasp.miss_prob"])
    assert parse_factors(["grasp.miss_prob=0,0.1"])[0][1] == (0, 0.1)
    every = parse_factors(["stop_force=5", "all"])
    assert [f.name for f, _ in every][0] == "stop_force" and every[0][1] == (5,)
    assert {f.name for f, _ in every} == set(FACTORS) and all(levels for _, levels in every)


def test_driver_params_are_plain_nested_mappings_over_the_files():
    assert driver_params({"physics.sheet_friction": 0.7, "max_tosses": 5}, {"physics": {"dt": 0.02}}) == {
        "physics": {"dt": 0.02, "sheet_friction": 0.7}, "max_tosses": 5}
    assert factor("blanket_mass").path == "material.mass"


@pytest.mark.parametrize("argv, words", [
    (["--factor", "stop_force=6", "--robots", "hsr,pr2"], "--robots: unknown 'pr2'"),
    ([], "give the factors to vary"),
    (["--factor", "stop_force=6", "--factor", "stop_force=7"], "given twice"),
    (["--factor", "stop_force=6,", "--rollouts", "2"], "has an empty level"),
    (["--factor", "stop_force=6", "--rollouts", "0"], "--rollouts must be at least 1"),
    (["--factor", "stop_force=6", "--tree", "nowhere.yaml"], "--tree nowhere.yaml: no such file"),
])
def test_causes_command_refuses_bad_input_in_one_line(argv, words, capsys, tmp_path):
    assert main(["causes", *argv, "--out", str(tmp_path / "causes")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "causes").exists()


def test_a_tree_factor_sets_the_parameter_of_every_node_of_its_type():
    from bedtask.calibrate.factors import set_tree_params
    from bedtask.testing import PAPER_TREE
    from bedtask.trees import load

    task = load(PAPER_TREE)
    assert driver_params({"tree.GraspPull.beyond": 0.08, "grasp.stop_force": 6}) == {"grasp": {"stop_force": 6}}
    set_tree_params(task, {factor("pull_beyond").path: 0.08})
    pulls = [n for n in task.tree.walk() if n.type.name == "GraspPull"]
    assert len(pulls) == 2 and all(n.params["beyond"] == 0.08 for n in pulls)  # both sides' sub-trees
    assert task.build() is not None
    with pytest.raises(ConfigError, match="has no Teleport node"):
        set_tree_params(task, {"tree.Teleport.x": 1})
    with pytest.raises(ConfigError, match="tree.GraspPull.beyond: 5"):
        set_tree_params(task, {"tree.GraspPull.beyond": 5})


# -- the simulation's side (needs MuJoCo) --------------------------------------------------------------------

def test_mappings_reach_the_simulated_robot():
    pytest.importorskip("mujoco")
    from bedtask.registry import make_driver

    robot = make_driver("sim-hsr", physics={"sheet_friction": 0.7, "head_pin": "corners"}, grasp={"stop_force": 6},
                        material={"mass": 0.5}, robot={"camera_height": 1.25}, blanket="yb")
    try:
        assert robot.world.physics.sheet_friction == 0.7 and robot.world.grasp.stop_force == 6.0
        assert robot.world.blanket.name == "yb" and robot.world.blanket.mass == 0.5
        assert robot.spec.camera_height == 1.25 and robot.spec.camera_standoff == 0.60
        assert int(robot.world.pinned.sum()) == 2  # the two head corners only
        assert robot.world.physics.dt == 0.02  # the fields not given keep their defaults
    finally:
        robot.close()


def test_every_listed_factor_reaches_the_simulation_at_its_levels():
    pytest.importorskip("mujoco")
    from bedtask.registry import make_driver

    for f in FACTORS.values():
        if f.path.startswith("tree."):
            continue
        level = f.levels[-1]
        robot = make_driver("sim-fetch", **driver_params({f.path: level}))
        try:
            section, _, field = f.path.rpartition(".")
            where = {"physics": robot.world.physics, "grasp": robot.world.grasp, "material": robot.world.blanket,
                     "robot": robot.spec, "": robot}[section]
            assert getattr(where, field) == level, f.name
        finally:
            robot.close()


@pytest.mark.parametrize("params, words", [
    ({"physics": {"sheet_fricton": 0.7}}, "PhysicsConfig has no field 'sheet_fricton'"),
    ({"grasp": {"stop_force": "high"}}, "grasp.stop_force: 'high' is not of the kind"),
    ({"physics": {"head_pin": "none"}}, "head_pin must be one of row, corners"),
    ({"robot": {"name": "pr2"}}, "RobotSpec has no field 'name'"),
    ({"material": {"name": "teal"}}, "BlanketPreset has no field 'name'"),
    ({"grasp": 3}, "'grasp' must be a mapping"),
])
def test_an_unknown_field_is_one_line(params, words):
    pytest.importorskip("mujoco")
    from bedtask.registry import make_driver

    with pytest.raises(ConfigError, match=words) as info:
        make_driver("sim-fetch", **params)
    assert "\n" not in str(info.value)


def _default_and_empty(reset: bool):
    import numpy as np

    from bedtask.registry import make_driver
    from bedtask_drivers.sim.scene import scene_xml

    states = []
    for params in ({}, {"physics": {}, "grasp": {}, "sensor": {}, "material": {}, "robot": {}}):
        robot = make_driver("sim-hsr", **params)
        try:
            w = robot.world
            state = [scene_xml(w.blanket, w.bed, w.physics, w.width, w.height), w.physics, w.grasp, w.blanket,
                     robot.spec, robot.sensor]
            if reset:
                robot.reset(seed=3)
                state += [w.vertices(), robot.camera_pose.position]
            states.append(state)
        finally:
            robot.close()
    a, b = states
    assert a[:6] == b[:6] and all(np.array_equal(x, y) for x, y in zip(a[6:], b[6:], strict=True))
    return a


def test_empty_mappings_build_the_default_simulation():
    pytest.importorskip("mujoco")
    xml = _default_and_empty(reset=False)[0]
    assert '<pin gridrange="0 0 0 18"/>' in xml  # the head row, as before head_pin


@pytest.mark.slow
def test_empty_mappings_toss_the_default_blanket_bit_for_bit():
    pytest.importorskip("mujoco")
    _default_and_empty(reset=True)


@pytest.mark.slow
def test_a_small_real_study_pairs_seeds_and_records_its_settings(tmp_path, short_trees):
    pytest.importorskip("mujoco")
    out = tmp_path / "causes"
    argv = ["causes", "--factor", "slip_prob=0.0", "--robots", "hsr", "--methods", "oracle", "--rollouts", "1",
            "--seed", "4", "--tree", str(short_trees / "bed_making.yaml"), "--workers", "1", "--quiet",
            "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "causes.json").read_text())
    assert doc["seeds"] == [4] and doc["effects"][0]["coverage_end"]["n"] == 1
    assert doc["command"].startswith("bedtask causes --factor slip_prob=0.0 --robots hsr --blanket white --out ")
    assert "--rollouts 1 --seed 4 --methods oracle --check net --tree " in doc["command"]
    runs = out / "runs" / "hsr" / "oracle" / "white"
    default, varied = (json.loads((runs / d / "run.json").read_text()) for d in ("default", "grasp.slip_prob=0"))
    assert default["driver_params"] == {} and varied["driver_params"] == {"grasp": {"slip_prob": 0.0}}
    seeds = [[json.loads(line)["seed"] for line in (runs / d / "results.jsonl").read_text().splitlines()]
             for d in ("default", "grasp.slip_prob=0")]
    assert seeds == [[4], [4]]
    before = (runs / "default" / "results.jsonl").stat().st_mtime_ns
    assert main(argv) == 0  # resumed: nothing runs again
    assert (runs / "default" / "results.jsonl").stat().st_mtime_ns == before
    figures = tmp_path / "figures" / "causes.json"  # the tables as a figures file the docs include
    assert main([*argv, "--figures", str(figures)]) == 0
    doc = json.loads(figures.read_text())
    assert "| hsr | oracle | `slip_prob` |" in doc["figures"]["effects"]["text"]
    assert "| hsr | oracle | 1 |" in doc["figures"]["defaults"]["text"]
    assert doc["meta"]["made_by"].startswith("bedtask causes --factor slip_prob=0.0")


def test_ctrl_c_in_an_arm_stops_the_study_not_just_the_arm(tmp_path, short_trees, monkeypatch, capsys):
    """run_task takes a Ctrl-C to end its run in order and says so (``interrupted``); the study must end there
    too (exit 130, no report from a half-run arm) instead of going on with the next arm."""
    import bedtask.run as run

    calls = []

    def interrupted_run(task, spec, *args, **kwargs):
        calls.append(spec.out)
        return run.RunResult(records=[], out=spec.out, interrupted=True)

    monkeypatch.setattr(run, "run_task", interrupted_run)
    out = tmp_path / "causes"
    argv = ["causes", "--factor", "slip_prob=0.0", "--robots", "hsr", "--methods", "oracle,analytic",
            "--rollouts", "2", "--tree", str(short_trees / "bed_making.yaml"), "--workers", "1", "--quiet",
            "--out", str(out)]
    assert main(argv) == 130
    assert len(calls) == 1, calls
    assert not (out / "causes.json").exists() and "interrupted" in capsys.readouterr().err
