"""``bedtask calibrate``: reproducible for a sampler seed, resumable, the fit reported beside the held-out figures
before and after, and the decision rule that keeps the defaults unless the held-out figures get closer too."""

from __future__ import annotations

import json

import pytest

from bedtask.calibrate import decide, distance, fitted_targets, held_out_targets
from bedtask.calibrate.calibration import Calibration
from bedtask.calibrate.cli import parse_params
from bedtask.cli import main
from bedtask.errors import ConfigError
from bedtask.reproduce import paper

pytest.importorskip("optuna")


class FakeRunner:
    """A made-up simulation: end coverage is the paper's at a stop force of ``best[robot]`` newtons (0.01 lower per
    newton away), grasps per rollout are the paper's; the default stop force is 9 N."""

    def __init__(self, best=None):
        self.best = best or {"hsr": 12.0, "fetch": 5.0}
        self.arms = []

    def __call__(self, arm, seed, rollouts):
        self.arms.append(arm)
        force = arm.values.get("grasp.stop_force", 9.0)
        cov = paper.COVERAGE[(arm.robot, arm.method)].mean - 0.01 * abs(force - self.best[arm.robot])
        return [{"seed": s, "status": "success", "coverage_end": cov, "grasps": 2.8, "attempts": []}
                for s in range(seed, seed + rollouts)]


def _calibration(out, runner, trials=4, sampler_seed=0, groups=("fetch",)):
    params = parse_params(["stop_force=4:15"])
    return Calibration(out, params, fitted_targets(["oracle"]), held_out_targets(groups, ["oracle"], None), runner,
                       seed=0, rollouts=2, trials=trials, sampler_seed=sampler_seed, command="bedtask calibrate",
                       fresh_seed=2)


def test_the_decision_keeps_the_defaults_unless_the_held_out_figures_get_closer_too():
    assert decide((2.0, 1.0), (1.5, 1.2)).recommend
    kept = decide((2.0, 1.0), (1.5, 1.8))
    assert not kept.recommend and "held-out ones did not" in kept.text
    assert not decide((2.0, 2.1), (1.5, 1.0)).recommend  # the fit itself did no better
    assert not decide((2.0, 1.0), (None, None)).recommend  # nothing to judge it on
    fresh = decide((2.0, 1.0), (1.5, 1.2), (1.9, 2.0))  # better on the fit's own seeds only
    assert not fresh.recommend and "not on fresh seeds" in fresh.text
    assert decide((2.0, 1.0), (1.5, 1.2), (1.9, 1.5)).recommend


def test_the_distance_is_the_rms_of_the_standardised_differences():
    targets = fitted_targets(["oracle"])  # HSR human: 96 ± 4 %, 2.8 grasps (scale 1)
    figs = {"hsr oracle end coverage": 0.88, "hsr oracle grasps": 3.8}
    assert distance(targets, figs) == pytest.approx(((2.0 ** 2 + 1.0 ** 2) / 2) ** 0.5)
    assert distance(targets, {"hsr oracle end coverage": None, "hsr oracle grasps": None}) is None


def test_a_fit_that_only_suits_the_fitted_figures_keeps_the_defaults_and_reports_both(tmp_path):
    report = _calibration(tmp_path / "cal", FakeRunner()).run()
    fitted = {r["figure"]: r for r in report["figures"]["fitted"]}
    held = {r["figure"]: r for r in report["figures"]["held_out"]}
    assert fitted["hsr oracle end coverage"]["change"] == "closer"  # the HSR figure moved towards the paper ...
    assert held["fetch oracle end coverage"]["change"] == "further"  # ... and the Fetch one away from it
    assert held["fetch oracle grasps"]["change"] == "same"
    assert fitted["hsr oracle end coverage"]["before"] == pytest.approx(0.93)  # the defaults (9 N), measured
    assert report["recommend"] is False and "defaults stay" in report["decision"]
    text = (tmp_path / "cal" / "calibration.md").read_text()
    assert "## Fitted figures" in text and "## Held-out figures" in text and "**Defaults kept**" in text
    assert "| fetch oracle end coverage | 93.0 % | 89.0 % |" in text and "not a finding" in text
    assert "## Fitted figures on fresh seeds (2..3" in text
    assert json.loads((tmp_path / "cal" / "calibration.json").read_text())["recommend"] is False


