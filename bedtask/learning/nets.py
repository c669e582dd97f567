"""The grasp and success networks of the paper's Section 4 and their pre-trained feature extractor.

The paper's network is a frozen, pre-trained feature extractor (YOLO trained on
Pascal VOC, 14×14×1024 features) followed by two convolution layers and two
dense layers (conv 3×3/256 stride 2, conv 3×3/256, FC 1024, FC 1024, leaky ReLU
0.1).  The *grasp network* regresses the pick point as ``(x/640 - 0.5, y/480 - 0.5)``;
the *success network*, of the same architecture, outputs one logit (is the side
covered enough).  Here the grasp network can also have a :class:`HeatmapHead`
(the default of ``bedtask train``): a score per feature cell, the best one taken.

No weights can be downloaded here, so the extractor is either

* ``"bedtask-tiny"`` — a small ResNet-style network (stride 8) that the project
  pre-trains itself on a synthetic depth-image task (:mod:`bedtask.learning.pretrain`)
  and ships as ``bedtask/models/extractor.pt`` (:func:`load_extractor` with no path); or
* ``"resnet18"`` — torchvision's ResNet-18, truncated after ``layer2`` or ``layer3``,
  loaded from a user's local ``state_dict`` file (such as the official
  ``resnet18-f37072fd.pth``).  The architecture is written here with torchvision's
  parameter names, so torchvision itself is not needed.

Inputs everywhere are ``(B, 3, H, W)`` float32 images with values in [0, 255]:
the preprocessed, triplicated depth image of :mod:`bedtask.learning.preprocess`
(use ``Preprocessing(size=INPUT_SIZE)``), or the resized RGB image for a grasp network trained on RGB
(``Preprocessing(size=INPUT_SIZE, input="rgb")``; the network itself does not know which it sees: the
checkpoint's preprocessing says).  The extractor normalises internally.

Importing this module has no side effects (it sets no torch thread counts).
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from bedtask.errors import ConfigError

#: ``(width, height)`` of the network input.  The dataset's depth images are 640×480.
INPUT_SIZE: tuple[int, int] = (224, 224)

#: Width and height of the camera images the pick-point targets are normalised by.
IMAGE_WIDTH, IMAGE_HEIGHT = 640, 480

#: Leaky-ReLU slope of the paper's layers.
LEAKY_SLOPE = 0.1

#: Marker of the files written by :func:`save_extractor`.
FILE_FORMAT = "bedtask-extractor"

#: The shipped, self-pre-trained extractor.
SHIPPED_EXTRACTOR = Path(__file__).resolve().parent.parent / "models" / "extractor.pt"

#: ImageNet channel statistics (on a [0, 1] scale), used by torchvision's ResNet-18.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

ARCHS = ("bedtask-tiny", "resnet18")

_RESNET18_WIDTHS = (64, 128, 256, 512)
_RESNET18_BLOCKS = (2, 2, 2, 2)
_RESNET18_STRIDES = (1, 2, 2, 2)


# ----------------------------------------------------------------------------- spec

@dataclass(frozen=True)
class ExtractorSpec:
    """The architecture of a :class:`FeatureExtractor`.

    ``arch`` is ``"bedtask-tiny"`` (stem: conv 5×5 stride 2, no max-pool) or
    ``"resnet18"`` (torchvision's stem: conv 7×7 stride 2 + max-pool 3×3 stride 2).
    ``depth`` residual stages are kept; ``widths``, ``blocks`` and ``strides`` give
    each kept stage's channels, number of basic blocks and stride (one entry per
    stage).  ``mean`` and ``std`` (per channel, on a [0, 1] scale) normalise the
    [0, 255] input.  Use :meth:`tiny` and :meth:`resnet18` for the two standard forms.
    """

    arch: str = "bedtask-tiny"
    depth: int = 3
    widths: tuple[int, ...] = (32, 64, 96)
    blocks: tuple[int, ...] = (1, 1, 2)
    strides: tuple[int, ...] = (2, 2, 1)
    stem_width: int = 24
    mean: tuple[float, ...] = field(default=IMAGENET_MEAN)
    std: tuple[float, ...] = field(default=IMAGENET_STD)

    def __post_init__(self) -> None:
        for name in ("widths", "blocks", "strides", "mean", "std"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.arch not in ARCHS:
            raise ConfigError(f"extractor arch must be one of {', '.join(ARCHS)}, got {self.arch!r}")
        if not 1 <= self.depth <= 4:
            raise ConfigError(f"extractor depth must be 1-4 residual stages, got {self.depth}")
        for name in ("widths", "blocks", "strides"):
            value = getattr(self, name)
            if len(value) != self.depth or not all(isinstance(v, int) and v >= 1 for v in value):
                raise ConfigError(f"extractor {name} must be {self.depth} positive integers, got {value}")
        if len(self.mean) != 3 or len(self.std) != 3 or not all(s > 0 for s in self.std):
            raise ConfigError(f"extractor mean/std must be 3 values (std > 0), got {self.mean}, {self.std}")
        if self.stem_width < 1:
            raise ConfigError(f"extractor stem_width must be positive, got {self.stem_width}")
        if self.arch == "resnet18":
            d = self.depth
            if (self.widths, self.blocks, self.strides, self.stem_width) != (
                _RESNET18_WIDTHS[:d], _RESNET18_BLOCKS[:d], _RESNET18_STRIDES[:d], 64
            ):
                raise ConfigError("a resnet18 extractor spec must keep ResNet-18's widths, blocks and strides")

    @classmethod
    def tiny(cls) -> ExtractorSpec:
        """The shipped extractor's architecture (stride 8, 96 channels)."""
        return cls()

    @classmethod
    def resnet18(cls, depth: int = 3) -> ExtractorSpec:
        """torchvision's ResNet-18 truncated after ``layer{depth}`` (stride 8 for depth 2, 16 for depth 3)."""
        if not 1 <= depth <= 4:
            raise ConfigError(f"resnet18 depth must be 1-4 (keep layer1..layer{{depth}}), got {depth}")
        return cls(
            "resnet18", depth, _RESNET18_WIDTHS[:depth], _RESNET18_BLOCKS[:depth], _RESNET18_STRIDES[:depth], 64,
        )

    @property
    def stride(self) -> int:
        """Total down-sampling of the extractor."""
        stem = 4 if self.arch == "resnet18" else 2
        return stem * math.prod(self.strides)

    @property
    def out_channels(self) -> int:
        """Channels of the feature map."""
        return self.widths[-1]

    def to_dict(self) -> dict:
        """JSON- and ``weights_only``-friendly form."""
        return {
            "arch": self.arch, "depth": self.depth, "widths": list(self.widths), "blocks": list(self.blocks),
            "strides": list(self.strides), "stem_width": self.stem_width,
            "mean": list(self.mean), "std": list(self.std),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> ExtractorSpec:
        """Inverse of :meth:`to_dict`; raises :class:`ConfigError` on a malformed dict."""
        try:
            return cls(
                str(d["arch"]), int(d["depth"]), tuple(int(x) for x in d["widths"]),
                tuple(int(x) for x in d["blocks"]), tuple(int(x) for x in d["strides"]), int(d["stem_width"]),
                tuple(float(x) for x in d["mean"]), tuple(float(x) for x in d["std"]),
            )
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, ConfigError):
                raise
            raise ConfigError(f"malformed extractor spec {dict(d) if isinstance(d, Mapping) else d!r}: {e}") from None


