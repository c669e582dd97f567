"""Training and evaluation: grouped folds, the held-out split, features, learning, checkpoints, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from learning_data import make_dataset

from bedtask.errors import ConfigError
from bedtask.learning.dataset import Dataset
from bedtask.learning.extractor import ExtractorSpec, build_extractor, save_extractor
from bedtask.learning.model import load_model
from bedtask.learning.nets import INPUT_SIZE
from bedtask.learning.preprocess import Preprocessing
from bedtask.learning.train import (
    TrainConfig,
    compute_features,
    grouped_folds,
    network_inputs,
    split_rollouts,
    train,
)

SMALL = ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1), stem_width=8)
HEAD = {"conv_channels": [8, 8], "conv_strides": [2, 1], "fc": [32, 32]}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("data"), rollouts=10, frames=3)


@pytest.fixture(scope="module")
def extractor_file(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ext") / "small.pt"
    save_extractor(build_extractor(SMALL), path)
    return path


def test_grouped_folds_never_split_a_rollout():
    groups = np.repeat(np.arange(23), 4)
    folds = grouped_folds(groups, 10, seed=0)
    assert len(folds) == 10
    flat = np.concatenate(folds)
    assert sorted(flat.tolist()) == list(range(23))  # every rollout in exactly one fold
    with pytest.raises(ConfigError, match="at least 10 rollouts"):
        grouped_folds(np.arange(5), 10, seed=0)


@pytest.mark.slow
def test_split_holds_out_rollouts_of_every_robot(data):
    ds = Dataset.open(data)
    train_r, test_r = split_rollouts(ds, 0.2, seed=0)
    assert not set(train_r) & set(test_r)
    assert set(train_r) | set(test_r) == set(ds.rollouts())
    assert {r.split("-")[0] for r in test_r} == {"hsr", "fetch"}
    assert split_rollouts(ds, 0.2, seed=0) == (train_r, test_r)


def test_network_inputs_are_the_ten_augmentations_with_mirrored_labels(data):
    ds = Dataset.open(data).filter(rollouts=["hsr-00001"])
    prep = Preprocessing(size=INPUT_SIZE)
    items = list(network_inputs(ds, prep, True, seed=0))
    assert len(items) == 10 * len(ds)
    first = [it for it in items if it[0] == 0]
    u, v = ds.samples[0].label
    assert first[0][3] == (u, v) and first[5][3] == (640 - 1 - u, v)  # original, then mirrored
    assert all(img.shape == (INPUT_SIZE[1], INPUT_SIZE[0], 3) for _, _, img, _ in first)
    again = list(network_inputs(ds, prep, True, seed=0))
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(items, again, strict=True))


@pytest.mark.slow
def test_feature_bank_rows_and_cache(data, extractor_file, tmp_path):
    from bedtask.learning.extractor import load_extractor

    ds = Dataset.open(data).filter(rollouts=["hsr-00000", "hsr-00001"])
    ext = load_extractor(extractor_file)
    prep = Preprocessing(size=INPUT_SIZE)
    bank = compute_features(ds, ext, prep, True, 0, cache_dir=tmp_path)
    assert bank.feats.shape[0] == 10 * len(ds) and bank.feats.dtype == np.float16
    labelled = bank.rows(labelled=True)
    assert len(labelled) == 10 * sum(s.label is not None for s in ds)
    assert len(bank.rows(original_only=True)) == len(ds)
    again = compute_features(ds, ext, prep, True, 0, cache_dir=tmp_path)  # from the cache
    assert np.array_equal(np.asarray(again.feats), bank.feats)
    assert len(list(tmp_path.glob("features-*.npy"))) == 1
    # another dataset with the same sample ids (same seeds) does not reuse those features
    other = make_dataset(tmp_path / "other", rollouts=10, frames=3, seed=1)
    ds2 = Dataset.open(other).filter(rollouts=["hsr-00000", "hsr-00001"])
    assert [s.id for s in ds2] == [s.id for s in ds]
    bank2 = compute_features(ds2, ext, prep, True, 0, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("features-*.npy"))) == 2 and not np.allclose(bank2.target, bank.target,
                                                                               equal_nan=True)
    # a torn cache (metadata missing) is recomputed, not trusted
    for f in tmp_path.glob("features-*.npz"):
        f.write_bytes(b"torn")
    again = compute_features(ds, ext, prep, True, 0, cache_dir=tmp_path)
    assert np.array_equal(np.asarray(again.feats), bank.feats)


@pytest.fixture(scope="module")
def trained(data, extractor_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    cfg = TrainConfig(holdout=0.2, folds=3, lrs=(1e-3,), regs=(0.0, 1e-4), cv_steps=5, steps=60, batch=16,
                      head=HEAD, extractor=str(extractor_file), threads=1)
    summary = train(data, out, cfg)
    return out, summary


@pytest.mark.slow
def test_train_writes_checkpoints_tables_and_curves(trained):
    out, summary = trained
    for name in ("grasp.pt", "success.pt", "cv_grasp.csv", "cv_success.csv", "learning_curve_grasp.png",
                 "learning_curve_success.png", "train.json"):
        assert (out / name).is_file(), name
    cv = (out / "cv_grasp.csv").read_text().splitlines()
    assert len(cv) == 1 + 2 and cv[0].startswith("kind,lr,reg,folds")
    rec = json.loads((out / "train.json").read_text())
    assert not set(rec["split"]["train"]) & set(rec["split"]["test"])
    assert rec["grasp"]["best"]["reg"] in (0.0, 1e-4)


@pytest.mark.slow
def test_the_grasp_network_learns(trained, data):
    out, summary = trained
    model = load_model(out / "grasp.pt", kind="grasp")
    split = model.record["split"]
    seen = Dataset.open(data).filter(rollouts=split["train"], labelled=True)
    pred = model.predict_points([s.depth() for s in seen])
    err = np.hypot(*(pred - np.array([s.label for s in seen])).T)
    # a constant guess at the mean label is the floor to beat on the frames it was fitted to
    labels = np.array([s.label for s in seen])
    base = np.hypot(*(labels.mean(0) - labels).T)
    assert err.mean() < 0.6 * base.mean()
    curve = model.record["metrics"]["curve"]
    assert curve[-1]["train_loss"] < 0.5 * curve[0]["train_loss"]
    # the held-out figure from cached features is what the checkpoint gives from depth images
    test = Dataset.open(data).filter(rollouts=split["test"], labelled=True)
    tp = model.predict_points([s.depth() for s in test])
    terr = np.hypot(*(tp - np.array([s.label for s in test])).T)
    assert abs(terr.mean() - summary["grasp"]["held_out"]["error_px_mean"]) < 1.0


@pytest.mark.slow
def test_checkpoint_carries_its_preprocessing_and_refuses_the_wrong_kind(trained, tmp_path):
    out, _ = trained
    m = load_model(out / "success.pt", kind="success")
    assert m.prep.size == tuple(INPUT_SIZE) and m.image_size == (640, 480)
    p = m.predict_covered([np.full((480, 640), 1.2, np.float32)])
    assert p.shape == (1,) and 0 <= p[0] <= 1
    with pytest.raises(ConfigError, match="success network, not a grasp"):
        load_model(out / "success.pt", kind="grasp")
    with pytest.raises(ValueError, match="640x480"):
        m.predict_covered([np.ones((240, 320), np.float32)])
    bad = tmp_path / "bad.pt"
    torch.save({"format": "bedtask-picknet/1", "kind": "grasp"}, bad)
    with pytest.raises(ConfigError, match="incompatible"):
        load_model(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_model(tmp_path / "none.pt")


@pytest.mark.slow
def test_evaluate_writes_no_cache_beside_networks_that_have_none(trained, data, tmp_path):
    """The shipped networks sit inside the package: their ablations' feature cache goes to the output folder."""
    import shutil

    from bedtask.learning.evaluate import EvalConfig, evaluate

    out, _ = trained
    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(out / "grasp.pt", models / "grasp.pt")
    evaluate(data, models, tmp_path / "eval", EvalConfig(ablate_frozen=False, size_steps=5, threads=1))
    assert sorted(p.name for p in models.iterdir()) == ["grasp.pt"]
    assert any((tmp_path / "eval" / "cache").iterdir())


