"""Training and fine-tuning on several datasets with weights (`--data real:3 sim:1`), split apart by rollout, and
`bedtask evaluate` reporting each dataset's frames apart; one dataset behaves as it always did."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learning_data import make_dataset

from bedtask.cli import main
from bedtask.fileio import write_json
from bedtask.learning.dataset import data_text, open_datasets, read_meta, sampling_weights, truth_mask
from bedtask.learning.extractor import ExtractorSpec, build_extractor, save_extractor
from bedtask.learning.model import load_model
from bedtask.learning.train import TrainConfig, split_rollouts, train

pytestmark = pytest.mark.slow  # trains tiny networks

SMALL = ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1), stem_width=8)
HEAD = {"conv_channels": [8, 8], "conv_strides": [2, 1], "fc": [32, 32]}


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    root = tmp_path_factory.mktemp("multi")
    sim = make_dataset(root / "sim", rollouts=4, frames=2, robots=("hsr",), seed=1)
    real = make_dataset(root / "real", rollouts=4, frames=2, robots=("hsr",), seed=2)
    meta = read_meta(real)
    write_json(real / "meta.json", {**meta, "truth": False})  # as `bedtask import-bag` marks recorded frames
    torch.manual_seed(0)
    ext = root / "small.pt"
    save_extractor(build_extractor(SMALL), ext)
    return sim, real, ext


def _cfg(ext, **kw):
    return TrainConfig(robots=("hsr",), holdout=0.25, folds=2, lrs=(1e-3,), regs=(0.0,), cv_steps=4, steps=6,
                       batch=4, head=HEAD, grasp_head={"type": "regression", **HEAD}, extractor=str(ext),
                       threads=1, augment=False, **kw)


def test_weights_set_each_datasets_share_of_the_draws(two):
    sim, real, _ = two
    ds = open_datasets([(real, 3.0), (sim, 1.0)])
    assert {s.source for s in ds} == {"real", "sim"} and ds.rollouts()[0].startswith("real/")
    sample = np.arange(len(ds))
    p = sampling_weights(ds, sample, sample)
    src = np.array([s.source for s in ds])
    assert p[src == "real"].sum() == pytest.approx(0.75) and p[src == "sim"].sum() == pytest.approx(0.25)
    assert sampling_weights(open_datasets(sim), sample[:8], sample[:8]) is None  # one dataset: the old epochs
    train_r, test_r = split_rollouts(ds, 0.25, 0)
    assert {r.split("/")[0] for r in test_r} == {"real", "sim"}  # each dataset holds out its own rollouts



def test_a_checkpoint_names_its_data_as_data_does_and_only_simulated_frames_have_truth(two):
    sim, real, _ = two
    assert data_text(str(sim)) == str(sim) and data_text([sim]) == str(sim)
    assert data_text([(real, 3.0), (sim, 1)]) == f"{real}:3 {sim}:1"  # the form `--data` takes back
    assert data_text([str(real), (sim, 0.5)]) == f"{real} {sim}:0.5"
    ds = open_datasets([(real, 3.0), (sim, 1.0)])
    mask = truth_mask(ds)
    assert mask.tolist() == [s.source == "sim" for s in ds]  # recorded frames: the success network skips them
    assert not truth_mask(open_datasets(real)).any() and truth_mask(open_datasets(sim)).all()

def test_weighted_training_draws_differently_and_the_report_has_each_dataset(two, tmp_path):
    from bedtask.learning.evaluate import EvalConfig, evaluate

    sim, real, ext = two
    torch.manual_seed(0)  # the same initial weights: only the weights of the datasets differ
    a = train([(real, 3.0), (sim, 1.0)], tmp_path / "a", _cfg(ext), kinds=("grasp", "success"))
    torch.manual_seed(0)
    b = train([(real, 1.0), (sim, 3.0)], tmp_path / "b", _cfg(ext), kinds=("grasp", "success"))
    assert a["split"] == b["split"]  # the weights change the draws, not the split
    assert a["grasp"]["cv"][0]["mean"] != b["grasp"]["cv"][0]["mean"]
    assert a["grasp"]["held_out"]["error_px_mean"] != b["grasp"]["held_out"]["error_px_mean"]
    assert [d["name"] for d in a["datasets"]] == ["real", "sim"] and a["datasets"][0]["truth"] is False
    rep = evaluate([real, sim], tmp_path / "a", tmp_path / "ev",
                   EvalConfig(ablate_size=False, ablate_frozen=False, threads=1))
    per = rep["per_dataset"]
    assert set(per) == {"real", "sim"}
    assert per["real"]["frames"] + per["sim"]["frames"] == rep["test_frames"]
    assert per["real"]["grasp_error_px"]["n"] + per["sim"]["grasp_error_px"]["n"] == \
        rep["grasp"]["all"]["grasp_error_px"]["n"]
    assert "success" not in per["real"] and per["sim"]["success"]["frames"] == per["sim"]["frames"]
    assert rep["success"]["all"]["frames"] == per["sim"]["frames"]  # recorded frames have no coverage truth
    md = (tmp_path / "ev" / "report.md").read_text()
    assert "| real |" in md and "| sim |" in md and "no coverage truth" in md


def test_one_dataset_trains_as_before_whatever_its_weight(two, tmp_path):
    sim, _, ext = two
    torch.manual_seed(0)  # the networks' initial weights come from torch's global generator
    a = train(sim, tmp_path / "a", _cfg(ext), kinds=("grasp", "success"))
    torch.manual_seed(0)
    b = train([(sim, 5.0)], tmp_path / "b", _cfg(ext), kinds=("grasp", "success"))
    for kind in ("grasp", "success"):
        assert a[kind]["held_out"] == b[kind]["held_out"] and a[kind]["cv"][0]["mean"] == b[kind]["cv"][0]["mean"]
    assert "datasets" not in a and a["split"] == b["split"] and not a["split"]["test"][0].count("/")


def test_finetune_goes_on_from_a_finetuned_checkpoint_on_new_datasets(two, tmp_path, capsys):
    from bedtask.learning.evaluate import EvalConfig, evaluate

    sim, _, ext = two
    torch.manual_seed(0)  # a checkpoint trained and fine-tuned on sim alone, as the shipped network was
    train(sim, tmp_path / "base", _cfg(ext, finetune_steps=2), kinds=("grasp", "success"))
    src = load_model(tmp_path / "base" / "grasp.pt")
    robot = make_dataset(tmp_path / "robot", rollouts=4, frames=2, robots=("hsr",), seed=3, first=100)
    out = tmp_path / "tuned"
    assert main(["finetune", "--model", str(tmp_path / "base" / "grasp.pt"), "--data", f"{robot}:3", f"{sim}:1",
                 "--out", str(out), "--steps", "2", "--threads", "1"]) == 0
    printed = capsys.readouterr().out
    tuned = load_model(out / "grasp.pt", kind="grasp")
    split, old = tuned.record["split"], src.record["split"]
    # what the checkpoint trained on is trained on again, what it held out stays held out, and a share of the new
    # dataset's rollouts (frames it never saw) is held out, named in the output
    assert [f"sim/{r}" for r in old["train"]] == split["train"][:len(old["train"])]
    assert [f"sim/{r}" for r in old["test"]] == split["test"][:len(old["test"])]
    new_test = [r for r in split["test"] if r.startswith("robot/")]
    assert len(new_test) == 1 and not set(new_test) & set(split["train"])
    assert sum(r.startswith("robot/") for r in split["train"]) == 3
    assert f"held out: 2 rollouts, 4 frames the checkpoint never trained on: {old['test'][0]}".replace(
        old["test"][0], f"sim/{old['test'][0]}") in printed and new_test[0] in printed
    rec = json_of(out / "finetune.json")
    assert rec["held_out_rollouts"] == split["test"] and rec["trained_before"] == len(old["train"])
    assert tuned.record["metrics"]["finetune"]["steps_before"] == 2 and tuned.record["data"] == f"{robot}:3 {sim}:1"
    assert any(not torch.equal(a, b) for a, b in zip(tuned.net.extractor.state_dict().values(),
                                                     src.net.extractor.state_dict().values(), strict=True))
    rep = evaluate([robot, sim], out, tmp_path / "ev", EvalConfig(ablate_size=False, ablate_frozen=False, threads=1))
    assert set(rep["per_dataset"]) == {"robot", "sim"} and rep["per_dataset"]["robot"]["frames"] == 2


def json_of(path):
    import json

    return json.loads(path.read_text())


@pytest.mark.parametrize("argv, message", [
    (["train", "--data", "{sim}:0"], "the weight must be a positive number, got 0"),
    (["train", "--data", "{sim}:many"], "the weight after ':' must be a number"),
    (["train", "--data", "{sim}", "{sim}:2"], "two datasets are named 'sim'"),
    (["train", "--data", "{real}", "--kinds", "success"], "no coverage truth, so the success network cannot train"),
])
def test_data_syntax_errors_are_one_line(argv, message, two, capsys):
    sim, real, _ = two
    code = main([a.replace("{sim}", str(sim)).replace("{real}", str(real)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1, err


def test_the_shipped_network_fine_tunes_on_a_robots_frames(two, tmp_path, capsys):
    from bedtask.learning.model import DEFAULT_MODELS

    sim, _, _ = two
    shipped = DEFAULT_MODELS["grasp"]
    robot = make_dataset(tmp_path / "robot", rollouts=3, frames=1, robots=("hsr",), seed=4, first=9000)
    out = tmp_path / "tuned"
    assert main(["finetune", "--model", str(shipped), "--data", f"{robot}:3", f"{sim}:1", "--out", str(out),
                 "--steps", "1", "--holdout", "0.34", "--threads", "1"]) == 0
    tuned = load_model(out / "grasp.pt", kind="grasp")
    held = [r for r in tuned.record["split"]["test"] if r.startswith("robot/")]
    assert len(held) == 1 and held[0] in capsys.readouterr().out  # of the robot's 3 rollouts, named
    assert tuned.record["finetuned_from"] == str(shipped) and (out / "success.pt").is_file()