# ----------------------------------------------------------------------------- extractor

class BasicBlock(nn.Module):
    """torchvision's ResNet basic block (two 3×3 convolutions and a shortcut), with its parameter names."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm2d(out_ch))

    def forward(self, x: Tensor) -> Tensor:
        """``relu(bn2(conv2(relu(bn1(conv1(x))))) + shortcut(x))``."""
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class FeatureExtractor(nn.Module):
    """A ResNet-style feature extractor: stem, then ``spec.depth`` residual stages.

    Parameter names follow torchvision's ResNet (``conv1``, ``bn1``, ``layer1.0.conv1``, ...),
    so a torchvision ResNet-18 ``state_dict`` loads into ``ExtractorSpec.resnet18(depth)``.
    :meth:`forward` takes ``(B, 3, H, W)`` images in [0, 255] and returns
    ``(B, out_channels, ceil(H/stride), ceil(W/stride))`` features (exactly ``H/stride`` when it divides).
    """

    def __init__(self, spec: ExtractorSpec) -> None:
        super().__init__()
        self.spec = spec
        self.out_channels = spec.out_channels
        self.stride = spec.stride
        #: how the weights were made, as :func:`load_extractor` read it from a bedtask extractor file (``None``
        #: for random weights or a torchvision state_dict)
        self.record: dict | None = None
        mean = torch.tensor(spec.mean, dtype=torch.float32).view(1, 3, 1, 1) * 255.0
        std = torch.tensor(spec.std, dtype=torch.float32).view(1, 3, 1, 1) * 255.0
        # not persistent: a torchvision state_dict has no such entries
        self.register_buffer("mean", mean, persistent=False)
        self.register_buffer("std", std, persistent=False)
        if spec.arch == "resnet18":
            self.conv1 = nn.Conv2d(3, spec.stem_width, 7, 2, 3, bias=False)
            self.maxpool: nn.Module = nn.MaxPool2d(3, 2, 1)
        else:
            self.conv1 = nn.Conv2d(3, spec.stem_width, 5, 2, 2, bias=False)
            self.maxpool = nn.Identity()
        self.bn1 = nn.BatchNorm2d(spec.stem_width)
        self.relu = nn.ReLU(inplace=True)
        in_ch = spec.stem_width
        for i, (width, n, stride) in enumerate(zip(spec.widths, spec.blocks, spec.strides, strict=True)):
            blocks = [BasicBlock(in_ch, width, stride)] + [BasicBlock(width, width) for _ in range(n - 1)]
            self.add_module(f"layer{i + 1}", nn.Sequential(*blocks))
            in_ch = width
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: Tensor) -> Tensor:
        """Features of ``(B, 3, H, W)`` images in [0, 255]."""
        x = (x - self.mean) / self.std
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for i in range(self.spec.depth):
            x = getattr(self, f"layer{i + 1}")(x)
        return x

    def folded(self) -> FeatureExtractor:
        """A copy for inference only, with every BatchNorm folded into the convolution before it.

        In eval mode a BatchNorm is an affine map per channel, so ``bn(conv(x))`` is one convolution with
        the weights scaled and a bias; the copy computes the same features (to float rounding) without the
        extra passes over each feature map.  Its BatchNorm layers are identities, so it cannot be trained
        or saved as an extractor: keep the original for that."""
        ext = copy.deepcopy(self).eval()
        with torch.no_grad():
            ext.bn1 = _fold_batchnorm(ext.conv1, ext.bn1)
            for block in ext.modules():
                if isinstance(block, BasicBlock):
                    block.bn1 = _fold_batchnorm(block.conv1, block.bn1)
                    block.bn2 = _fold_batchnorm(block.conv2, block.bn2)
                    if block.downsample is not None:
                        conv, bn = block.downsample
                        block.downsample = nn.Sequential(conv, _fold_batchnorm(conv, bn))
        for p in ext.parameters():
            p.requires_grad_(False)
        return ext

    def feature_size(self, width: int, height: int) -> tuple[int, int]:
        """``(width, height)`` of the feature map for an input of ``width × height``."""

        def conv(n: int, k: int, s: int, p: int) -> int:
            return (n + 2 * p - k) // s + 1

        out = []
        for n in (width, height):
            if self.spec.arch == "resnet18":
                n = conv(conv(n, 7, 2, 3), 3, 2, 1)
            else:
                n = conv(n, 5, 2, 2)
            for s in self.spec.strides:
                n = conv(n, 3, s, 1)
            out.append(n)
        return out[0], out[1]


def _fold_batchnorm(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Identity:
    """Fold the eval-mode ``bn`` that follows ``conv`` into ``conv``'s weight and bias (in place); the
    identity that takes ``bn``'s place."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    bias = bn.bias - bn.running_mean * scale
    if conv.bias is not None:
        bias = bias + conv.bias * scale
    conv.weight = nn.Parameter(conv.weight * scale.reshape(-1, 1, 1, 1))
    conv.bias = nn.Parameter(bias)
    return nn.Identity()