@pytest.mark.slow
def test_evaluate_reports_errors_harris_success_and_ablations(trained, data, tmp_path):
    from bedtask.learning.evaluate import EvalConfig, evaluate

    out, _ = trained
    rep = evaluate(data, out, tmp_path, EvalConfig(frozen_steps=8, frozen_batch=4, size_steps=20, threads=1))
    assert rep["grasp"]["all"]["grasp_error_px"]["n"] == rep["test_frames"] - sum(
        s.label is None for s in Dataset.open(data).filter(rollouts=load_model(out / "grasp.pt").record["split"]
                                                           ["test"]))
    assert 0 <= rep["grasp"]["all"]["harris_failure_rate"] <= 1
    assert 0 <= rep["success"]["all"]["accuracy"] <= 1
    assert [r["fraction"] for r in rep["ablation_size"]] == ["1/9", "2/9", "4/9", "6/9", "9/9"]
    assert rep["ablation_frozen"]["frozen"]["error_px_mean"] > 0 and rep["ablation_frozen"]["full"]["wall_s"] > 0
    for name in ("per_image.csv", "scatter.png", "heatmap.png", "harris_examples.png", "scores.png",
                 "ablation_size.png", "ablation_size.csv", "ablation_frozen.png", "report.md", "evaluation.json"):
        assert (tmp_path / name).is_file(), name
    parts = {p["variant"]: p for p in rep["grasp_parts"]}
    assert list(parts) == ["deployed (5 members)", "one member"]
    deployed = next(iter(parts.values()))
    assert deployed["mean"] == pytest.approx(rep["grasp"]["all"]["grasp_error_px"]["mean"], abs=1e-3)
    assert "| one member |" in (tmp_path / "report.md").read_text()
    rows = (tmp_path / "per_image.csv").read_text().splitlines()
    assert rows[0].startswith("sample,robot,rollout,pull")
    assert len(rows) == 1 + rep["grasp"]["all"]["grasp_error_px"]["n"]


