"""The ``lookahead`` strategy: it tries its candidates' grasp-pulls on copies of the simulation, leaves the real
state exactly as it was, keeps the best candidate, and the robot then acts on the real state."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bedtask.errors import ConfigError, DriverError
from bedtask.manipulator import TRIAL_PULLS, TrialPulls, wait
from bedtask.pickpoints import make_strategy
from bedtask.pickpoints.lookahead import PULL, choose
from bedtask.types import Side

sim = pytest.importorskip("bedtask_drivers.sim")

REPO = Path(__file__).resolve().parents[1]
SEED = 10001  # no dataset's seed; here the second candidate (the oracle) beats the first (analytic)


def _robot(seed: int = SEED):
    robot = sim.SimHSR()
    robot.reset(seed, Side.BOTTOM)
    return robot


def _lookahead(robot, **params):
    strategy = make_strategy("lookahead", params, bed=robot.bed, robot_reach=robot.reach_beyond_centre)
    strategy.setup(robot)  # what SelectPickPoint.setup does with the driver
    strategy.reset(SEED)
    return strategy


def _snapshot(robot) -> dict:
    """Everything of the real robot a trial could disturb and a record could show."""
    w = robot.world
    state = w.get_state()
    return {**{k: np.array(v, copy=True) for k, v in state.items()},
            "eq_obj2id": w.model.eq_obj2id.copy(), "eq_data": w.model.eq_data.copy(),
            "xpos": w.data.flexvert_xpos.copy(), "robot_time": robot.robot_time, "side": robot.side,
            "rng": json.dumps(robot._rng.bit_generator.state, default=str), "obs_count": robot._obs_count,
            "toss_count": robot.toss_count, "last_trace": repr(robot.last_trace),
            "camera": (robot.camera_pose.position.copy(), robot.camera_pose.rotation.copy())}


def _same(a: dict, b: dict) -> list[str]:
    """The keys whose values differ (arrays bit for bit)."""
    diff = []
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, tuple):
            same = all(np.array_equal(p, q) for p, q in zip(x, y, strict=True))
        elif isinstance(x, np.ndarray):
            same = x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        else:
            same = x == y
        if not same:
            diff.append(k)
    return diff


def _pull(robot, obs, u: float, v: float) -> tuple[str, dict]:
    """The task's grasp-pull at pixel ``(u, v)`` on ``robot``: its outcome and the coverages afterwards."""
    grasp = robot.deproject(obs, u, v)
    try:
        wait(robot.start_grasp_pull(grasp, PULL.choose(obs, robot.side, grasp, robot.bed)[0]))
        outcome = "ok"
    except DriverError as exc:
        outcome = exc.reason
    return outcome, robot.world.coverages()


@pytest.fixture(scope="module")
def scene():
    """A robot after its toss, its head observation, and the lookahead's answer (k=3: the two strategies' answers
    and a random pixel; real dice)."""
    robot = _robot()
    obs = robot.observe()
    before = _snapshot(robot)
    strategy = _lookahead(robot, k=3, candidates=["analytic", "oracle"], dice="real")
    result = strategy.select(obs, "bottom")
    after = _snapshot(robot)
    yield robot, obs, result, before, after
    robot.close()


def test_the_trials_leave_the_real_state_bit_identical(scene):
    _, _, result, before, after = scene
    assert result.ok, result.reason
    assert _same(before, after) == []


def test_it_keeps_the_candidate_whose_trial_covered_most(scene):
    _, _, result, _, _ = scene
    look = result.info["lookahead"]
    cov = [c["coverage"] for c in look["candidates"]]
    assert len(cov) == 3 and len(set(cov)) > 1, look  # the candidates' outcomes differ
    assert look["chosen"] == choose(cov, 0.005) and cov[look["chosen"]] >= max(cov) - 0.005
    assert look["chosen"] != 0 and result.info["source"] == "oracle", look  # not the first: the best
    c = look["candidates"][look["chosen"]]
    assert (result.point.u, result.point.v) == pytest.approx(tuple(c["uv"]), abs=0.05)


def test_the_robot_acts_on_the_real_state_as_a_plain_run_with_that_point_would(scene):
    robot, obs, result, _, _ = scene
    plain = _robot()  # the same toss, no lookahead
    plain_obs = plain.observe()
    assert np.array_equal(plain_obs.depth, obs.depth)
    u, v = result.point.u, result.point.v
    real = _pull(robot, obs, u, v)
    alone = _pull(plain, plain_obs, u, v)
    assert real == alone
    assert _same(_snapshot(robot), _snapshot(plain)) == []
    # with the real dice the chosen trial foretold what the real grasp-pull did, on the real robot
    chosen = result.info["lookahead"]["candidates"][result.info["lookahead"]["chosen"]]
    assert chosen["outcome"] == real[0] and chosen["coverage"] == pytest.approx(real[1]["bottom"], abs=1e-4)
    plain.close()


def test_choose_takes_the_best_and_the_earliest_on_a_tie():
    assert choose([0.5, 0.9, 0.95], 0.0) == 2
    assert choose([0.5, 0.9, 0.903], 0.005) == 1
    assert choose([-1.0, 0.2, 0.2], 0.0) == 1


