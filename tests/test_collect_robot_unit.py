"""``bedtask collect --driver``: the robot collection loop (bedtask/learning/robot_collect.py) on a scripted robot.

:class:`OperatorStub` is the stub driver with an operator: ``wait_for_operator`` records each prompt and does what
the class's ``script`` says (``ok``; ``timeout``: the operator never confirms; ``interrupt``: Ctrl-C while
waiting); the red mark is painted at the stub's true corner pixel, except on the frames listed in ``no_mark``.
The CLI builds it by its ``module:Name``.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from bedtask.cli import main
from bedtask.errors import ConfigError, DriverTimeout
from bedtask.learning.dataset import Dataset
from bedtask.learning.robot_collect import RobotCollectConfig, collect_robot
from bedtask.learning.verify import verify_dataset
from bedtask.manipulator import OPERATOR
from bedtask_drivers.stub import StubDriver

DRIVER = f"{__name__}:OperatorStub"


class OperatorStub(StubDriver):
    name = "hsr"
    capabilities = frozenset({OPERATOR})
    #: what the operator does at each prompt (the last entry repeats), shared by every instance (the CLI builds one)
    script: list[str] = ["ok"]
    #: frames (in observation order, from 0) without a red mark
    no_mark: set[int] = set()
    prompts: list[str] = []
    observed = 0

    def wait_for_operator(self, prompt: str) -> None:
        cls = type(self)
        what = cls.script[min(len(cls.prompts), len(cls.script) - 1)]
        cls.prompts.append(prompt)
        if what == "timeout":
            raise DriverTimeout("the operator did not confirm it within 600 s")
        if what == "interrupt":
            raise KeyboardInterrupt
        self.coverage = min(1.0, self.coverage + 0.05)  # the pull moved the blanket

    def observe(self):
        obs = super().observe()
        cls = type(self)
        k, cls.observed = cls.observed, cls.observed + 1
        u, v = obs.info["corner_uv"]
        obs.info["mark_uv"] = None
        if k not in cls.no_mark and np.isfinite(u):
            # the mark on the corner: a disc of 3 cm, its part on the blanket (towards the bed's centre)
            cv2.circle(obs.rgb, (int(round(u - 6)), int(round(v - 4))), 7, (200, 20, 20), -1)
            obs.info["mark_uv"] = (u - 6, v - 4)
        OperatorStub.last_obs.append(obs)
        return obs

    last_obs: list = []


@pytest.fixture(autouse=True)
def _fresh_operator():
    OperatorStub.script, OperatorStub.no_mark = ["ok"], set()
    OperatorStub.prompts, OperatorStub.observed, OperatorStub.last_obs = [], 0, []
    yield


def _collect(tmp_path, *args: str) -> int:
    return main(["collect", "--driver", DRIVER, "--out", str(tmp_path / "data"), "--quiet", *args])


def test_every_frame_is_written_labelled_from_the_mark_or_unlabelled_with_the_reason(tmp_path, capsys):
    OperatorStub.no_mark = {1}
    assert _collect(tmp_path, "--per-robot", "5", "--pulls", "2") == 0
    out = capsys.readouterr().out
    assert "5 frames" in out and "4 labelled, 1 unlabelled (1 no red mark in the image)" in out, out
    ds = Dataset.open(tmp_path / "data")
    assert [s.id for s in ds] == ["hsr-00000_p00", "hsr-00000_p01", "hsr-00000_p02", "hsr-00001_p00",
                                  "hsr-00001_p01"]
    assert len(OperatorStub.prompts) == 3 and "short pull 1 of 2" in OperatorStub.prompts[0]
    for s, obs in zip(ds, OperatorStub.last_obs, strict=True):
        assert s.side.value == obs.side.value
        if obs.info["mark_uv"] is None:
            assert s.label is None and s.row["label_reason"] == "no red mark in the image"
        else:
            assert np.hypot(*(np.array(s.label) - obs.info["mark_uv"])) < 1.0, (s.id, s.label, obs.info["mark_uv"])
        # no simulator truth in a robot's rows
        assert all(s.row[k] == "" for k in ("seed", "true_u", "true_v", "label_error_px", "side_coverage",
                                            "coverage", "covered"))
        np.testing.assert_array_equal(s.rgb(), obs.rgb)
    meta = json.loads((tmp_path / "data" / "meta.json").read_text())
    assert meta["source"] == "robot" and meta["truth"] is False and meta["robot"] == "hsr"
    assert verify_dataset(tmp_path / "data", deep=True)["problems"] == []
    assert (tmp_path / "data" / "labels.json").is_file()


def test_a_missing_confirmation_is_one_line_and_keeps_every_frame_then_collection_continues(tmp_path, capsys):
    OperatorStub.script = ["ok", "timeout"]
    assert _collect(tmp_path, "--per-robot", "6", "--pulls", "2") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did not confirm" in err[0] and "2 frames in" in err[0] and "run the same command" \
        in err[0], err
    assert [s.id for s in Dataset.open(tmp_path / "data")] == ["hsr-00000_p00", "hsr-00000_p01"]
    assert verify_dataset(tmp_path / "data")["problems"] == []
    # the same command continues with the next toss (the one cut short is not continued)
    OperatorStub.script, OperatorStub.prompts = ["ok"], []
    assert _collect(tmp_path, "--per-robot", "6", "--pulls", "2") == 0
    ids = [s.id for s in Dataset.open(tmp_path / "data")]
    assert ids == ["hsr-00000_p00", "hsr-00000_p01", "hsr-00001_p00", "hsr-00001_p01", "hsr-00001_p02",
                   "hsr-00002_p00"], ids
    assert verify_dataset(tmp_path / "data", deep=True)["problems"] == []


def test_ctrl_c_keeps_every_finished_frame(tmp_path, capsys):
    OperatorStub.script = ["ok", "ok", "interrupt"]
    assert _collect(tmp_path, "--per-robot", "9", "--pulls", "2") == 130
    err = capsys.readouterr().err
    assert "interrupted: 4 frames in" in err, err
    assert len(Dataset.open(tmp_path / "data")) == 4
    assert verify_dataset(tmp_path / "data", deep=True)["problems"] == []


def test_a_driver_without_an_operator_is_refused_in_one_line(tmp_path, capsys):
    assert main(["collect", "--driver", "stub", "--out", str(tmp_path / "data"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'stub' has no operator" in err[0], err
    assert not (tmp_path / "data" / "manifest.csv").exists()


def test_a_simulated_dataset_or_other_settings_are_refused(tmp_path):
    cfg = RobotCollectConfig(driver=DRIVER, per_robot=2, pulls=1)
    collect_robot(tmp_path / "data", cfg, make=OperatorStub, quiet=True)
    with pytest.raises(ConfigError, match="pulls=1, not 3"):
        collect_robot(tmp_path / "data", RobotCollectConfig(driver=DRIVER, per_robot=4, pulls=3),
                      make=OperatorStub, quiet=True)
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "meta.json").write_text(json.dumps({"config": {"pulls": 1}}))
    with pytest.raises(ConfigError, match="not collected on a robot"):
        collect_robot(tmp_path / "sim", cfg, make=OperatorStub, quiet=True)