def test_a_heatmap_checkpoint_round_trips(tmp_path):
    from bedtask.learning.model import save_model
    from bedtask.learning.nets import from_target
    from bedtask.learning.preprocess import preprocess_depth
    from bedtask.learning.train import GRASP_HEADS, make_net

    torch.manual_seed(0)
    net = make_net("grasp", build_extractor(SMALL), GRASP_HEADS["heatmap"]).eval()
    path = save_model(net, tmp_path / "grasp.pt", Preprocessing(size=INPUT_SIZE))
    m = load_model(path, kind="grasp")
    assert m.net.head_type == "heatmap" and tuple(m.net.head_kwargs["dilations"]) == (1, 2, 4, 1)
    assert m.net.members == 5 and "mirror" not in m.record
    depth = np.random.default_rng(0).uniform(0.9, 1.4, (480, 640)).astype(np.float32)
    x = torch.from_numpy(preprocess_depth(depth, m.prep).transpose(2, 0, 1)[None].copy())
    with torch.no_grad():
        want = np.array(from_target(net(x)[0].numpy()))
    np.testing.assert_allclose(m.predict_points([depth])[0], want, atol=1e-3)
    p = m.predict_scores([depth, depth])
    assert p.shape == (2, 28, 28) and np.allclose(p.sum(axis=(1, 2)), 1.0)
    i, j = np.unravel_index(p[0].argmax(), p[0].shape)  # the point is refined within the best cell's 3x3
    assert abs(want[0] / (640 / 28) - (j + 0.5)) <= 1 and abs(want[1] / (480 / 28) - (i + 0.5)) <= 1
    # a checkpoint from a version with the mirror and equalize options loads when they are false (as the
    # shipped ones record), and is refused, in one line, when either is true
    ckpt = torch.load(path, weights_only=True)
    ckpt["mirror"], ckpt["preprocessing"]["equalize"] = False, False
    torch.save(ckpt, tmp_path / "old.pt")
    np.testing.assert_allclose(load_model(tmp_path / "old.pt").predict_points([depth])[0], want, atol=1e-3)
    for key, where in (("mirror", ckpt), ("equalize", ckpt["preprocessing"])):
        where[key] = True
        torch.save(ckpt, tmp_path / f"{key}.pt")
        with pytest.raises(ConfigError, match=rf"^model checkpoint \S+{key}\.pt is damaged or incompatible: it "
                                              rf"records (preprocessing )?{key}: true, an option this version no "
                                              r"longer has[^\n]*$"):
            load_model(tmp_path / f"{key}.pt")
        where[key] = False