@pytest.mark.parametrize(("params", "words"), [
    ({"k": 0}, "k must be an integer >= 1"),
    ({"k": 2.5}, "k must be an integer >= 1"),
    ({"candidates": ["oracel"]}, "oracle"),
    ({"candidates": ["lookahead"]}, "cannot name 'lookahead'"),
    ({"candidates": ["oracle", "oracle"]}, "names a strategy twice"),
    ({"candidates": "oracle"}, "must be a list of strategy names"),
    ({"tie": 2.0}, "tie must be a number in [0, 1]"),
    ({"dice": "loaded"}, "dice must be one of off, real"),
    ({"workers": -1}, "workers must be an integer >= 0"),
])
def test_bad_parameters_are_one_line_errors(params, words):
    with pytest.raises(ConfigError) as exc:
        make_strategy("lookahead", params)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_validate_checks_the_parameters_at_their_line(tmp_path, capsys):
    from bedtask.cli import main

    text = (REPO / "trees" / "bed_making.yaml").read_text().replace(
        "  strategy: oracle\n", "  strategy: lookahead\n  strategies:\n    lookahead: {k: 0}\n", 1)
    (tmp_path / "look.yaml").write_text(text)
    assert main(["validate", str(tmp_path / "look.yaml")]) == 2
    err = capsys.readouterr().err
    assert "look.yaml" in err and "k" in err and ">= 1" in err and err.count("\n") == 1, err
    (tmp_path / "ok.yaml").write_text(text.replace("{k: 0}", "{k: 3, candidates: [oracle], dice: real}"))
    assert main(["validate", str(tmp_path / "ok.yaml")]) == 0


def test_a_driver_that_cannot_try_pulls_is_refused_at_setup():
    from bedtask.behaviours import SelectPickPoint
    from bedtask_drivers.stub import StubDriver

    stub = StubDriver()
    assert TRIAL_PULLS not in stub.capabilities and not isinstance(stub, TrialPulls)
    node = SelectPickPoint()
    with pytest.raises(ConfigError) as exc:
        node.setup(driver=stub, strategy=make_strategy("lookahead"))
    msg = str(exc.value)
    assert "'lookahead' needs a simulated driver" in msg and "trial_pulls" in msg and "StubDriver" in msg
    assert "\n" not in msg
    # and without set-up it answers none, never acting
    stub.reset(0)
    r = make_strategy("lookahead").select(stub.observe(), "bottom")
    assert r.status == "none" and "no driver to try grasp-pulls on" in r.reason


def test_the_pull_target_is_the_one_grasp_pull_makes(scene):
    from bedtask.behaviours import GraspPull
    from bedtask_drivers.sim.scene import SHEET_RGB

    robot, obs, _, _, _ = scene
    node = GraspPull()
    node.driver = robot
    sheet = np.empty_like(obs.rgb)
    sheet[:] = np.asarray(SHEET_RGB, np.uint8)
    views = {"tossed": obs, "all sheet": replace(obs, rgb=sheet), "no sheet": replace(obs, rgb=0 * obs.rgb)}
    corners = set()
    for view in views.values():
        for grasp in (np.array([0.3, -0.3, 0.6]), np.array([-0.4, -0.1, 0.6]), np.array([0.0, -0.4, 0.62])):
            want, corner, _ = node.choose_target(view, Side.BOTTOM, grasp)
            corners.add(corner)
            assert np.array_equal(PULL.choose(view, Side.BOTTOM, grasp, robot.bed)[0], want)
    assert corners == {"head", "foot"}


@pytest.mark.slow
def test_ray_workers_choose_what_the_process_chooses():
    from bedtask.run.parallel import Engine

    robot = _robot(SEED + 1)
    obs = robot.observe()
    here = _lookahead(robot, k=3).select(obs, "bottom")
    before = _snapshot(robot)
    try:
        far = _lookahead(robot, k=3, workers=2).select(obs, "bottom")
        assert isinstance(robot._trial_engine, Engine)
    finally:
        robot.close()
    assert here.ok and far.ok and far.info == here.info and far.point == here.point
    assert _same(before, _snapshot(robot)) == []


@pytest.mark.slow
def test_a_run_with_lookahead_records_its_choices(tmp_path):
    from bedtask.cli import main

    text = (REPO / "trees" / "bed_making.yaml").read_text().replace(
        "  strategy: oracle\n",
        "  strategy: lookahead\n  strategies:\n    lookahead: {k: 2, candidates: [oracle]}\n", 1)
    (tmp_path / "look.yaml").write_text(text)
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "look.yaml"), "--driver", "sim-hsr", "--rollouts", "1", "--seed", str(SEED),
                 "--out", str(out), "--quiet", "--workers", "1"]) == 0
    (row,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    attempts = row["attempts"]
    assert attempts and all(a["strategy"] == "lookahead" for a in attempts)
    assert all(len(a["strategy_info"]["lookahead"]["candidates"]) == 2 for a in attempts if a["pick_px"])
