"""The grasp network on RGB images (the paper's Section 5.3.1): preprocessing, banks, checkpoints, training,
evaluation and fine-tuning.  Depth stays the default, and a checkpoint without an ``input`` is a depth network."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from learning_data import make_dataset, tiny_checkpoint

from bedtask.cli import main
from bedtask.errors import ConfigError
from bedtask.learning.dataset import Dataset
from bedtask.learning.extractor import ExtractorSpec, build_extractor, save_extractor
from bedtask.learning.model import load_model
from bedtask.learning.nets import INPUT_SIZE
from bedtask.learning.preprocess import (
    Preprocessing,
    augment,
    black_dots,
    black_white_dots,
    image_of,
    preprocess_image,
    preprocess_rgb,
    scale_rgb,
)
from bedtask.learning.train import ImageBank, TrainConfig, network_inputs, train

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1), stem_width=8)
HEAD = {"conv_channels": [8, 8], "conv_strides": [2, 1], "fc": [32, 32]}
RGB = Preprocessing(size=INPUT_SIZE, input="rgb")


def _rgb(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (480, 640, 3), dtype=np.uint8)


# ----------------------------------------------------------------------------- preprocessing


def test_rgb_preprocessing_only_resizes_the_three_channels():
    img = _rgb()
    x = preprocess_rgb(img, RGB)
    assert x.shape == (224, 224, 3) and x.dtype == np.float32 and 0 <= x.min() and x.max() <= 255
    want = cv2.resize(img.astype(np.float32), (224, 224), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(x, want)  # no cut-off, no rescaling: the extractor normalises 0-255 itself
    assert not np.array_equal(x[..., 0], x[..., 1])  # the channels are the image's own, not triplicated
    np.testing.assert_array_equal(preprocess_image(img, RGB), x)
    with pytest.raises(ValueError, match="HxWx3 uint8"):
        scale_rgb(img.astype(np.float32))
    with pytest.raises(ValueError, match="HxWx3 uint8"):
        preprocess_rgb(img[..., 0], RGB)


def test_the_preprocessing_records_rgb_and_only_rgb():
    assert RGB.to_dict() == {"cutoff": 1.4, "size": [224, 224], "input": "rgb"}
    assert Preprocessing.from_dict(RGB.to_dict()) == RGB
    depth = Preprocessing(size=INPUT_SIZE)
    assert depth.to_dict() == {"cutoff": 1.4, "size": [224, 224]}  # as before RGB existed
    assert Preprocessing.from_dict({"cutoff": 1.4, "size": [224, 224]}).input == "depth"
    with pytest.raises(ValueError, match="input must be one of depth, rgb"):
        Preprocessing(input="ir")
    assert TrainConfig().to_dict().get("input") is None and TrainConfig(input="rgb").to_dict()["input"] == "rgb"
    assert TrainConfig.from_dict(TrainConfig(input="rgb").to_dict()).input == "rgb"
    with pytest.raises(ConfigError, match="input must be one of depth, rgb"):
        TrainConfig(input="ir").validate()


def test_image_of_picks_the_networks_image():
    class Obs:
        rgb, depth = _rgb(), np.ones((480, 640), np.float32)

    assert image_of(Obs, RGB) is Obs.rgb and image_of(Obs, Preprocessing()) is Obs.depth


def test_rgb_augmentation_is_the_depth_one_channel_by_channel():
    img = scale_rgb(np.full((480, 640, 3), 128, np.uint8))
    img[100:110, 500:510] = (250.0, 20.0, 20.0)  # a red patch at the label
    out = augment(img, (505.0, 105.0), np.random.default_rng(4))
    assert len(out) == 10 and out[5][2] == (639 - 505.0, 105.0)
    for name, a, (u, v) in out:
        assert a.shape == img.shape and a.dtype == np.float32 and 0 <= a.min() and a.max() <= 255
        assert a[int(v), int(round(u)), 0] > 150 and a[int(v), int(round(u)), 1] < 100, name  # still red there
    noisy = out[1][1] - img  # uniform noise, drawn per pixel and channel
    assert noisy.min() >= -4 and noisy.max() <= 4 and not np.array_equal(noisy[..., 0], noisy[..., 1])
    dots = black_dots(img, np.random.default_rng(2))
    black = (dots == 0).all(axis=2)  # a dot is a black pixel: all three channels
    assert black.mean() == pytest.approx(0.004, abs=1e-5) and ((dots == 0).any(axis=2) == black).all()
    bw = black_white_dots(img, np.random.default_rng(3))
    changed = (bw != img).any(axis=2)
    assert changed.mean() == pytest.approx(0.004, abs=2e-4)
    assert np.all((bw[changed] == 0).all(axis=1) | (bw[changed] == 255).all(axis=1))
    again = augment(img, (505.0, 105.0), np.random.default_rng(4))
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(out, again, strict=True))
    with pytest.raises(ValueError, match="HxW"):
        augment(np.zeros((4, 4, 2), np.float32), (0.0, 0.0), np.random.default_rng(0))


# ----------------------------------------------------------------------------- banks


@pytest.fixture(scope="module")
def blank(tmp_path_factory):
    """Frames whose depth image is the bare plane: the label shows in the RGB image only."""
    return make_dataset(tmp_path_factory.mktemp("blank"), rollouts=6, frames=2, blank_depth=True)


def test_network_inputs_and_the_image_bank_take_the_rgb_images(blank):
    ds = Dataset.open(blank).filter(rollouts=["hsr-00001"])
    items = list(network_inputs(ds, RGB, True, seed=0))
    assert len(items) == 10 * len(ds)
    np.testing.assert_array_equal(items[0][2], preprocess_rgb(ds.samples[0].rgb(), RGB))  # the original
    u, v = ds.samples[0].label
    assert items[5][3] == (640 - 1 - u, v)
    np.testing.assert_allclose(items[5][2], items[0][2][:, ::-1], atol=1e-3)  # the mirror of the RGB image
    bank = ImageBank.build(ds, RGB, True, seed=0)
    assert bank.images.shape == (10 * len(ds), 3, 224, 224) and bank.images.dtype == np.float16
    x = bank.inputs(np.array([0, 5]))
    assert x.shape == (2, 3, 224, 224) and x.dtype == torch.float32
    np.testing.assert_allclose(x[0].numpy().transpose(1, 2, 0), items[0][2], atol=0.25)  # float16 storage
    depth_bank = ImageBank.build(ds, Preprocessing(size=INPUT_SIZE), False, seed=0)
    assert depth_bank.images.shape == (len(ds), 224, 224)  # a depth bank is as it was


# ----------------------------------------------------------------------------- checkpoints


def test_an_rgb_checkpoint_takes_rgb_and_refuses_depth(tmp_path, monkeypatch):
    m = load_model(tiny_checkpoint(tmp_path / "rgb.pt", input="rgb"), kind="grasp")
    assert m.input == "rgb" and m.prep.input == "rgb" and m.record["preprocessing"]["input"] == "rgb"
    assert m.predict_points([_rgb()]).shape == (1, 2)
    with pytest.raises(ValueError, match=r"trained on 640x480 RGB images, got shape \(480, 640\)$"):
        m.predict_points([np.ones((480, 640), np.float32)])
    with pytest.raises(ValueError, match="trained on 640x480 RGB images, got 320x240"):
        m.predict_points([np.zeros((240, 320, 3), np.uint8)])
    with pytest.raises(ConfigError, match="trained on 640x480 RGB images; this camera's are 320x240"):
        m.check_camera((320, 240))
    seen = []
    real = preprocess_image

    def spy(image, prep):
        seen.append((image, prep.input))
        return real(image, prep)

    monkeypatch.setattr("bedtask.learning.model.preprocess_image", spy)
    img = _rgb(1)
    m.predict_points([img])
    assert len(seen) == 1 and seen[0][0] is img and seen[0][1] == "rgb"


def test_a_checkpoint_without_an_input_is_a_depth_network(tmp_path):
    path = tiny_checkpoint(tmp_path / "depth.pt")
    ckpt = torch.load(path, weights_only=True)
    assert "input" not in ckpt["preprocessing"]  # what every checkpoint from before RGB records
    m = load_model(path)
    assert m.input == "depth" and m.predict_points([np.full((480, 640), 1.2, np.float32)]).shape == (1, 2)
    with pytest.raises(ValueError, match="640x480 depth images"):
        m.predict_points([_rgb()])
    ckpt["preprocessing"]["input"] = "depth"  # said explicitly: the same
    torch.save(ckpt, tmp_path / "explicit.pt")
    assert load_model(tmp_path / "explicit.pt").input == "depth"
    ckpt["preprocessing"]["input"] = "ir"
    torch.save(ckpt, tmp_path / "ir.pt")
    with pytest.raises(ConfigError, match=r"^model checkpoint \S+ir\.pt is damaged or incompatible: preprocessing "
                                          r"input must be one of depth, rgb \(absent: depth\), got ir$"):
        load_model(tmp_path / "ir.pt")


def test_a_success_network_on_rgb_is_refused(tmp_path):
    path = tiny_checkpoint(tmp_path / "success.pt", kind="success", bias=(0.0,), input="rgb")
    with pytest.raises(ConfigError, match="only a grasp network can take rgb images"):
        load_model(path)


@pytest.mark.parametrize("argv, message", [
    (["train", "--data", "{tmp}", "--input", "rgb", "--kinds", "grasp,success"],
     "--input rgb trains the grasp network only"),
    (["train", "--data", "{tmp}/nowhere", "--input", "rgb"], "no manifest.csv"),  # --kinds defaults to grasp
])
def test_train_input_user_errors_are_one_line(argv, message, tmp_path, capsys):
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as bad:  # argparse's one line
        main(["train", "--data", str(tmp_path), "--input", "ir"])
    assert bad.value.code == 2 and "invalid choice: 'ir'" in capsys.readouterr().err


def test_train_refuses_an_rgb_success_network(blank, tmp_path):
    with pytest.raises(ConfigError, match="only the grasp network can take rgb images"):
        train(blank, tmp_path, TrainConfig(input="rgb"), kinds=("grasp", "success"))
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- training, end to end


@pytest.fixture(scope="module")
def rgb_trained(blank, tmp_path_factory):
    torch.manual_seed(0)
    ext = tmp_path_factory.mktemp("ext") / "small.pt"
    save_extractor(build_extractor(SMALL), ext)
    out = tmp_path_factory.mktemp("rgb")
    cfg = TrainConfig(holdout=0.2, folds=2, lrs=(1e-3,), regs=(0.0,), cv_steps=2, steps=200, batch=16, head=HEAD,
                      grasp_head={"type": "heatmap", "width": 8, "dilations": [1, 2], "members": 1},
                      extractor=str(ext), threads=1, input="rgb")
    return out, train(blank, out, cfg, kinds=("grasp",))


@pytest.mark.slow
def test_an_rgb_grasp_network_learns_where_the_depth_image_shows_nothing(rgb_trained, blank):
    out, summary = rgb_trained
    assert (out / "grasp.pt").is_file() and not (out / "success.pt").exists()
    m = load_model(out / "grasp.pt", kind="grasp")
    assert m.input == "rgb" and m.record["preprocessing"]["input"] == "rgb"
    assert m.record["config"]["input"] == "rgb" and summary["config"]["input"] == "rgb"
    assert json.loads((out / "train.json").read_text())["config"]["input"] == "rgb"
    seen = Dataset.open(blank).filter(rollouts=m.record["split"]["train"], labelled=True)
    labels = np.array([s.label for s in seen])
    pred = m.predict_points([m.image_of(s.observation()) for s in seen])
    err = np.hypot(*(pred - labels).T).mean()
    base = np.hypot(*(labels.mean(0) - labels).T).mean()  # a constant guess at the mean label
    assert err < 0.5 * base  # the depth images are bare planes: it can only have learnt from the RGB ones
    # the held-out figure from cached RGB features is what the checkpoint gives from RGB images
    test = Dataset.open(blank).filter(rollouts=m.record["split"]["test"], labelled=True)
    terr = np.hypot(*(m.predict_points([s.rgb() for s in test]) - np.array([s.label for s in test])).T)
    assert abs(terr.mean() - summary["grasp"]["held_out"]["error_px_mean"]) < 1.0


@pytest.mark.slow
def test_evaluate_and_finetune_an_rgb_checkpoint(rgb_trained, blank, tmp_path, capsys):
    out, summary = rgb_trained
    assert main(["evaluate", "--data", str(blank), "--models", str(out), "--out", str(tmp_path / "e"),
                 "--frozen-steps", "2", "--frozen-batch", "4", "--threads", "1"]) == 0
    rep = json.loads((tmp_path / "e" / "evaluation.json").read_text())
    assert rep["grasp_input"] == "rgb" and "success" not in rep and "ablation_frozen" in rep
    assert rep["grasp"]["all"]["grasp_error_px"]["mean"] == pytest.approx(
        summary["grasp"]["held_out"]["error_px_mean"], abs=1.0)  # fed RGB, as trained
    assert "Grasp network input: the RGB images" in (tmp_path / "e" / "report.md").read_text()
    assert main(["finetune", "--model", str(out / "grasp.pt"), "--data", str(blank), "--out", str(tmp_path / "f"),
                 "--steps", "2", "--threads", "1"]) == 0
    assert "held-out" in capsys.readouterr().out
    tuned = load_model(tmp_path / "f" / "grasp.pt", kind="grasp")
    assert tuned.input == "rgb" and tuned.record["config"]["finetune_steps"] == 2
    assert tuned.predict_points([_rgb()]).shape == (1, 2)