def test_predictions_run_the_inference_copy_and_follow_the_network(tmp_path):
    from bedtask.learning.model import save_model
    from bedtask.learning.nets import from_target
    from bedtask.learning.train import GRASP_HEADS, make_net

    torch.manual_seed(0)
    net = make_net("grasp", build_extractor(SMALL), GRASP_HEADS["heatmap"]).eval()
    m = load_model(save_model(net, tmp_path / "grasp.pt", Preprocessing(size=INPUT_SIZE)), kind="grasp")
    depth = np.random.default_rng(1).uniform(0.9, 1.4, (480, 640)).astype(np.float32)

    def eager() -> np.ndarray:  # what the trainable network itself says
        with torch.no_grad():
            return np.array(from_target(m.net(m.inputs([depth]))[0].numpy()))

    first = m.predict_points([depth])[0]
    np.testing.assert_allclose(first, eager(), atol=1e-3)
    fast = m.inference_net()
    assert fast is not m.net and fast.inference_copy and m.inference_net() is fast  # made once
    np.testing.assert_allclose(m.predict_points([depth])[0], eager(), atol=1e-3)
    assert m.inference_net() is fast
    with torch.no_grad():  # new weights (an optimiser step, a load) make a new copy
        m.net.head.score.bias.add_(torch.arange(5.0))
        m.net.extractor.bn1.running_mean.add_(1.0)
    np.testing.assert_allclose(m.predict_points([depth])[0], eager(), atol=1e-3)
    assert m.inference_net() is not fast
    with pytest.raises(ValueError, match="cannot be saved"):
        save_model(m.inference_net(), tmp_path / "fast.pt", m.prep)
    assert not (tmp_path / "fast.pt").exists()


@pytest.mark.slow
def test_the_paper_regression_head_can_still_be_trained(data, extractor_file, tmp_path):
    cfg = TrainConfig(holdout=0.2, folds=2, lrs=(1e-3,), regs=(0.0,), cv_steps=5, steps=20, batch=8, head=HEAD,
                      grasp_head={"type": "regression", **HEAD}, extractor=str(extractor_file), threads=1)
    summary = train(data, tmp_path, cfg, kinds=("grasp",))
    m = load_model(tmp_path / "grasp.pt", kind="grasp")
    assert m.net.head_type == "regression" and summary["config"]["grasp_head"]["type"] == "regression"
    assert m.predict_points([np.full((480, 640), 1.2, np.float32)]).shape == (1, 2)
    with pytest.raises(ValueError, match="no score map"):
        m.predict_scores([np.full((480, 640), 1.2, np.float32)])