def test_a_fit_that_suits_the_held_out_figures_too_is_recommended(tmp_path):
    report = _calibration(tmp_path / "cal", FakeRunner({"hsr": 12.0, "fetch": 12.0})).run()
    assert report["recommend"] is True
    assert report["best_values"]["grasp.stop_force"] > 9.0


def test_the_same_sampler_seed_gives_the_same_calibration(tmp_path):
    a = _calibration(tmp_path / "a", FakeRunner(), sampler_seed=7).run()
    b = _calibration(tmp_path / "b", FakeRunner(), sampler_seed=7).run()
    assert a == b
    c = _calibration(tmp_path / "c", FakeRunner(), sampler_seed=8).run()
    assert c["best_values"] != a["best_values"]


def test_a_second_run_goes_on_where_the_first_stopped_and_refuses_other_options(tmp_path):
    runner = FakeRunner()
    first = _calibration(tmp_path / "cal", runner, trials=2).run()
    assert first["trials"] == 2
    runner.arms.clear()
    again = _calibration(tmp_path / "cal", runner, trials=3).run()
    assert again["trials"] == 3  # one more trial, the first two kept
    fits = [a for a in runner.arms if a.robot == "hsr" and a.values and a.method == "oracle"]
    assert len({tuple(a.values.items()) for a in fits}) <= 2  # the new trial (and the best one, re-measured)
    with pytest.raises(ConfigError, match="another rollouts"):
        Calibration(tmp_path / "cal", parse_params(["stop_force=4:15"]), fitted_targets(["oracle"]), [],
                    runner, seed=0, rollouts=5, trials=3).run()


@pytest.mark.parametrize("argv, words", [
    (["--param", "bogus"], "unknown factor 'bogus'"),
    (["--param", "stop_force=9:4"], "LOW must be below HIGH"),
    (["--param", "head_pin=0:1"], "takes levels"),
    ([], "give the values to fit"),
    ([f"--param={p}" for p in ("stop_force", "slip_prob", "lift_height", "pull_speed", "sheet_friction",
                               "pinch_solref")], "at most 5"),
    (["--param", "stop_force", "--held-out", "rgb"], "--held-out rgb needs the RGB network"),
    (["--param", "stop_force", "--trials", "0"], "--trials must be at least 1"),
    (["--param", "stop_force", "--held-out", "fetch,moon"], "--held-out: unknown 'moon'"),
    (["--param", "stop_force", "--rollouts", "4", "--fresh-seed", "2"], "overlap the fit's (0..3)"),
])
def test_bad_input_is_one_line(argv, words, capsys, tmp_path):
    assert main(["calibrate", *argv, "--out", str(tmp_path / "cal")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "cal").exists()


@pytest.mark.slow
def test_a_tiny_real_calibration_writes_its_report(tmp_path, short_trees):
    pytest.importorskip("mujoco")
    out = tmp_path / "cal"
    argv = ["calibrate", "--param", "stop_force", "--trials", "2", "--methods", "oracle", "--held-out", "fetch",
            "--rollouts", "1", "--tree", str(short_trees / "bed_making.yaml"), "--workers", "1", "--quiet",
            "--out", str(out)]
    assert main(argv) == 0
    report = json.loads((out / "calibration.json").read_text())
    assert report["trials"] == 2 and report["command"].startswith("bedtask calibrate")
    assert [r["figure"] for r in report["figures"]["held_out"]] == ["fetch oracle end coverage", "fetch oracle grasps"]
    assert report["fresh_seed"] == 1 and len(report["figures"]["fresh"]) == 2  # seed 1: no trial ran it
    assert all(r["before"] is not None and r["after"] is not None for g in report["figures"].values() for r in g)
    assert (out / "study.db").is_file() and (out / "calibration.md").is_file()