def build_extractor(spec: ExtractorSpec) -> FeatureExtractor:
    """A randomly initialised :class:`FeatureExtractor` of ``spec`` (in eval mode)."""
    return FeatureExtractor(spec).eval()


def save_extractor(extractor: FeatureExtractor, path: str | Path, **record: Any) -> Path:
    """Write ``{"format": "bedtask-extractor", "spec", "state_dict", "record"}`` to ``path`` with ``torch.save``.

    ``record`` (how the weights were made) must hold plain Python values
    (numbers, strings, lists, dicts) so that the file loads with ``weights_only=True``.
    Returns the path written.
    """
    path = Path(path)
    plain = _plain(record)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").clone().contiguous() for k, v in extractor.state_dict().items()}
    torch.save({"format": FILE_FORMAT, "version": 1, "spec": extractor.spec.to_dict(), "state_dict": state,
                "record": plain}, path)
    return path


def _plain(value: Any, where: str = "record") -> Any:
    """``value`` as plain Python (what ``torch.load(weights_only=True)`` accepts); TypeError otherwise."""
    if value is None or type(value) in (bool, int, float, str):
        return value
    if isinstance(value, (str, np.str_)):  # e.g. torch.__version__, a str subclass
        return str(value)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise TypeError(f"save_extractor: {where} is a {type(value).__name__}; records hold plain values only")


def _is_torchvision_resnet(sd: Mapping) -> bool:
    return all(k in sd for k in ("conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight"))


def _one_line(e: BaseException, limit: int = 160) -> str:
    text = [t.strip() for t in re.sub(r"\x1b\[[0-9;]*m", "", str(e)).splitlines() if t.strip()]
    first = text[0] if text else ""
    if len(first) > limit:
        first = first[: limit - 3] + "..."
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def _load_failure(e: BaseException) -> str:
    """One line saying why ``torch.load(weights_only=True)`` failed."""
    lines = [t.strip() for t in re.sub(r"\x1b\[[0-9;]*m", "", str(e)).splitlines() if t.strip()]
    for t in lines:
        if "Unsupported global" in t:
            name = t.split("GLOBAL", 1)[-1].split(" was ")[0].strip()
            return (f"holds Python objects that weights-only loading refuses ({name}; a pickled model?) - "
                    "save its state_dict instead")
    for i, t in enumerate(lines):  # the unpickler's own complaint follows this line
        if t.endswith("WeightsUnpickler error:") and i + 1 < len(lines):
            return f"not a torch weights file ({lines[i + 1][:160]})"
    return f"not a torch weights file ({_one_line(e)})"