@pytest.mark.slow
def test_the_default_grasp_network_is_the_heatmap_head(trained):
    out, summary = trained
    assert load_model(out / "grasp.pt").net.head_type == "heatmap"
    assert load_model(out / "success.pt").net.head_type == "regression"
    assert summary["config"]["grasp_head"]["type"] == "heatmap"
    grasp = load_model(out / "grasp.pt").net
    assert grasp.members == 5
    assert summary["config"]["grasp_head"]["members"] == 5 and "grasp_mirror" not in summary["config"]


@pytest.mark.slow
def test_finetuning_trains_the_extractor_of_the_grasp_network_only(data, extractor_file, tmp_path):
    from bedtask.learning.extractor import load_extractor

    cfg = TrainConfig(holdout=0.2, folds=2, lrs=(1e-3,), regs=(0.0,), cv_steps=5, steps=20, batch=8, head=HEAD,
                      grasp_head={"type": "heatmap", "width": 8, "dilations": [1, 2], "members": 2},
                      finetune_steps=6, finetune_lr=1e-3, extractor=str(extractor_file), threads=1)
    summary = train(data, tmp_path, cfg)
    pre = load_extractor(extractor_file).state_dict()
    grasp, success = load_model(tmp_path / "grasp.pt"), load_model(tmp_path / "success.pt")
    tuned = grasp.net.extractor.state_dict()
    assert any(not torch.equal(tuned[k], v) for k, v in pre.items() if "running" not in k)
    assert all(torch.equal(tuned[k], v) for k, v in pre.items() if "running" in k)  # BatchNorm statistics kept
    # the success network, trained after on the same cached features, keeps the pre-trained extractor
    assert all(torch.equal(success.net.extractor.state_dict()[k], v) for k, v in pre.items())
    ft = summary["grasp"]["finetune"]
    assert ft["steps"] == 6 and ft["images"] > 0 and len(ft["curve"]) >= 2
    after, before = summary["grasp"]["held_out"], ft["held_out_before"]  # the whole network's, and the head's
    assert np.isfinite(after["error_px_mean"]) and after["n"] == before["n"] and after != before
    assert grasp.record["config"]["finetune_steps"] == 6 and not grasp.net.extractor.training
    assert (tmp_path / "learning_curve_grasp_finetune.png").is_file()
    with pytest.raises(ConfigError, match="finetune"):
        TrainConfig(finetune_steps=-1).validate()


@pytest.mark.slow
def test_bedtask_finetune_tunes_a_checkpoint_on_its_own_split(trained, data, tmp_path, capsys):
    from bedtask.cli import main

    out, _ = trained
    assert main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(data), "--out", str(tmp_path),
                 "--steps", "4", "--lr", "1e-3", "--threads", "1"]) == 0
    assert "held-out" in capsys.readouterr().out
    src, tuned = load_model(out / "grasp.pt"), load_model(tmp_path / "grasp.pt", kind="grasp")
    assert tuned.record["split"] == src.record["split"] and tuned.record["finetuned_from"] == str(out / "grasp.pt")
    assert tuned.record["config"]["finetune_steps"] == 4 and tuned.record["metrics"]["finetune"]["steps"] == 4
    assert any(not torch.equal(a, b) for a, b in zip(tuned.net.extractor.state_dict().values(),
                                                     src.net.extractor.state_dict().values(), strict=True))
    assert load_model(tmp_path / "success.pt", kind="success").record == load_model(out / "success.pt").record
    rec = json.loads((tmp_path / "finetune.json").read_text())
    assert rec["held_out"]["n"] == src.record["metrics"]["held_out"]["n"]
    # a fine-tuned checkpoint goes on from its weights (the shipped network is one), on the same split
    assert main(["finetune", "--model", str(tmp_path / "grasp.pt"), "--data", str(data), "--out",
                 str(tmp_path / "again"), "--steps", "2", "--threads", "1"]) == 0
    again = load_model(tmp_path / "again" / "grasp.pt", kind="grasp")
    assert again.record["split"] == src.record["split"] and again.record["metrics"]["finetune"]["steps_before"] == 4
    assert again.record["finetuned_from"] == str(tmp_path / "grasp.pt")


