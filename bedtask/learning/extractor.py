"""The frozen, pre-trained feature extractor of the paper's Section 4 networks: its architecture, and its files.

The paper's extractor is YOLO trained on Pascal VOC (14×14×1024 features).  No weights can be downloaded here,
so the extractor (:class:`FeatureExtractor`, of an :class:`ExtractorSpec`) is either

* ``"bedtask-tiny"`` — a small ResNet-style network (stride 8) that the project
  pre-trains itself on a synthetic depth-image task (:mod:`bedtask.learning.pretrain`)
  and ships as ``bedtask/models/extractor.pt`` (:func:`load_extractor` with no path); or
* ``"resnet18"`` — torchvision's ResNet-18, truncated after ``layer2`` or ``layer3``,
  loaded from a user's local ``state_dict`` file (such as the official
  ``resnet18-f37072fd.pth``).  The architecture is written here with torchvision's
  parameter names, so torchvision itself is not needed.

Its input is ``(B, 3, H, W)`` float32 images with values in [0, 255] (see :mod:`bedtask.learning.nets`); it
normalises internally.  Importing this module has no side effects (it sets no torch thread counts).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from bedtask.errors import ConfigError

from .weights import load_failure, one_line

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


# ----------------------------------------------------------------------------- files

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
        raise ConfigError(f"{where}: {load_failure(e)}") from None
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
        raise ConfigError(f"{where}: {one_line(e)}") from None