def load_extractor(path: str | Path | None = None, *, resnet_depth: int = 3) -> FeatureExtractor:
    """Load a feature extractor (in eval mode) from a local weights file.

    ``path`` is ``None`` for the shipped, self-pre-trained extractor
    (``bedtask/models/extractor.pt``), a file written by :func:`save_extractor`,
    or a torchvision ResNet-18 ``state_dict`` saved with ``torch.save`` (such as
    ``resnet18-f37072fd.pth``), which is truncated after ``layer{resnet_depth}``
    (2 or 3 are the useful choices); its ``layer4``/``fc`` entries beyond the kept
    stages are ignored.  The extractor's ``record`` is the bedtask file's record
    (``None`` for torchvision).  A missing file, a file that is not a torch file, or
    wrong keys or shapes raise :class:`ConfigError` naming the path.
    """
    path = SHIPPED_EXTRACTOR if path is None else Path(path)
    where = f"extractor weights {path}"
    if not path.is_file():
        raise ConfigError(f"{where}: no such file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds (UnpicklingError, RuntimeError, EOFError, ...)
        raise ConfigError(f"{where}: {_load_failure(e)}") from None
    if not isinstance(obj, Mapping):
        raise ConfigError(f"{where}: expected a dict (state_dict or bedtask extractor file), got {type(obj).__name__}")
    if obj.get("format") == FILE_FORMAT:
        try:
            spec = ExtractorSpec.from_dict(obj["spec"])
        except (KeyError, ConfigError) as e:
            raise ConfigError(f"{where}: bad spec ({e})") from None
        state = obj.get("state_dict")
        if not isinstance(state, Mapping):
            raise ConfigError(f"{where}: no state_dict in the bedtask extractor file")
        ignore: tuple[str, ...] = ()
        record = dict(obj.get("record") or {})
    elif _is_torchvision_resnet(obj):
        try:
            spec = ExtractorSpec.resnet18(resnet_depth)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        state = obj
        ignore = ("fc.",) + tuple(f"layer{i}." for i in range(resnet_depth + 1, 5))
        record = None
    else:
        keys = ", ".join(list(map(str, obj.keys()))[:4])
        raise ConfigError(f"{where}: neither a bedtask extractor file nor a torchvision ResNet-18 state_dict "
                          f"(keys: {keys}{', ...' if len(obj) > 4 else ''})")
    extractor = FeatureExtractor(spec)
    _load_state(extractor, state, ignore, where)
    extractor.record = record
    return extractor.eval()


def _load_state(module: nn.Module, state: Mapping, ignore: tuple[str, ...], where: str) -> None:
    own = module.state_dict()
    kept = {}
    unexpected = []
    for k, v in state.items():
        k = str(k)
        if k.startswith(ignore):
            continue
        if k not in own:
            unexpected.append(k)
            continue
        if not isinstance(v, Tensor):
            raise ConfigError(f"{where}: entry {k} is a {type(v).__name__}, not a tensor")
        if tuple(v.shape) != tuple(own[k].shape):
            raise ConfigError(f"{where}: {k} has shape {tuple(v.shape)}, expected {tuple(own[k].shape)} "
                              f"for a {module.spec.arch} extractor")  # type: ignore[union-attr]
        kept[k] = v
    missing = [k for k in own if k not in kept]
    if unexpected:
        raise ConfigError(f"{where}: unexpected keys for a {module.spec.arch} extractor: "  # type: ignore[union-attr]
                          f"{', '.join(unexpected[:4])}{', ...' if len(unexpected) > 4 else ''}")
    if missing:
        raise ConfigError(f"{where}: missing keys: {', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''}")
    try:
        module.load_state_dict(kept, strict=True)
    except RuntimeError as e:  # dtype trouble and the like
        raise ConfigError(f"{where}: {_one_line(e)}") from None


# ----------------------------------------------------------------------------- head and networks

class Head(nn.Module):
    """The layers trained on top of the frozen extractor: two convolutions and two dense layers.

    ``conv(in_channels -> conv_channels[0], 3×3, stride conv_strides[0])``, ``conv(-> conv_channels[1],
    3×3, stride conv_strides[1])``, flatten, ``FC fc[0]``, ``FC fc[1]``, then a linear output of
    ``out_dim`` — leaky ReLU (slope 0.1) after each hidden layer, as in the paper (whose sizes are
    256, 256, 1024, 1024 on 14×14 YOLO features).  ``in_hw`` is the feature map's ``(height, width)``.
    ``dropout`` (default 0) is applied before each dense layer.
    """

    def __init__(
        self,
        in_channels: int,
        in_hw: tuple[int, int],
        out_dim: int,
        conv_channels: Sequence[int] = (64, 64),
        conv_strides: Sequence[int] = (2, 1),
        fc: Sequence[int] = (256, 256),
        negative_slope: float = LEAKY_SLOPE,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if len(conv_channels) != 2 or len(conv_strides) != 2 or len(fc) != 2:
            raise ConfigError("Head takes two conv_channels, two conv_strides and two fc sizes")
        h, w = (int(v) for v in in_hw)
        self.in_channels, self.in_hw, self.out_dim = int(in_channels), (h, w), int(out_dim)
        layers: list[nn.Module] = []
        ch = self.in_channels
        for c, s in zip(conv_channels, conv_strides, strict=True):
            layers += [nn.Conv2d(ch, int(c), 3, int(s), 1), nn.LeakyReLU(negative_slope, inplace=True)]
            ch = int(c)
            h, w = (h - 1) // int(s) + 1, (w - 1) // int(s) + 1
        self.conv = nn.Sequential(*layers)
        flat = ch * h * w
        dense: list[nn.Module] = []
        for n in fc:
            if dropout > 0:
                dense.append(nn.Dropout(dropout))
            dense += [nn.Linear(flat, int(n)), nn.LeakyReLU(negative_slope, inplace=True)]
            flat = int(n)
        self.fc = nn.Sequential(*dense)
        self.out = nn.Linear(flat, self.out_dim)

    def forward(self, features: Tensor) -> Tensor:
        """``(B, in_channels, H, W)`` features -> ``(B, out_dim)``."""
        if tuple(features.shape[-2:]) != self.in_hw or features.shape[1] != self.in_channels:
            raise ValueError(f"Head expects (B, {self.in_channels}, {self.in_hw[0]}, {self.in_hw[1]}) features, "
                             f"got {tuple(features.shape)}")
        return self.out(self.fc(torch.flatten(self.conv(features), 1)))


class HeatmapHead(nn.Module):
    """A fully convolutional pick-point head: a score for every feature cell, the pick point at the best one.

    ``conv(in_channels -> width, 3×3)`` then one 3×3 convolution of ``width`` channels per entry of
    ``dilations`` after the first (dilated, so that the last layer sees the context that tells one
    corner from another), leaky ReLU (slope 0.1) after each, and a 1×1 convolution to one score per
    cell.  The output of :meth:`forward` is the ``(B, h, w)`` score map; :meth:`decode` turns it into
    the normalised pick point ``(x/W - 0.5, y/H - 0.5)`` of the best-scoring cell, refined by a
    soft-argmax over its 3×3 neighbourhood (sub-cell precision), and :meth:`loss` is the Kullback-Leibler
    divergence of the softmax over all cells from a Gaussian of ``sigma`` cells around the label (the
    cross-entropy less the target's own entropy, so that a perfect score map has loss 0).
    With ``coords`` two channels holding each cell's x and y (in [-1, 1]) are appended to the features
    (CoordConv), so that the scores can depend on where a cell is in the image, not only on what it sees.

    Unlike regressing ``(x, y)`` with dense layers, which answers the *mean* of the places a label
    can be (between two corners, often on bare sheet), the score map picks the most likely one.

    With ``members`` K > 1 the head is an ensemble of K such score heads, initialised differently:
    :meth:`forward` returns their ``(B, K, h, w)`` score maps, :meth:`combine` averages them (the
    logits) into one ``(B, h, w)`` map, which :meth:`decode` decodes, and :meth:`loss` is the *sum*
    of the members' losses, so that each member trains exactly as it would alone on the same batches.
    """

    def __init__(
        self,
        in_channels: int,
        in_hw: tuple[int, int],
        out_dim: int = 2,
        width: int = 32,
        dilations: Sequence[int] = (1, 2, 4, 1),
        sigma: float = 1.0,
        coords: bool = False,
        members: int = 1,
        negative_slope: float = LEAKY_SLOPE,
    ) -> None:
        super().__init__()
        if int(out_dim) != 2:
            raise ConfigError("a heatmap head predicts a pick point (out_dim 2); the success network needs "
                              "the regression head")
        if not dilations or not all(isinstance(d, int) and d >= 1 for d in dilations):
            raise ConfigError(f"heatmap head dilations must be positive integers, got {tuple(dilations)}")
        if int(width) < 1 or not float(sigma) > 0:
            raise ConfigError(f"heatmap head width must be positive and sigma > 0, got {width}, {sigma}")
        if not isinstance(members, int) or members < 1:
            raise ConfigError(f"heatmap head members must be a positive integer, got {members!r}")
        self.in_channels, self.in_hw, self.out_dim = int(in_channels), tuple(int(v) for v in in_hw), 2
        self.sigma, self.coords, self.members = float(sigma), bool(coords), int(members)

        # the K members run as one network of grouped convolutions: member k owns channels k·width ...
        # (k+1)·width of every layer and score k, so the members never mix and each is initialised and trained
        # exactly as a head of its own.  With K = 1 these are a single head's layers (old checkpoints load).
        k, ch = self.members, self.in_channels + 2 * self.coords
        layers: list[nn.Module] = []
        for i, d in enumerate(dilations):
            layers += [nn.Conv2d(ch, k * int(width), 3, 1, int(d), dilation=int(d), groups=1 if i == 0 else k),
                       nn.LeakyReLU(negative_slope, inplace=True)]
            ch = k * int(width)
        self.body = nn.Sequential(*layers)
        self.score = nn.Conv2d(ch, k, 1, groups=k)
        h, w = self.in_hw
        self.register_buffer("_xs", (torch.arange(w, dtype=torch.float32) + 0.5) / w - 0.5, persistent=False)
        self.register_buffer("_ys", (torch.arange(h, dtype=torch.float32) + 0.5) / h - 0.5, persistent=False)
        grid = torch.stack([(2 * self._xs)[None, :].expand(h, w), (2 * self._ys)[:, None].expand(h, w)])
        self.register_buffer("_grid", grid[None].contiguous(), persistent=False)

    def forward(self, features: Tensor) -> Tensor:
        """``(B, in_channels, h, w)`` features -> ``(B, h, w)`` scores (logits of the softmax over cells), or
        ``(B, members, h, w)``, one map per member, for an ensemble."""
        if tuple(features.shape[-2:]) != self.in_hw or features.shape[1] != self.in_channels:
            raise ValueError(f"HeatmapHead expects (B, {self.in_channels}, {self.in_hw[0]}, {self.in_hw[1]}) "
                             f"features, got {tuple(features.shape)}")
        if self.coords:
            features = torch.cat([features, self._grid.expand(len(features), -1, -1, -1)], dim=1)
        scores = self.score(self.body(features))
        return scores[:, 0] if self.members == 1 else scores

    def combine(self, scores: Tensor) -> Tensor:
        """The one ``(B, h, w)`` score map of :meth:`forward`'s output: an ensemble's members' logits averaged."""
        return scores.mean(dim=1) if scores.dim() == 4 else scores

    def decode(self, scores: Tensor, tie: float = 0.0) -> Tensor:
        """``(B, h, w)`` scores (or an ensemble's ``(B, K, h, w)``, see :meth:`combine`) -> ``(B, 2)``
        normalised pick points: the best cell, refined over its 3×3.

        With ``tie`` > 0 every cell whose score lies within ``tie`` of the best counts as tied with it and the
        first of them in row-major order is taken, so that two cells which score alike up to float noise
        (another CPU's rounding) are not told apart by that noise (0: the best cell, the first of equal ones)."""
        scores = self.combine(scores)
        b, h, w = scores.shape
        flat = scores.reshape(b, -1)
        if tie > 0:  # argmax of a boolean mask: the first cell within `tie` of the best
            best = (flat >= flat.max(dim=1, keepdim=True).values - tie).to(torch.uint8).argmax(dim=1)
        else:
            best = flat.argmax(dim=1)
        cy, cx = best // w, best % w
        offs = torch.arange(-1, 2, device=scores.device)
        yy = (cy[:, None] + offs[None]).clamp(0, h - 1)  # (B, 3)
        xx = (cx[:, None] + offs[None]).clamp(0, w - 1)
        rows = torch.arange(b, device=scores.device)[:, None, None]
        win = scores[rows, yy[:, :, None], xx[:, None, :]]  # (B, 3, 3)
        # a clamped (repeated) border cell must not count twice
        valid = ((cy[:, None] + offs[None]) == yy)[:, :, None] & ((cx[:, None] + offs[None]) == xx)[:, None, :]
        p = torch.softmax(win.masked_fill(~valid, float("-inf")).reshape(b, 9), dim=1).reshape(b, 3, 3)
        x = (p * self._xs[xx][:, None, :]).sum(dim=(1, 2))
        y = (p * self._ys[yy][:, :, None]).sum(dim=(1, 2))
        return torch.stack([x, y], dim=1)

    def target(self, y: Tensor) -> Tensor:
        """``(B, 2)`` normalised labels -> ``(B, h·w)`` target distributions (a Gaussian of ``sigma`` cells)."""
        h, w = self.in_hw
        gx = (y[:, 0] + 0.5) * w - 0.5  # the label in cell units (cell centres at integers)
        gy = (y[:, 1] + 0.5) * h - 0.5
        cx = torch.arange(w, dtype=y.dtype, device=y.device)
        cy = torch.arange(h, dtype=y.dtype, device=y.device)
        g = torch.exp(-((cx[None, None, :] - gx[:, None, None]) ** 2 + (cy[None, :, None] - gy[:, None, None]) ** 2)
                      / (2 * self.sigma ** 2))
        g = g.reshape(len(y), -1)
        return g / g.sum(dim=1, keepdim=True).clamp_min(1e-12)

    def loss(self, scores: Tensor, y: Tensor) -> Tensor:
        """KL divergence of the softmax over cells from :meth:`target` (mean over the batch; 0 is perfect);
        for an ensemble's ``(B, K, h, w)`` scores, the sum of the K members' divergences."""
        t = self.target(y)
        if scores.dim() == 4:
            logp = torch.log_softmax(scores.reshape(len(scores), scores.shape[1], -1), dim=2)
            return (torch.special.xlogy(t, t)[:, None] - t[:, None] * logp).sum(dim=2).mean(dim=0).sum()
        logp = torch.log_softmax(scores.reshape(len(scores), -1), dim=1)
        return (torch.special.xlogy(t, t) - t * logp).sum(dim=1).mean()


#: Head types of the grasp network (the success network always uses :class:`Head`).
HEAD_TYPES = {"regression": Head, "heatmap": HeatmapHead}

KINDS = {"grasp": 2, "success": 1}


class PickNet(nn.Module):
    """Extractor + :class:`Head`: the grasp network (``kind="grasp"``) or the success network (``"success"``).

    The grasp network outputs ``(B, 2)``: the pick point normalised as
    ``(x/W - 0.5, y/H - 0.5)`` (see :func:`to_target` / :func:`from_target`);
    the success network outputs ``(B, 1)`` logits.  ``head_kwargs["type"]`` picks the grasp
    network's head: ``"regression"`` (the default and the paper's: :class:`Head`) or
    ``"heatmap"`` (:class:`HeatmapHead`); the other keys are that head's arguments.  Training works
    on the raw :meth:`head_forward` output with :meth:`loss`; :meth:`decode` (applied by
    :meth:`forward`) turns it into points or logits.  With ``freeze_extractor``
    (the default) the extractor's parameters do not require gradients and it
    stays in eval mode even when the network is put in train mode, so its
    BatchNorm statistics do not drift.  ``input_size`` is the ``(width, height)``
    the head's dense layer is sized for.
    """

    def __init__(
        self,
        kind: str,
        extractor: FeatureExtractor,
        head_kwargs: Mapping[str, Any] | None = None,
        freeze_extractor: bool = True,
        input_size: tuple[int, int] = INPUT_SIZE,
    ) -> None:
        super().__init__()
        if kind not in KINDS:
            raise ConfigError(f"PickNet kind must be one of {', '.join(KINDS)}, got {kind!r}")
        self.kind = kind
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.extractor = extractor
        self.freeze_extractor = bool(freeze_extractor)
        self.fixed_bn = False  # see unfreeze()
        fw, fh = extractor.feature_size(*self.input_size)
        self.head_kwargs = dict(head_kwargs or {})
        kwargs = dict(self.head_kwargs)
        head_type = kwargs.pop("type", "regression")
        if head_type not in HEAD_TYPES:
            raise ConfigError(f"head type must be one of {', '.join(HEAD_TYPES)}, got {head_type!r}")
        if head_type == "heatmap" and kind != "grasp":
            raise ConfigError(f"the {kind} network needs the regression head, not a heatmap head")
        self.head_type = head_type
        #: an inference copy made by :meth:`for_inference` (BatchNorm folded away, channels-last): not to be
        #: trained or saved
        self.inference_copy = False
        #: the floating-point type an inference copy computes in (it casts its input images to it)
        self.inference_dtype = torch.float32
        try:
            self.head = HEAD_TYPES[head_type](extractor.out_channels, (fh, fw), KINDS[kind], **kwargs)
        except TypeError as e:  # an unknown or missing keyword
            raise ConfigError(f"{head_type} head: {e}") from None
        if self.freeze_extractor:
            self.freeze()

    def train(self, mode: bool = True) -> PickNet:
        """Set train/eval mode; a frozen extractor (or one with ``fixed_bn``) stays in eval mode."""
        super().train(mode)
        if self.freeze_extractor or self.fixed_bn:
            self.extractor.eval()
        return self

    def freeze(self) -> PickNet:
        """Freeze the extractor (the default state): no gradients, and eval mode even in :meth:`train`."""
        self.freeze_extractor, self.fixed_bn = True, False
        for p in self.extractor.parameters():
            p.requires_grad_(False)
        self.extractor.eval()
        return self

    def unfreeze(self, fixed_bn: bool = True) -> PickNet:
        """Let the extractor's parameters train too (fine-tuning).  With ``fixed_bn`` (the default) its
        BatchNorm layers keep their pre-trained running statistics, i.e. the extractor stays in eval mode,
        so that small batches of one task's images do not re-estimate them; their scales and shifts train."""
        self.freeze_extractor, self.fixed_bn = False, bool(fixed_bn)
        for p in self.extractor.parameters():
            p.requires_grad_(True)
        return self.train(self.training)

    def for_inference(self, dtype: torch.dtype = torch.float32) -> PickNet:
        """An equivalent copy for prediction only, faster on a CPU: the extractor's
        BatchNorm folded into its convolutions (:meth:`FeatureExtractor.folded`) and every layer in the
        channels-last memory format, which oneDNN's convolutions take without reordering.  Its outputs
        equal this network's to float rounding (``tests/test_learning_nets.py``); it has no gradients
        and must not be trained or saved (keep this network for that).

        With ``dtype=torch.float64`` (what :meth:`~bedtask.learning.model.LoadedModel.inference_net`, so every
        prediction of the task, runs) the copy computes in double precision, its BatchNorm folded in double
        too, and casts the (float32) images it is given: a float32 forward pass differs between CPUs, instruction
        sets and thread counts in its last bits (another summation order in the convolutions), which a pick point
        can turn into another grasp; in double precision those differences lie far below anything the task
        rounds to.  It is several times slower than float32 (still milliseconds)."""
        # the memo makes the deep copy take the folded extractor instead of copying the original's
        ext = self.extractor if dtype == torch.float32 else copy.deepcopy(self.extractor).to(dtype)
        net = copy.deepcopy(self, {id(self.extractor): ext.folded()})
        net.freeze().requires_grad_(False)
        net.inference_copy, net.inference_dtype = True, dtype
        net.to(dtype)
        if dtype == torch.float32:  # double-precision convolutions gain nothing from it
            net.to(memory_format=torch.channels_last)
        return net.eval()

    def features(self, x: Tensor) -> Tensor:
        """Extractor features of ``(B, 3, H, W)`` images in [0, 255] (under ``no_grad`` when frozen)."""
        if self.inference_copy:
            x = x.to(self.inference_dtype)
            if self.inference_dtype == torch.float32:
                x = x.contiguous(memory_format=torch.channels_last)
        if self.freeze_extractor:
            with torch.no_grad():
                return self.extractor(x)
        return self.extractor(x)

    def head_forward(self, features: Tensor) -> Tensor:
        """The head's raw output on features from :meth:`features` (e.g. cached once per augmented image):
        what :meth:`loss` takes — points or logits, or a heatmap head's ``(B, h, w)`` scores."""
        return self.head(features)

    @property
    def members(self) -> int:
        """How many heads the output averages (a heatmap ensemble's members; else 1)."""
        return getattr(self.head, "members", 1)

    def outputs(self, x: Tensor) -> Tensor:
        """The raw head output for ``(B, 3, H, W)`` images: :meth:`head_forward` of their :meth:`features`."""
        return self.head_forward(self.features(x))

    def decode(self, out: Tensor, tie: float = 0.0) -> Tensor:
        """Raw head output -> ``(B, 2)`` normalised pick points (grasp) or ``(B, 1)`` logits (success); ``tie``:
        see :meth:`HeatmapHead.decode`."""
        return self.head.decode(out, tie) if self.head_type == "heatmap" else out

    def score_map(self, out: Tensor) -> Tensor:
        """A heatmap head's raw output -> its one ``(B, h, w)`` score map (an ensemble's members averaged)."""
        if self.head_type != "heatmap":
            raise ValueError(f"a {self.head_type} head has no score map")
        return self.head.combine(out)

    def loss(self, out: Tensor, y: Tensor) -> Tensor:
        """The training loss of raw head output ``out`` against the targets ``y``: the paper's L2 on the
        normalised point (regression head), the heatmap head's KL divergence, or binary cross-entropy (success)."""
        if self.head_type == "heatmap":
            return self.head.loss(out, y)
        if self.kind == "grasp":
            return ((out - y) ** 2).sum(dim=1).mean()
        return nn.functional.binary_cross_entropy_with_logits(out[:, 0], y)

    def forward(self, x: Tensor) -> Tensor:
        """``(B, 3, H, W)`` images in [0, 255] -> ``(B, 2)`` normalised pick points or ``(B, 1)`` logits."""
        if tuple(x.shape[-2:]) != (self.input_size[1], self.input_size[0]):
            raise ValueError(f"PickNet expects (B, 3, {self.input_size[1]}, {self.input_size[0]}) images, "
                             f"got {tuple(x.shape)}")
        return self.decode(self.outputs(x))

    def trainable_parameters(self) -> list[nn.Parameter]:
        """The parameters an optimiser should update (the head's only, when the extractor is frozen)."""
        return [p for p in self.parameters() if p.requires_grad]


def images_to_tensor(images: np.ndarray | Sequence[np.ndarray]) -> Tensor:
    """``H×W×3`` or ``B×H×W×3`` images (as ``preprocess_depth`` or ``preprocess_rgb`` make them) -> a
    ``(B, 3, H, W)`` tensor."""
    arr = np.asarray(images, dtype=np.float32)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"expected HxWx3 or BxHxWx3 images, got shape {arr.shape}")
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(0, 3, 1, 2)))