def _dots(targets: np.ndarray, size: int = 64) -> torch.Tensor:
    """``(B, 3, size, size)`` images, each a small bright Gaussian at its normalised target."""
    c = torch.arange(size, dtype=torch.float32) + 0.5
    yy, xx = torch.meshgrid(c, c, indexing="ij")
    t = torch.from_numpy(np.nan_to_num(targets).astype(np.float32))
    u, v = (t[:, 0, None, None] + 0.5) * size, (t[:, 1, None, None] + 0.5) * size
    img = 255 * torch.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 2.0 ** 2))
    return img[:, None].repeat(1, 3, 1, 1)


@pytest.mark.slow
def test_bedtask_finetune_selects_the_lr_on_training_rollouts_only(trained, data, tmp_path, capsys):
    from bedtask.cli import main

    out, _ = trained
    src = load_model(out / "grasp.pt")
    assert main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(data), "--out", str(tmp_path),
                 "--steps", "3", "--select-lr", "1e-3,1e-2", "--val-fraction", "0.25",
                 "--threads", "1"]) == 0
    assert "chose lr" in capsys.readouterr().out
    sel = json.loads((tmp_path / "finetune_selection.json").read_text())
    train_r, test_r = src.record["split"]["train"], src.record["split"]["test"]
    # validation rollouts come from the training rollouts, never the held-out ones, and are never fitted on
    assert sel["validation_rollouts"] and set(sel["validation_rollouts"]) <= set(train_r)
    assert set(sel["fit_rollouts"]) | set(sel["validation_rollouts"]) == set(train_r)
    assert not set(sel["fit_rollouts"]) & set(sel["validation_rollouts"])
    assert [r["lr"] for r in sel["table"]] == [1e-3, 1e-2]
    winner = min(sel["table"], key=lambda r: r["error_px_mean"])
    assert sel["best_lr"] == winner["lr"] and sel["best_checkpoint"] == winner["checkpoint"]
    assert len((tmp_path / "finetune_selection.csv").read_text().splitlines()) == 3
    for lr in ("0.001", "0.01"):
        cand = load_model(tmp_path / f"lr-{lr}" / "grasp.pt", kind="grasp")
        assert cand.record["split"] == {"train": sel["fit_rollouts"], "test": test_r}
        assert cand.record["validation"] == sel["validation_rollouts"]
        assert cand.record["metrics"]["finetune"]["schedule"] == "cosine"
        assert (tmp_path / f"lr-{lr}" / "success.pt").is_file()
        assert (tmp_path / f"lr-{lr}" / "learning_curve_grasp_finetune.png").is_file()
    # then the winner fine-tunes the checkpoint on all of its training rollouts
    final = load_model(tmp_path / "grasp.pt", kind="grasp")
    assert final.record["split"] == src.record["split"]
    assert final.record["metrics"]["finetune"]["lr"] == sel["best_lr"]
    assert final.record["metrics"]["finetune"]["selection"]["table"] == sel["table"]
    assert main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(data), "--out", str(tmp_path / "x"),
                 "--select-only"]) == 2
    assert "--select-only needs --select-lr" in capsys.readouterr().err
    # the refitted head is kept (experiments/finetune_data_size.py starts from it)
    head = load_model(tmp_path / "fit-head.pt", kind="grasp")
    assert head.record["split"]["train"] == sel["fit_rollouts"] and head.record["fit_head_of"] == str(out / "grasp.pt")
    assert head.record["metrics"]["validation"] == sel["head_validation"]
    with pytest.raises(SystemExit) as gone:  # the option is gone
        main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(data), "--out", str(tmp_path / "v"),
              "--fit-head", str(tmp_path / "fit-head.pt")])
    assert gone.value.code == 2
    assert main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(data), "--out", str(tmp_path / "y"),
                 "--select-lr", "1e-3", "--val-fraction", "0"]) == 2
    assert "validation fraction" in capsys.readouterr().err


