"""The grasp and success networks of the paper's Section 4: a pre-trained extractor and a head (:class:`PickNet`).

The paper's network is a frozen, pre-trained feature extractor (YOLO trained on
Pascal VOC, 14×14×1024 features) followed by two convolution layers and two
dense layers (conv 3×3/256 stride 2, conv 3×3/256, FC 1024, FC 1024, leaky ReLU
0.1).  The *grasp network* regresses the pick point as ``(x/640 - 0.5, y/480 - 0.5)``;
the *success network*, of the same architecture, outputs one logit (is the side
covered enough).  Here the grasp network can also have a :class:`~bedtask.learning.heads.HeatmapHead`
(the default of ``bedtask train``): a score per feature cell, the best one taken.

The pieces live in their own modules: :mod:`bedtask.learning.extractor` (the extractor, its spec and its
files: the shipped, self-pre-trained one or a torchvision ResNet-18) and :mod:`bedtask.learning.heads` (the
heads); this module puts them together and turns pick points into targets and back.

Inputs everywhere are ``(B, 3, H, W)`` float32 images with values in [0, 255]:
the preprocessed, triplicated depth image of :mod:`bedtask.learning.preprocess`
(use ``Preprocessing(size=INPUT_SIZE)``), or the resized RGB image for a grasp network trained on RGB
(``Preprocessing(size=INPUT_SIZE, input="rgb")``; the network itself does not know which it sees: the
checkpoint's preprocessing says).  The extractor normalises internally.

Importing this module has no side effects (it sets no torch thread counts).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from bedtask.errors import ConfigError

from .extractor import FeatureExtractor
from .heads import HEAD_TYPES

#: ``(width, height)`` of the network input.  The dataset's depth images are 640×480.
INPUT_SIZE: tuple[int, int] = (224, 224)

#: Width and height of the camera images the pick-point targets are normalised by.
IMAGE_WIDTH, IMAGE_HEIGHT = 640, 480

#: The two networks, and the size of their output: the pick point, or one logit.
KINDS = {"grasp": 2, "success": 1}


class PickNet(nn.Module):
    """Extractor + head: the grasp network (``kind="grasp"``) or the success network (``"success"``).

    The grasp network outputs ``(B, 2)``: the pick point normalised as
    ``(x/W - 0.5, y/H - 0.5)`` (see :func:`to_target` / :func:`from_target`);
    the success network outputs ``(B, 1)`` logits.  ``head_kwargs["type"]`` picks the grasp
    network's head: ``"regression"`` (the default and the paper's: :class:`~bedtask.learning.heads.Head`)
    or ``"heatmap"`` (:class:`~bedtask.learning.heads.HeatmapHead`); the other keys are that head's arguments.
    Training works on the raw :meth:`head_forward` output with :meth:`loss`; :meth:`decode` (applied by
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
        see :meth:`~bedtask.learning.heads.HeatmapHead.decode`."""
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
