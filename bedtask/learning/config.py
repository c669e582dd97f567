"""What decides a training run: :class:`TrainConfig` (stored in every checkpoint) and the heads."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..errors import ConfigError
from .preprocess import INPUTS as _INPUTS

#: The head used by default: two 3×3 convolutions and two dense layers, sized for a CPU, with dropout before
#: the dense layers.
DEFAULT_HEAD = {"conv_channels": [32, 32], "conv_strides": [2, 1], "fc": [128, 128], "dropout": 0.5}

#: The grasp network's heads: ``heatmap`` (the default; a score per feature cell, see
#: :class:`~bedtask.learning.heads.HeatmapHead`) and ``regression`` (the paper's: :data:`DEFAULT_HEAD`
#: regressing ``(x, y)``).  The success network always uses :data:`DEFAULT_HEAD`'s form (``TrainConfig.head``).
GRASP_HEADS = {
    "heatmap": {"type": "heatmap", "width": 32, "dilations": [1, 2, 4, 1], "sigma": 1.0, "members": 5},
    "regression": {"type": "regression", **DEFAULT_HEAD},
}


@dataclass
class TrainConfig:
    """Everything that decides a training run (stored in the checkpoints)."""

    robots: tuple[str, ...] = ("hsr", "fetch")
    holdout: float = 0.1
    folds: int = 10
    lrs: tuple[float, ...] = (3e-4, 1e-3)
    regs: tuple[float, ...] = (1e-5, 1e-4)
    batch: int = 32
    cv_steps: int = 300
    steps: int = 3000
    head: dict = field(default_factory=lambda: dict(DEFAULT_HEAD))
    grasp_head: dict = field(default_factory=lambda: dict(GRASP_HEADS["heatmap"]))
    #: after its final fit on cached features, fine-tune the whole grasp network (extractor included) for
    #: this many steps on the augmented images (:func:`~bedtask.learning.tuning.finetune`; 0: the extractor
    #: stays the pre-trained one)
    finetune_steps: int = 0
    #: the fine-tuning's starting learning rate (decayed along a cosine), chosen among 1e-4, 3e-4 and 1e-3 on
    #: a validation split of the training rollouts (:func:`~bedtask.learning.tuning.select_finetune_lr`)
    finetune_lr: float = 1e-3
    augment: bool = True
    seed: int = 0
    extractor: str | None = None
    threads: int = 2
    #: the image the grasp network takes: ``"depth"`` (the paper's network) or ``"rgb"`` (its Section 5.3.1
    #: comparison, trained identically on the RGB images); the success network always takes depth.  Recorded
    #: by :meth:`to_dict` only when not depth, so a depth run's record is what it was before this existed
    input: str = "depth"

    def validate(self) -> None:
        if not 0.0 <= self.holdout < 0.9:
            raise ConfigError(f"holdout must be a fraction in [0, 0.9), got {self.holdout}")
        if self.folds < 2:
            raise ConfigError(f"folds must be at least 2, got {self.folds}")
        if not self.lrs or not self.regs or any(x <= 0 for x in self.lrs) or any(x < 0 for x in self.regs):
            raise ConfigError("lrs must be positive and regs non-negative (at least one of each)")
        if self.finetune_steps < 0 or not self.finetune_lr > 0:
            raise ConfigError(f"finetune_steps must be >= 0 and finetune_lr > 0, got {self.finetune_steps}, "
                              f"{self.finetune_lr}")
        if self.input not in _INPUTS:
            raise ConfigError(f"input must be one of {', '.join(_INPUTS)}, got {self.input!r}")
        for name in ("batch", "cv_steps", "steps", "threads"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")

    def head_for(self, kind: str, single: bool = False) -> dict:
        """The head arguments of the ``kind`` network: ``grasp_head`` for the grasp network, ``head`` otherwise;
        ``single``: one member of an ensemble head (what cross-validation and the ablations train)."""
        head = dict(self.grasp_head) if kind == "grasp" else dict(self.head)
        if single and "members" in head:
            head["members"] = 1
        return head

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """The configuration a checkpoint records (``to_dict``); keys this version does not know are dropped
        and keys an older file lacks take their defaults."""
        return cls(**{k: tuple(v) if k in _TUPLE_FIELDS else v
                      for k, v in d.items() if k in cls.__dataclass_fields__})

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in _TUPLE_FIELDS:
            d[k] = list(getattr(self, k))
        if d["input"] == "depth":
            del d["input"]
        return d


_TUPLE_FIELDS = ("robots", "lrs", "regs")
