"""The network module: extractor shapes, the frozen extractor, weight files, targets."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from bedtask.errors import ConfigError
from bedtask.learning.extractor import (
    SHIPPED_EXTRACTOR,
    ExtractorSpec,
    FeatureExtractor,
    build_extractor,
    load_extractor,
    save_extractor,
)
from bedtask.learning.heads import Head, HeatmapHead
from bedtask.learning.nets import INPUT_SIZE, PickNet, from_target, images_to_tensor, to_target

SMALL = ExtractorSpec("bedtask-tiny", 2, (8, 16), (1, 1), (2, 2), 8)  # fast: stride 8, 16 channels


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def images(b: int = 2, size: tuple[int, int] = INPUT_SIZE, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, size[1], size[0], generator=g) * 255


def randomise_bn(module: torch.nn.Module, seed: int = 0) -> None:
    """Give every BatchNorm non-trivial statistics and affine parameters, so state round trips are tested."""
    g = torch.Generator().manual_seed(seed)
    for m in module.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=g) + 0.5)
            m.bias.data.copy_(torch.randn(n, generator=g) * 0.1)


def torchvision_state_dict(ex: FeatureExtractor) -> dict[str, torch.Tensor]:
    """``ex``'s state in torchvision's ResNet-18 layout, with dummy layer4 and fc entries (and layer3 if absent)."""
    sd = dict(ex.state_dict())
    assert "conv1.weight" in sd and "layer1.0.conv1.weight" in sd and "layer2.0.downsample.0.weight" in sd
    widths = {2: 128, 3: 256, 4: 512}
    for layer in range(ex.spec.depth + 1, 5):
        c, p = widths[layer], widths[layer] // 2
        for b in range(2):
            cin = p if b == 0 else c
            sd[f"layer{layer}.{b}.conv1.weight"] = torch.randn(c, cin, 3, 3)
            sd[f"layer{layer}.{b}.conv2.weight"] = torch.randn(c, c, 3, 3)
            for bn in ("bn1", "bn2"):
                sd.update({f"layer{layer}.{b}.{bn}.{k}": torch.ones(c) for k in ("weight", "bias", "running_mean",
                                                                                   "running_var")})
                sd[f"layer{layer}.{b}.{bn}.num_batches_tracked"] = torch.tensor(0)
        sd[f"layer{layer}.0.downsample.0.weight"] = torch.randn(c, p, 1, 1)
        sd.update({f"layer{layer}.0.downsample.1.{k}": torch.ones(c) for k in ("weight", "bias", "running_mean",
                                                                                 "running_var")})
    sd["fc.weight"] = torch.randn(1000, 512)
    sd["fc.bias"] = torch.zeros(1000)
    return sd


# ----------------------------------------------------------------------------- shapes

@pytest.mark.parametrize("spec", [ExtractorSpec.tiny(), SMALL, ExtractorSpec.resnet18(2)],
                         ids=["tiny", "small", "resnet18-2"])
def test_extractor_output_matches_declared_channels_and_stride(spec):
    ex = build_extractor(spec)
    with torch.no_grad():
        f = ex(images(1))
    assert ex.out_channels == spec.out_channels and ex.stride == spec.stride
    assert f.shape == (1, ex.out_channels, INPUT_SIZE[1] // ex.stride, INPUT_SIZE[0] // ex.stride)
    assert ex.feature_size(*INPUT_SIZE) == (f.shape[3], f.shape[2])
    assert ex.feature_size(200, 150) == (ex(images(1, (200, 150))).shape[3], ex(images(1, (200, 150))).shape[2])


def test_default_specs():
    assert ExtractorSpec.tiny().stride == 8
    assert ExtractorSpec.resnet18(2).stride == 8 and ExtractorSpec.resnet18(2).out_channels == 128
    assert ExtractorSpec.resnet18(3).stride == 16 and ExtractorSpec.resnet18(3).out_channels == 256
    spec = ExtractorSpec.tiny()
    assert ExtractorSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(ConfigError, match="arch"):
        ExtractorSpec("vgg")
    with pytest.raises(ConfigError, match="widths"):
        ExtractorSpec(depth=2)
    with pytest.raises(ConfigError, match="resnet18"):
        ExtractorSpec("resnet18", 2, (64, 64), (2, 2), (1, 2), 64)


def test_head_and_picknet_output_shapes():
    head = Head(16, (28, 28), 2)
    assert head(torch.zeros(3, 16, 28, 28)).shape == (3, 2)
    with pytest.raises(ValueError, match="features"):
        head(torch.zeros(3, 16, 14, 14))
    ex = build_extractor(SMALL)
    grasp = PickNet("grasp", ex).eval()
    success = PickNet("success", copy.deepcopy(ex)).eval()
    x = images(3)
    assert grasp(x).shape == (3, 2)
    assert success(x).shape == (3, 1)
    small = PickNet("grasp", copy.deepcopy(ex), head_kwargs={"conv_channels": (8, 8), "fc": (16, 16)},
                    input_size=(128, 96))
    assert small(images(2, (128, 96))).shape == (2, 2)
    with pytest.raises(ValueError, match="expects"):
        small(x)
    with pytest.raises(ConfigError, match="kind"):
        PickNet("segment", ex)


# ----------------------------------------------------------------------------- heatmap head

def _peak(h: int, w: int, cells: dict[tuple[int, int], float]) -> torch.Tensor:
    s = torch.full((1, h, w), -30.0)
    for (r, c), v in cells.items():
        s[0, r, c] = v
    return s


def test_heatmap_head_decodes_the_best_cell_and_refines_between_neighbours():
    head = HeatmapHead(16, (28, 28))
    assert head(torch.zeros(3, 16, 28, 28)).shape == (3, 28, 28)
    with pytest.raises(ValueError, match="features"):
        head(torch.zeros(1, 16, 14, 14))
    # one peak: the centre of its cell, (c + 0.5) / w - 0.5
    p = head.decode(_peak(28, 28, {(5, 20): 10.0}))
    torch.testing.assert_close(p, torch.tensor([[20.5 / 28 - 0.5, 5.5 / 28 - 0.5]]))
    # two equal neighbours: half-way between their centres
    p = head.decode(_peak(28, 28, {(5, 20): 10.0, (5, 21): 10.0}))
    torch.testing.assert_close(p, torch.tensor([[21.0 / 28 - 0.5, 5.5 / 28 - 0.5]]))
    # a far second mode does not pull the point towards it (unlike an average)
    p = head.decode(_peak(28, 28, {(5, 20): 10.0, (25, 2): 9.0}))
    torch.testing.assert_close(p, torch.tensor([[20.5 / 28 - 0.5, 5.5 / 28 - 0.5]]))
    # at the border the clamped window does not count the edge cell twice
    p = head.decode(_peak(28, 28, {(0, 0): 10.0}))
    torch.testing.assert_close(p, torch.tensor([[0.5 / 28 - 0.5, 0.5 / 28 - 0.5]]))
    p = head.decode(_peak(28, 28, {(27, 27): 10.0, (27, 26): 10.0}))
    torch.testing.assert_close(p, torch.tensor([[27.0 / 28 - 0.5, 27.5 / 28 - 0.5]]))


def test_heatmap_target_and_loss():
    head = HeatmapHead(4, (12, 16), sigma=1.0)
    y = torch.tensor([[3.5 / 16 - 0.5, 7.5 / 12 - 0.5]])  # the centre of cell (row 7, column 3)
    t = head.target(y)
    assert t.shape == (1, 12 * 16) and float(t.sum()) == pytest.approx(1.0)
    assert int(t.argmax()) == 7 * 16 + 3
    # the loss is a divergence: zero for scores that are the target's log, positive otherwise
    assert float(head.loss(torch.log(t).reshape(1, 12, 16), y)) == pytest.approx(0.0, abs=1e-5)
    assert float(head.loss(torch.zeros(1, 12, 16), y)) > 1.0
    # decoding the target itself gives the label back (the Gaussian is symmetric about it)
    torch.testing.assert_close(head.decode(torch.log(t).reshape(1, 12, 16)), y, atol=1e-4, rtol=0)


def test_picknet_with_a_heatmap_head():
    ex = build_extractor(SMALL)
    net = PickNet("grasp", ex, head_kwargs={"type": "heatmap", "width": 8, "dilations": (1, 2)}).eval()
    x = images(2)
    out = net(x)
    assert out.shape == (2, 2) and bool((out.abs() <= 0.5).all())
    with torch.no_grad():
        raw = net.head_forward(net.features(x))
        assert raw.shape == (2, 28, 28)
        torch.testing.assert_close(net.decode(raw), out, rtol=0, atol=0)
    loss = net.loss(net.head_forward(net.features(x)), torch.zeros(2, 2))
    loss.backward()
    assert all(p.grad is not None for p in net.head.parameters())
    with_xy = PickNet("grasp", ex, head_kwargs={"type": "heatmap", "width": 8, "coords": True}).eval()
    assert with_xy.head.body[0].in_channels == ex.out_channels + 2 and with_xy(x).shape == (2, 2)
    with pytest.raises(ConfigError, match="regression head"):
        PickNet("success", ex, head_kwargs={"type": "heatmap"})
    with pytest.raises(ConfigError, match="head type"):
        PickNet("grasp", ex, head_kwargs={"type": "mixture"})
    with pytest.raises(ConfigError, match="heatmap head"):
        PickNet("grasp", ex, head_kwargs={"type": "heatmap", "fc": (16, 16)})
    with pytest.raises(ConfigError, match="dilations"):
        PickNet("grasp", ex, head_kwargs={"type": "heatmap", "dilations": ()})


def test_heatmap_ensemble_averages_its_members_and_trains_each_alone():
    torch.manual_seed(0)
    single = HeatmapHead(16, (28, 28), width=8, dilations=(1, 2))
    ens = HeatmapHead(16, (28, 28), width=8, dilations=(1, 2), members=3)
    # the members are grouped convolutions with a single head's names: single heads' checkpoints load as before
    assert set(single.state_dict()) == set(ens.state_dict())
    f = torch.randn(2, 16, 28, 28)
    raw = ens(f)
    assert raw.shape == (2, 3, 28, 28)
    assert not torch.allclose(raw[:, 0], raw[:, 1])  # initialised differently
    torch.testing.assert_close(ens.combine(raw), raw.mean(dim=1))
    torch.testing.assert_close(ens.decode(raw), ens.decode(raw.mean(dim=1)))
    assert ens.combine(raw[:, 0]).shape == (2, 28, 28)  # one map is left alone
    y = torch.tensor([[0.1, -0.2], [-0.3, 0.25]])
    # the loss is the sum of the members' own losses, so each member's gradient is its own
    parts = sum(ens.loss(raw[:, k], y) for k in range(3))
    torch.testing.assert_close(ens.loss(raw, y), parts)
    ens.loss(raw, y).backward()
    assert all(p.grad is not None for p in ens.parameters())
    with pytest.raises(ConfigError, match="members"):
        HeatmapHead(16, (28, 28), members=0)
    # member k alone is a single head: copy its slices of the grouped weights into one and compare
    k, w = 2, 8
    alone = HeatmapHead(16, (28, 28), width=8, dilations=(1, 2))
    sd = {}
    for name, v in ens.state_dict().items():  # output channels k·w ... (k+1)·w of each layer, score k
        sd[name] = v[slice(k, k + 1) if name.startswith("score.") else slice(k * w, (k + 1) * w)]
    alone.load_state_dict(sd)
    with torch.no_grad():
        torch.testing.assert_close(alone(f), ens(f)[:, k], atol=1e-5, rtol=0)


@pytest.mark.parametrize("spec", [SMALL, ExtractorSpec.resnet18(2)], ids=["small", "resnet18-2"])
def test_folded_extractor_computes_the_same_features_without_batchnorm(spec):
    ex = build_extractor(spec)
    randomise_bn(ex, seed=3)
    folded = ex.folded()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in ex.modules())  # the original is untouched
    assert not any(p.requires_grad for p in folded.parameters())
    x = images(2)
    with torch.no_grad():
        ref, out = ex(x), folded(x)
    assert ref.abs().max() > 0.1
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("kind,head", [("grasp", {"type": "heatmap", "width": 8, "dilations": (1, 2), "members": 3}),
                                       ("grasp", None), ("success", None)],
                         ids=["heatmap-ensemble", "regression", "success"])
def test_picknet_for_inference_gives_the_same_outputs(kind, head):
    ex = build_extractor(SMALL)
    randomise_bn(ex, seed=1)
    net = PickNet(kind, ex, head_kwargs=head).eval()
    before = copy.deepcopy(net.state_dict())
    x = images(3)
    fast = net.for_inference()
    assert fast.inference_copy and not fast.training
    assert not any(p.requires_grad for p in fast.parameters())
    with torch.no_grad():
        torch.testing.assert_close(fast.outputs(x), net.outputs(x), rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(fast(x), net(x), rtol=1e-4, atol=1e-5)
    # the original keeps its BatchNorm, its weights and its gradients' switch
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())
    net.unfreeze()
    assert all(p.requires_grad for p in net.parameters())


# ----------------------------------------------------------------------------- frozen extractor

def _step(net: PickNet, x: torch.Tensor) -> None:
    net.train()
    opt = torch.optim.Adam(net.trainable_parameters(), lr=1e-2)
    opt.zero_grad()
    net(x).square().mean().backward()
    opt.step()


def test_frozen_extractor_does_not_change_in_train_mode():
    ex = build_extractor(SMALL)
    randomise_bn(ex)
    net = PickNet("grasp", ex)
    before_ex = copy.deepcopy(ex.state_dict())
    before_head = copy.deepcopy(net.head.state_dict())
    _step(net, images(4))
    assert net.training and not net.extractor.training
    assert all(not p.requires_grad for p in net.extractor.parameters())
    for k, v in net.extractor.state_dict().items():  # weights and BatchNorm running statistics
        assert torch.equal(v, before_ex[k]), k
    assert any(not torch.equal(v, before_head[k]) for k, v in net.head.state_dict().items())
    assert {id(p) for p in net.trainable_parameters()} == {id(p) for p in net.head.parameters()}


def test_unfrozen_extractor_trains():
    ex = build_extractor(SMALL)
    net = PickNet("success", ex, freeze_extractor=False)
    before = copy.deepcopy(ex.state_dict())
    _step(net, images(4))
    assert net.extractor.training
    changed = {k for k, v in net.extractor.state_dict().items() if not torch.equal(v, before[k])}
    assert "conv1.weight" in changed and "bn1.running_mean" in changed


def test_unfreeze_trains_the_extractor_weights_but_keeps_its_batchnorm_statistics():
    ex = build_extractor(SMALL)
    randomise_bn(ex)
    net = PickNet("grasp", ex).unfreeze()
    before = copy.deepcopy(ex.state_dict())
    _step(net, images(4))
    assert net.training and not net.extractor.training and net.features(images(1)).requires_grad
    changed = {k for k, v in net.extractor.state_dict().items() if not torch.equal(v, before[k])}
    assert "conv1.weight" in changed and "bn1.weight" in changed
    assert not any("running" in k for k in changed)
    assert {id(p) for p in net.trainable_parameters()} == {id(p) for p in net.parameters()}
    assert PickNet("grasp", build_extractor(SMALL)).unfreeze(fixed_bn=False).train().extractor.training
    net.freeze().train()  # and back
    assert not net.extractor.training and not any(p.requires_grad for p in net.extractor.parameters())


def test_head_forward_of_features_equals_forward():
    net = PickNet("grasp", build_extractor(SMALL)).eval()
    x = images(2)
    with torch.no_grad():
        torch.testing.assert_close(net.head_forward(net.features(x)), net(x), rtol=0, atol=0)
    assert not net.features(x).requires_grad


# ----------------------------------------------------------------------------- weight files

def test_save_load_round_trip(tmp_path):
    ex = build_extractor(SMALL)
    randomise_bn(ex)
    path = save_extractor(ex, tmp_path / "sub" / "ex.pt", note="test", steps=3)
    loaded = load_extractor(path)
    assert loaded.spec == ex.spec and not loaded.training
    x = images(2)
    with torch.no_grad():
        assert torch.equal(loaded(x), ex(x))
    assert torch.load(path, weights_only=True)["record"] == {"note": "test", "steps": 3}
    save_extractor(ex, path, version=torch.__version__, n=np.int64(3), shape=(1, 2))  # plain-ified
    assert torch.load(path, weights_only=True)["record"] == {"version": str(torch.__version__), "n": 3,
                                                            "shape": [1, 2]}
    with pytest.raises(TypeError, match="plain"):
        save_extractor(ex, tmp_path / "never.pt", bad=object())
    assert not (tmp_path / "never.pt").exists()


@pytest.mark.parametrize("depth", [2, 3])
def test_torchvision_resnet18_state_dict_loads(tmp_path, depth):
    ex = build_extractor(ExtractorSpec.resnet18(depth))
    randomise_bn(ex, seed=depth)
    path = tmp_path / "resnet18-test.pth"
    torch.save(torchvision_state_dict(ex), path)
    loaded = load_extractor(path, resnet_depth=depth)
    assert loaded.spec.arch == "resnet18" and loaded.spec.depth == depth
    assert loaded.record is None  # a torchvision state_dict records nothing
    x = images(1)
    with torch.no_grad():
        assert torch.equal(loaded(x), ex(x))


def test_bad_files_raise_config_error_naming_the_path(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(ConfigError, match="no such file") as e:
        load_extractor(missing)
    assert str(missing) in str(e.value)

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"this is not a torch file\n" * 10)
    with pytest.raises(ConfigError, match="not a torch weights file") as e:
        load_extractor(garbage)
    assert str(garbage) in str(e.value) and "\n" not in str(e.value)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(ConfigError, match="not a torch weights file") as e:
        load_extractor(empty)
    assert str(empty) in str(e.value)

    pickled = tmp_path / "model.pt"
    torch.save(build_extractor(SMALL), pickled)  # a whole module, not a state_dict
    with pytest.raises(ConfigError, match="state_dict instead") as e:
        load_extractor(pickled)
    assert str(pickled) in str(e.value) and "\n" not in str(e.value)

    other = tmp_path / "other.pt"
    torch.save({"weight": torch.zeros(3)}, other)
    with pytest.raises(ConfigError, match="neither") as e:
        load_extractor(other)
    assert str(other) in str(e.value)

    ex = build_extractor(ExtractorSpec.resnet18(2))
    sd = torchvision_state_dict(ex)
    sd["layer1.0.conv1.weight"] = torch.zeros(64, 64, 5, 5)
    shapes = tmp_path / "shapes.pth"
    torch.save(sd, shapes)
    with pytest.raises(ConfigError, match="shape") as e:
        load_extractor(shapes, resnet_depth=2)
    assert str(shapes) in str(e.value) and "layer1.0.conv1.weight" in str(e.value)

    sd = torchvision_state_dict(ex)
    del sd["layer2.1.bn2.running_var"]
    partial = tmp_path / "partial.pth"
    torch.save(sd, partial)
    with pytest.raises(ConfigError, match="missing keys") as e:
        load_extractor(partial, resnet_depth=2)
    assert str(partial) in str(e.value)

    small = build_extractor(SMALL)
    bad = tmp_path / "bad-spec.pt"
    save_extractor(small, bad)
    obj = torch.load(bad, weights_only=True)
    obj["spec"]["widths"] = [8, 32]
    torch.save(obj, bad)
    with pytest.raises(ConfigError, match="shape") as e:
        load_extractor(bad)
    assert str(bad) in str(e.value)


def test_shipped_extractor_loads_and_is_small():
    assert SHIPPED_EXTRACTOR.is_file()
    assert SHIPPED_EXTRACTOR.stat().st_size < 3 * 1024 * 1024
    ex = load_extractor(None)
    assert ex.spec.arch == "bedtask-tiny" and ex.stride == 8 and not ex.training
    with torch.no_grad():
        f = ex(images(1))
    assert f.shape == (1, ex.out_channels, 28, 28) and torch.isfinite(f).all()
    record = torch.load(SHIPPED_EXTRACTOR, weights_only=True)["record"]
    assert record["task"].startswith("bedtask-synthetic") and record["steps"] > 0
    assert ex.record == record  # load_extractor keeps how the weights were made



def _conv_weights(ex) -> dict:
    return {k: v.clone() for k, v in ex.state_dict().items() if k.endswith("weight") and v.dim() == 4}



#: Of the first six pre-training scenes of ``default_rng(0)``, as the generator drew them before it was split into
#: one step per element: the element labels, the image's mean, the heat's sum, the edge cells, the mean depth
#: target and the gradient's absolute sum (OpenCV's filters may round differently elsewhere: hence the tolerances)
SCENES = [
    ([0, 1, 1, 1, 0, 0, 0], 191.2478, 87.1302, 156, 0.2525, 281.023),
    ([1, 0, 0, 1, 0, 1, 1], 84.8135, 12.046, 0, -0.16189, 123.51),
    ([1, 1, 0, 1, 1, 0, 0], 75.2852, 54.8647, 142, -0.20318, 185.389),
    ([0, 1, 1, 0, 1, 1, 1], 125.0642, 51.2948, 134, -0.0028, 171.231),
    ([1, 0, 1, 0, 1, 1, 1], 163.3635, 82.0412, 174, 0.15236, 244.871),
    ([0, 1, 0, 0, 1, 1, 0], 112.82, 35.1728, 123, -0.0565, 139.76),
]


def test_the_pretraining_scenes_are_drawn_as_they_were():
    from bedtask.learning.scenes import ELEMENTS, make_scene

    rng = np.random.default_rng(0)
    for labels, image, heat, edges, depth, grad in SCENES:
        x = make_scene(rng)
        assert x.image.shape == (224, 224) and x.heat.shape == (2, 28, 28) and len(x.labels) == len(ELEMENTS)
        assert x.labels.astype(int).tolist() == labels
        assert float(x.image.mean()) == pytest.approx(image, rel=1e-3)
        assert float(x.heat.sum()) == pytest.approx(heat, rel=1e-3, abs=1e-3)
        assert abs(int(x.edge.sum()) - edges) <= 2
        assert float(x.depth.mean()) == pytest.approx(depth, rel=1e-3, abs=1e-4)
        assert float(np.abs(x.grad).sum()) == pytest.approx(grad, rel=1e-3)

@pytest.mark.slow
def test_pretraining_continues_from_an_extractor_file(tmp_path):
    from bedtask.learning.pretrain import pretrain

    first = pretrain(tmp_path / "a.pt", steps=2, batch_size=2, val_images=2, spec=SMALL)
    start = _conv_weights(load_extractor(tmp_path / "a.pt"))
    # a vanishing learning rate: the continued run starts from, and stays at, the first run's weights
    rec = pretrain(tmp_path / "b.pt", steps=2, batch_size=2, lr=1e-12, val_images=2, init=tmp_path / "a.pt")
    after = _conv_weights(load_extractor(tmp_path / "b.pt"))
    assert all(torch.allclose(start[k], after[k], atol=1e-6) for k in start)
    assert rec["spec"] == first["spec"]
    assert rec["init"]["file_sha256"] == first["file_sha256"] and rec["init"]["steps"] == 2
    assert rec["images_seen_total"] == rec["images_seen"] + first["images_seen"] == 8
    # from scratch with the same seed, the weights are not the first run's
    pretrain(tmp_path / "c.pt", steps=2, batch_size=2, lr=1e-12, val_images=2, spec=SMALL, seed=1)
    fresh = _conv_weights(load_extractor(tmp_path / "c.pt"))
    assert not all(torch.allclose(start[k], fresh[k], atol=1e-6) for k in start)


@pytest.mark.slow
def test_pretraining_refuses_an_init_of_another_spec_or_a_resnet_file(tmp_path):
    from bedtask.learning.pretrain import pretrain

    pretrain(tmp_path / "a.pt", steps=1, batch_size=2, val_images=2, spec=SMALL)
    with pytest.raises(ConfigError, match="not the requested"):
        pretrain(tmp_path / "b.pt", steps=1, batch_size=2, val_images=2, spec=ExtractorSpec.tiny(),
                 init=tmp_path / "a.pt")
    resnet = tmp_path / "resnet.pth"
    torch.save(torchvision_state_dict(build_extractor(ExtractorSpec.resnet18(3))), resnet)
    with pytest.raises(ConfigError, match="not a torchvision state_dict"):
        pretrain(tmp_path / "b.pt", steps=1, batch_size=2, val_images=2, init=resnet)
    assert not (tmp_path / "b.pt").exists()


# ----------------------------------------------------------------------------- targets and inputs

def test_target_round_trip():
    assert np.allclose(to_target(320, 240), [0.0, 0.0])
    assert np.allclose(to_target(0, 480), [-0.5, 0.5])
    u, v = from_target(to_target(123.5, 401.25))
    assert isinstance(u, float) and u == pytest.approx(123.5) and v == pytest.approx(401.25)
    uu, vv = np.array([0.0, 100.0, 639.0]), np.array([5.0, 240.0, 479.0])
    t = to_target(uu, vv)
    assert t.shape == (3, 2)
    np.testing.assert_allclose(np.stack(from_target(t), -1), np.stack([uu, vv], -1))
    tt = to_target(torch.tensor(uu), torch.tensor(vv), width=224, height=224)
    assert isinstance(tt, torch.Tensor) and tt.shape == (3, 2)
    back = from_target(tt, width=224, height=224)
    torch.testing.assert_close(torch.stack(back, -1), torch.tensor(np.stack([uu, vv], -1), dtype=torch.float32))


def test_images_to_tensor():
    one = np.random.default_rng(0).uniform(0, 255, (224, 224, 3)).astype(np.float32)
    t = images_to_tensor(one)
    assert t.shape == (1, 3, 224, 224) and torch.equal(t[0, 1], torch.from_numpy(one[..., 1]))
    assert images_to_tensor([one, one]).shape == (2, 3, 224, 224)


def _old_pretraining_lr(lr: float, i: int, n: int, warmup: int = 50) -> float:
    """The hand-written schedule pre-training used before torch's scheduler (kept to pin the new one)."""
    import math

    if i < warmup:
        return lr * (i + 1) / warmup
    return lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, (i - warmup) / max(1, n - warmup)))))


@pytest.mark.parametrize(("lr", "total"), [(2e-3, 2), (2e-3, 50), (2e-3, 51), (1e-3, 400), (5e-4, 3000)])
def test_pretraining_learning_rates_are_the_warm_up_and_cosine_step_by_step(lr, total):
    from bedtask.learning.pretrain import lr_schedule

    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=lr)
    sched = lr_schedule(opt, total)
    got = []
    for _ in range(total):
        got.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    want = [_old_pretraining_lr(lr, i, total) for i in range(total)]
    assert got == pytest.approx(want, rel=1e-12, abs=0)
    # a total read at each step: fitted during the warm-up (as pre-training fits it to its time budget)
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=lr)
    n = {"total": None}
    sched = lr_schedule(opt, lambda: n["total"] or 10_000)
    got = []
    for i in range(total):
        if i == 15:
            n["total"] = total
        got.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert got == pytest.approx([_old_pretraining_lr(lr, i, total if i >= 15 else 10_000) for i in range(total)],
                                rel=1e-12, abs=0)