@pytest.mark.slow
def test_the_finetuning_data_size_benchmark_uses_a_fraction_of_the_fit_rollouts(trained, data, tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    from bedtask.cli import main

    out, _ = trained
    assert main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(data), "--out", str(tmp_path / "sel"),
                 "--steps", "2", "--select-lr", "1e-3", "--select-only", "--val-fraction", "0.25",
                 "--threads", "1"]) == 0
    path = Path(__file__).resolve().parents[1] / "experiments" / "finetune_data_size.py"
    spec = importlib.util.spec_from_file_location("finetune_data_size", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    head = load_model(tmp_path / "sel" / "fit-head.pt")
    fit_r, val_r = head.record["split"]["train"], head.record["validation"]
    assert bench.main(["--fit-head", str(tmp_path / "sel" / "fit-head.pt"), "--data", str(data), "--fraction", "0.5",
                       "--steps", "2", "--threads", "1", "--out", str(tmp_path / "half")]) == 0
    res = json.loads((tmp_path / "half" / "result.json").read_text())
    assert set(res["used_rollouts"]) < set(fit_r) and not set(res["used_rollouts"]) & set(val_r)
    assert res["rollouts"] == len(res["used_rollouts"]) and 0 < res["rollouts"] < len(fit_r)
    assert res["validation"]["n"] > 0 and "| fit rollouts |" in capsys.readouterr().out
    assert load_model(tmp_path / "half" / "grasp.pt").record["split"]["train"] == res["used_rollouts"]
    assert bench.main(["--fit-head", str(out / "grasp.pt"), "--data", str(data), "--fraction", "0.5",
                       "--out", str(tmp_path / "x")]) == 2
    assert bench.main(["--fit-head", str(tmp_path / "sel" / "fit-head.pt"), "--data", str(data), "--fraction", "0",
                       "--out", str(tmp_path / "y")]) == 2


@pytest.mark.slow
def test_evaluate_scores_every_frame_of_an_unseen_test_set_and_refuses_a_seen_one(trained, data, tmp_path,
                                                                                  capsys):
    from bedtask.cli import main

    out, _ = trained
    fresh = make_dataset(tmp_path / "fresh", rollouts=3, frames=3, seed=7, first=100)
    assert main(["evaluate", "--data", str(fresh), "--models", str(out), "--out", str(tmp_path / "e"),
                 "--frames", "unseen", "--threads", "1"]) == 0  # no --no-ablations needed: none are run
    assert "unseen frames" in capsys.readouterr().out
    rep = json.loads((tmp_path / "e" / "evaluation.json").read_text())
    assert rep["frames"] == "unseen" and "ablation_size" not in rep and "ablation_frozen" not in rep
    rows = (tmp_path / "e" / "per_image.csv").read_text().splitlines()[1:]
    assert {r.split(",")[2] for r in rows} == set(Dataset.open(fresh).rollouts())  # every rollout
    assert len(rows) == len(Dataset.open(fresh).filter(labelled=True)) == rep["grasp"]["all"]["grasp_error_px"]["n"]
    assert rep["success"]["all"]["frames"] == len(Dataset.open(fresh))  # the success network is scored too
    # the training data itself, or a set sharing a rollout with it, is not unseen
    assert main(["evaluate", "--data", str(data), "--models", str(out), "--out", str(tmp_path / "no"),
                 "--frames", "unseen"]) == 2
    assert "rollouts" in (err := capsys.readouterr().err) and "trained or validated on" in err
    assert not (tmp_path / "no" / "per_image.csv").exists()