# ----------------------------------------------------------------------------- targets

def to_target(u, v, width: int = IMAGE_WIDTH, height: int = IMAGE_HEIGHT):
    """Pixel pick point ``(u, v)`` -> the grasp network's target ``(u/width - 0.5, v/height - 0.5)``.

    Scalars or arrays give a numpy array of shape ``(..., 2)``; tensors give a tensor of shape ``(..., 2)``.
    """
    if isinstance(u, Tensor) or isinstance(v, Tensor):
        u = torch.as_tensor(u, dtype=torch.float32)
        v = torch.as_tensor(v, dtype=torch.float32, device=u.device)
        return torch.stack(torch.broadcast_tensors(u / width - 0.5, v / height - 0.5), dim=-1)
    u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
    return np.stack([u / width - 0.5, v / height - 0.5], axis=-1)


def from_target(t, width: int = IMAGE_WIDTH, height: int = IMAGE_HEIGHT):
    """Inverse of :func:`to_target`: ``(..., 2)`` targets -> ``(u, v)`` pixels.

    A tensor gives a pair of tensors; anything else a pair of numpy arrays (plain floats for one point).
    """
    if isinstance(t, Tensor):
        return (t[..., 0] + 0.5) * width, (t[..., 1] + 0.5) * height
    a = np.asarray(t, dtype=np.float64)
    if a.shape[-1:] != (2,):
        raise ValueError(f"targets must have a last axis of 2, got shape {a.shape}")
    u, v = (a[..., 0] + 0.5) * width, (a[..., 1] + 0.5) * height
    if a.ndim == 1:
        return float(u), float(v)
    return u, v
