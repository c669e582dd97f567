"""``bedtask train``: the grasp and success networks, trained as the paper's Section 4.

1. **Split.** A fraction (``holdout``, default 10 %) of each robot's rollouts is
   held out for evaluation; no frame of a held-out rollout is ever trained on.
2. **Features.** Every training frame is preprocessed (Section 4.1) and
   augmented 10× (:func:`bedtask.learning.preprocess.augment`); the frozen
   pre-trained extractor turns each augmented image into a feature map
   **once** (:class:`FeatureBank`).  The held-out frames are preprocessed but
   not augmented.
3. **Cross-validation.** The learning rate and the L2 regularisation are chosen
   by ``folds``-fold cross-validation **grouped by rollout** (frames of one
   rollout are never on both sides of a fold); each candidate trains the head
   (one member of an ensemble head) for ``cv_steps`` Adam steps on the
   augmented frames of the training folds and is scored on the original
   (un-augmented) frames of the validation fold.
4. **Deployment.** The chosen setting trains the head on all folds for
   ``steps`` steps; the checkpoint (:mod:`bedtask.learning.model`) carries its
   preprocessing, configuration, split and metrics.

The grasp network's head is ``grasp_head`` (:data:`GRASP_HEADS`): by default a
heatmap head, a score per feature cell trained with the KL divergence to a
Gaussian at the label (:class:`~bedtask.learning.nets.HeatmapHead`); or the
paper's head, regressing the pick point ``(x/640 - 0.5, y/480 - 0.5)`` with the
L2 loss.  The default heatmap head is an ensemble of 5 such heads (``members``)
whose score maps are averaged; with ``grasp_mirror`` the deployed grasp
network also averages with the mirrored image.  The held-out figures ``train``
prints are the head's on cached features, without the mirror; ``bedtask
evaluate`` measures the deployed network.  L2 regularisation is Adam's weight
decay.  The success network has the paper's head with one logit (binary cross-entropy): is the near side
covered enough (``covered`` in the dataset).  The grasp network trains on
frames with a label; the success network on all frames.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import ConfigError
from .dataset import Dataset
from .preprocess import Preprocessing, augment, scale_depth, to_network_input

#: The head used by default: two 3×3 convolutions and two dense layers, sized for a CPU; dropout before
#: the dense layers (held-out error 52 vs 58 px without, on a first 800-frame collection).
DEFAULT_HEAD = {"conv_channels": [32, 32], "conv_strides": [2, 1], "fc": [128, 128], "dropout": 0.5}

#: The grasp network's heads: ``heatmap`` (the default; a score per feature cell, see
#: :class:`~bedtask.learning.nets.HeatmapHead`) and ``regression`` (the paper's: :data:`DEFAULT_HEAD`
#: regressing ``(x, y)``).  The success network always uses :data:`DEFAULT_HEAD`'s form (``TrainConfig.head``).
GRASP_HEADS = {
    "heatmap": {"type": "heatmap", "width": 32, "dilations": [1, 2, 4, 1], "sigma": 1.0, "members": 5},
    "regression": {"type": "regression", **DEFAULT_HEAD},
}


#: How the learning rate runs over a training run (``train_head``'s ``schedule``, ``TrainConfig.schedule``).
LR_SCHEDULES = ("constant", "cosine")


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
    #: the learning rate's course in every fit (CV, final, ablations): :data:`LR_SCHEDULES`
    schedule: str = "constant"
    head: dict = field(default_factory=lambda: dict(DEFAULT_HEAD))
    grasp_head: dict = field(default_factory=lambda: dict(GRASP_HEADS["heatmap"]))
    #: after its final fit on cached features, fine-tune the whole grasp network (extractor included) for
    #: this many steps on the augmented images (:func:`finetune`; 0: the extractor stays the pre-trained one)
    finetune_steps: int = 0
    #: chosen among 1e-4, 3e-4 and 1e-3 on a validation split of the training rollouts (:func:`select_finetune_lr`)
    finetune_lr: float = 1e-3
    #: fine-tuning's geometric augmentation, drawn afresh for every image of every batch
    #: (:func:`random_shift_scale`): a shift of up to this fraction of the image's width and height ...
    finetune_shift: float = 0.0
    #: ... and a zoom by a factor in [1 - finetune_scale, 1 + finetune_scale] (0 and 0: none, as before 2026-12-15)
    finetune_scale: float = 0.0
    #: fine-tuning draws the frames of pull 0, 1, ... these many times as often as the rest (the frames of later
    #: pulls weigh 1); e.g. ``(3, 2)``: the just-tossed blanket's frames three times, pull 1's twice
    #: (:func:`pull_weights_of`; empty: every frame alike, as before 2026-12-15)
    finetune_pull_weights: tuple[float, ...] = ()
    #: the deployed grasp network averages its output with the mirrored image's (``PickNet(mirror=...)``);
    #: off by default: it doubles the extractor's time (25 ms per image on one core, over the 20 ms target)
    grasp_mirror: bool = False
    augment: bool = True
    equalize: bool = False
    seed: int = 0
    extractor: str | None = None
    threads: int = 2

    def validate(self) -> None:
        if not 0.0 <= self.holdout < 0.9:
            raise ConfigError(f"holdout must be a fraction in [0, 0.9), got {self.holdout}")
        if self.folds < 2:
            raise ConfigError(f"folds must be at least 2, got {self.folds}")
        if not self.lrs or not self.regs or any(x <= 0 for x in self.lrs) or any(x < 0 for x in self.regs):
            raise ConfigError("lrs must be positive and regs non-negative (at least one of each)")
        if self.schedule not in LR_SCHEDULES:
            raise ConfigError(f"schedule must be one of {', '.join(LR_SCHEDULES)}, got {self.schedule!r}")
        if self.finetune_steps < 0 or not self.finetune_lr > 0:
            raise ConfigError(f"finetune_steps must be >= 0 and finetune_lr > 0, got {self.finetune_steps}, "
                              f"{self.finetune_lr}")
        for name in ("finetune_shift", "finetune_scale"):
            value = getattr(self, name)
            if not 0.0 <= value < 0.5:
                raise ConfigError(f"{name} must be a fraction in [0, 0.5), got {value}")
        if any(not (np.isfinite(w) and w > 0) for w in self.finetune_pull_weights):
            raise ConfigError("finetune_pull_weights must be positive and finite (one per pull from pull 0), got "
                              + ", ".join(f"{w:g}" for w in self.finetune_pull_weights))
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
        return d


_TUPLE_FIELDS = ("robots", "lrs", "regs", "finetune_pull_weights")


def pull_weights_of(pulls: np.ndarray, weights) -> np.ndarray:
    """Each frame's weight in the fine-tuning's sampling: ``weights[p]`` for a frame of pull ``p`` within the
    given weights, 1 for later pulls (:attr:`TrainConfig.finetune_pull_weights`)."""
    pulls = np.asarray(pulls, int)
    table = np.asarray(tuple(weights), float)
    out = np.ones(len(pulls))
    early = pulls < len(table)
    out[early] = table[pulls[early]]
    return out


class _CurrentStderr:
    """The default log stream of training and evaluation: it writes to whatever ``sys.stderr`` is *when it writes*.
    A default of ``sys.stderr`` itself is bound once, at import, and keeps writing to a stream that was replaced
    since (a closed test capture, a redirected CLI)."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


#: The default ``stream`` of :func:`train`, :func:`finetune_checkpoint`, :func:`select_finetune_lr` and
#: ``evaluate``; ``None`` is silent.
STDERR = _CurrentStderr()


def _log(stream: TextIO | None, text: str) -> None:
    if stream is not None:
        stream.write(text + "\n")
        stream.flush()


# ----------------------------------------------------------------------------- split


def split_rollouts(ds: Dataset, holdout: float, seed: int) -> tuple[list[str], list[str]]:
    """``(train, test)`` rollout ids: ``holdout`` of each robot's rollouts (at least one) held out."""
    rng = np.random.default_rng([seed, 77])
    train, test = [], []
    for robot in sorted({s.robot for s in ds}):
        rids = sorted({s.rollout for s in ds if s.robot == robot})
        perm = [rids[i] for i in rng.permutation(len(rids))]
        n = 0 if holdout == 0 else max(1, int(round(holdout * len(rids))))
        test += sorted(perm[:n])
        train += sorted(perm[n:])
    return train, test


def grouped_folds(groups: np.ndarray, folds: int, seed: int) -> list[np.ndarray]:
    """Split the distinct values of ``groups`` (rollout indices) into ``folds`` parts, shuffled."""
    uniq = np.unique(groups)
    if len(uniq) < folds:
        raise ConfigError(f"{folds}-fold cross-validation needs at least {folds} rollouts, got {len(uniq)}")
    perm = np.random.default_rng([seed, 101]).permutation(uniq)
    return [np.sort(p) for p in np.array_split(perm, folds)]


# ----------------------------------------------------------------------------- features


def image_size_of(ds: Dataset) -> tuple[int, int]:
    """The ``(width, height)`` all of the dataset's images share (``ConfigError`` if they differ)."""
    sizes = {s.size for s in ds}
    if len(sizes) > 1:
        raise ConfigError(f"{ds.root}: the images have different sizes {sorted(sizes)}; train on one size")
    return sizes.pop() if sizes else (640, 480)


@dataclass
class FeatureBank:
    """Frozen-extractor features of (augmented) frames, one row per image.

    ``feats`` (N, C, h, w) float16; per row: ``sample`` (index into ``samples``),
    ``aug`` (0 = the original image), ``target`` (N, 2) the normalised pick point
    (NaN when the frame has no label), ``covered`` (N,) the success label, and
    ``group`` the rollout index (for grouped folds).
    """

    feats: np.ndarray
    sample: np.ndarray
    aug: np.ndarray
    target: np.ndarray
    covered: np.ndarray
    group: np.ndarray
    sample_ids: list[str]
    rollouts: list[str]

    def rows(self, samples_mask: np.ndarray | None = None, labelled: bool = False,
             original_only: bool = False) -> np.ndarray:
        keep = np.ones(len(self.sample), bool)
        if samples_mask is not None:
            keep &= samples_mask[self.sample]
        if labelled:
            keep &= np.isfinite(self.target[:, 0])
        if original_only:
            keep &= self.aug == 0
        return np.flatnonzero(keep)


def network_inputs(ds: Dataset, prep: Preprocessing, augmented: bool, seed: int):
    """Yield ``(sample index, variant index, network input H×W×3, label (u, v))`` for every frame of ``ds``:
    10 variants per frame with ``augmented`` (:func:`~bedtask.learning.preprocess.augment`), else the
    original only.  Deterministic in ``seed``; the label is ``(0, 0)`` for a frame without one."""
    rng = np.random.default_rng([seed, 5])
    for i, s in enumerate(ds):
        scaled = scale_depth(s.depth(), prep.cutoff)
        lab = s.label if s.label is not None else (0.0, 0.0)
        variants = augment(scaled, lab, rng) if augmented else [("original", scaled, lab)]
        for k, (_, img, lab_k) in enumerate(variants):
            yield i, k, to_network_input(img, prep), lab_k


@dataclass
class ImageBank:
    """Network inputs held in memory, one row per (augmented) image, in the order of :func:`compute_features`'
    rows: what training *through* the extractor needs (fine-tuning, the frozen-vs-full ablation).

    ``images`` (N, H, W) float16, one channel of the three identical ones; ``target`` (N, 2) the normalised
    pick point (NaN without a label) and ``covered`` (N,) the success label, as in :class:`FeatureBank`.
    36,000 images at 224 × 224 take 3.6 GB.
    """

    images: np.ndarray
    target: np.ndarray
    covered: np.ndarray
    #: (N,) the pull index of each row's frame (0: just after the toss)
    pull: np.ndarray

    @classmethod
    def build(cls, ds: Dataset, prep: Preprocessing, augmented: bool, seed: int,
              stream: TextIO | None = None) -> ImageBank:
        from .nets import to_target

        per = 10 if augmented else 1
        n = len(ds) * per
        images = np.empty((n, prep.size[1], prep.size[0]), np.float16)
        target = np.full((n, 2), np.nan, np.float32)
        covered = np.repeat(np.array([s.covered for s in ds], np.float32), per)
        pull = np.repeat(np.array([s.pull for s in ds], int), per)
        w, h = image_size_of(ds)
        t0 = time.perf_counter()
        for j, (i, _, img, lab) in enumerate(network_inputs(ds, prep, augmented, seed)):
            images[j] = img[..., 0]
            if ds.samples[i].label is not None:
                target[j] = to_target(lab[0], lab[1], w, h)
        _log(stream, f"images: {n} network inputs in memory ({images.nbytes / 1e9:.1f} GB, "
                     f"{time.perf_counter() - t0:.0f} s)")
        return cls(images, target, covered, pull)

    def rows(self, labelled: bool = False) -> np.ndarray:
        return np.flatnonzero(np.isfinite(self.target[:, 0])) if labelled else np.arange(len(self.images))

    def inputs(self, idx):
        """``(B, 3, H, W)`` float32 tensor of rows ``idx``."""
        import torch

        return torch.from_numpy(np.repeat(self.images[idx][:, None].astype(np.float32), 3, axis=1))

    def through_network(self, net, idx):
        """The raw head output of rows ``idx`` through the whole network (``train_head``'s ``forward``)."""
        return net.head_forward(net.features(self.inputs(idx)))

    def shifted_through_network(self, shift: float, scale: float, seed: int):
        """A ``train_head`` ``forward`` that runs rows through the whole network after
        :func:`random_shift_scale` (``shift``, ``scale``; its own generator, from ``seed``) and returns the
        outputs with the moved targets."""
        import torch

        rng = np.random.default_rng([seed, 13])

        def forward(net, idx):
            x, y = random_shift_scale(self.inputs(idx), torch.from_numpy(self.target[idx]), rng, shift, scale)
            return net.head_forward(net.features(x)), y

        return forward


def random_shift_scale(images, targets, rng: np.random.Generator, shift: float, scale: float):
    """Move and zoom each image of a ``(B, C, H, W)`` batch and its ``(B, 2)`` normalised pick point with it.

    Per image: a zoom by a factor uniform in ``[1 - scale, 1 + scale]`` about the image's centre, then a
    shift uniform in ``±shift`` of the width and of the height.  Pixels brought in from outside the image are
    0, what the preprocessing makes of depth beyond its cut-off.  An image whose point would leave the
    image, or that has no point (NaN), is left as it is.  Bilinear resampling.  Returns ``(images,
    targets)``, new tensors."""
    import torch
    from torch.nn import functional

    b = len(images)
    s = 1.0 + rng.uniform(-scale, scale, b) if scale > 0 else np.ones(b)
    d = rng.uniform(-shift, shift, (b, 2)) if shift > 0 else np.zeros((b, 2))
    t = targets.numpy().astype(np.float64)
    moved = s[:, None] * t + d  # normalised points are (u/W - 0.5, v/H - 0.5): zoom about the centre, then shift
    keep = np.all(np.isfinite(moved) & (np.abs(moved) < 0.5), axis=1)
    out, new_t = images.clone(), targets.clone()
    if (shift > 0 or scale > 0) and keep.any():
        s, d = s[keep], d[keep]
        # affine_grid maps output coordinates (in [-1, 1]) to where to sample the input: p_in = (p_out - 2d) / s
        theta = np.zeros((len(s), 2, 3))
        theta[:, 0, 0] = theta[:, 1, 1] = 1.0 / s
        theta[:, :, 2] = -2.0 * d / s[:, None]
        rows = torch.from_numpy(np.flatnonzero(keep))
        grid = functional.affine_grid(torch.from_numpy(theta).to(images.dtype), [len(s), *images.shape[1:]],
                                      align_corners=False)
        out[rows] = functional.grid_sample(images[rows], grid, mode="bilinear", padding_mode="zeros",
                                           align_corners=False)
        new_t[rows] = torch.from_numpy(moved[keep]).to(targets.dtype)
    return out, new_t


def evaluate_images(net, bank: ImageBank, rows: np.ndarray, kind: str = "grasp", image_size=(640, 480),
                    batch: int = 64) -> dict:
    """:func:`evaluate_head`'s metrics for ``net`` run whole (extractor included) on image rows."""
    import torch

    net.eval()
    with torch.no_grad():
        outs = [net(bank.inputs(rows[i:i + batch])).numpy() for i in range(0, len(rows), batch)]
    out = np.concatenate(outs) if outs else np.zeros((0, 2 if kind == "grasp" else 1))
    return metrics_of(kind, out, bank.target[rows] if kind == "grasp" else bank.covered[rows], image_size)


def finetune(net, bank: ImageBank, test_bank: ImageBank | None, cfg: TrainConfig, reg: float,
             stream: TextIO | None = None, val_name: str = "held-out") -> list[dict]:
    """Fine-tune the trained grasp network ``net`` whole: its extractor (BatchNorm statistics kept, see
    :meth:`~bedtask.learning.nets.PickNet.unfreeze`) and its head, on the augmented training images of
    ``bank``, for ``cfg.finetune_steps`` Adam steps from ``cfg.finetune_lr`` along a cosine, with L2 ``reg``,
    each batch moved and zoomed by :func:`random_shift_scale` when ``cfg.finetune_shift`` or
    ``cfg.finetune_scale`` is set, and its frames drawn by ``cfg.finetune_pull_weights`` when that is set.
    The extractor is first copied, so an extractor shared with another network
    is not changed.  Returns the learning curve (the error on ``test_bank`` run through the whole network,
    only watched; ``val_name`` names it in the log: the held-out rollouts, or a validation split).  The network
    is left frozen again."""
    import copy

    net.extractor = copy.deepcopy(net.extractor)
    net.unfreeze(fixed_bn=True)
    val_fn = None
    if test_bank is not None and len(test_bank.rows(labelled=True)):
        test_rows = test_bank.rows(labelled=True)

        def val_fn(n):
            return evaluate_images(n, test_bank, test_rows)["error_px_mean"]

    steps = cfg.finetune_steps
    forward = bank.through_network
    if cfg.finetune_shift or cfg.finetune_scale:
        forward = bank.shifted_through_network(cfg.finetune_shift, cfg.finetune_scale, cfg.seed + 1)
    rows = bank.rows(labelled=True)
    weights = None
    if cfg.finetune_pull_weights:
        weights = pull_weights_of(bank.pull[rows], cfg.finetune_pull_weights)
    curve = train_head(net, bank, rows, "grasp", cfg.finetune_lr, reg, steps, cfg.batch,
                       cfg.seed + 1, val_fn=val_fn, curve_every=max(1, steps // 10), stream=stream,
                       label="fine-tune ", forward=forward, schedule="cosine", val_name=val_name, weights=weights)
    net.freeze().eval()
    return curve


def extractor_key(extractor, prep: Preprocessing, augmented: bool, ds: Dataset, seed: int) -> str:
    """A hash that identifies a feature bank: the extractor's weights, the preprocessing, the augmentation
    and seed, and the frames themselves (the dataset folder and every manifest row used, labels included:
    two datasets collected with the same seeds have the same sample ids)."""
    h = hashlib.sha1()
    for k, v in sorted(extractor.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().numpy().tobytes())
    rows = [s.row for s in ds]
    h.update(json.dumps([prep.to_dict(), augmented, seed, str(Path(ds.root).resolve()), rows]).encode())
    return h.hexdigest()[:16]


def _load_cached(f_path: Path, m_path: Path, n: int):
    """A cached bank's ``(features, metadata)``, or ``None`` if it is missing, torn or of the wrong length."""
    if not (f_path.is_file() and m_path.is_file()):
        return None
    try:
        m = dict(np.load(m_path, allow_pickle=False))
        feats = np.load(f_path, mmap_mode="r")
    except (OSError, ValueError, EOFError):
        return None
    if feats.shape[0] != n or any(len(m.get(k, ())) != n for k in ("sample", "aug", "target", "covered", "group")):
        return None
    return feats, m


def compute_features(ds: Dataset, extractor, prep: Preprocessing, augmented: bool, seed: int,
                     batch: int = 8, stream: TextIO | None = None, cache_dir: Path | None = None) -> FeatureBank:
    """The :class:`FeatureBank` of ``ds`` (10 rows per frame with ``augmented``, else 1).

    With ``cache_dir``, the bank is saved there and reused when the same
    extractor, preprocessing and frames ask for it again.
    """
    import torch

    from .nets import images_to_tensor, to_target

    ids = [s.id for s in ds]
    per = 10 if augmented else 1
    key = extractor_key(extractor, prep, augmented, ds, seed)
    if cache_dir is not None:
        f_path, m_path = cache_dir / f"features-{key}.npy", cache_dir / f"features-{key}.npz"
        cached = _load_cached(f_path, m_path, len(ds) * per)
        if cached is not None:
            feats, m = cached
            _log(stream, f"features: reusing {f_path.name} ({len(m['sample'])} images)")
            return FeatureBank(feats, m["sample"], m["aug"], m["target"], m["covered"], m["group"], ids,
                               ds.rollouts())
    rollouts = ds.rollouts()
    rindex = {r: i for i, r in enumerate(rollouts)}
    n = len(ds) * per
    extractor.eval()
    w, h = image_size_of(ds)
    fw, fh = extractor.feature_size(*prep.size)
    feats = np.empty((n, extractor.out_channels, fh, fw), np.float16)
    sample = np.repeat(np.arange(len(ds)), per)
    aug = np.tile(np.arange(per), len(ds))
    target = np.full((n, 2), np.nan, np.float32)
    covered = np.repeat(np.array([s.covered for s in ds], np.float32), per)
    group = np.repeat(np.array([rindex[s.rollout] for s in ds], int), per)
    pending: list[np.ndarray] = []
    row = 0
    t0 = time.perf_counter()

    def flush():
        nonlocal row
        with torch.no_grad():
            f = extractor(images_to_tensor(np.stack(pending))).numpy()
        feats[row:row + len(f)] = f.astype(np.float16)
        row += len(f)
        pending.clear()

    for i, k, img, lab_k in network_inputs(ds, prep, augmented, seed):
        pending.append(img)
        if ds.samples[i].label is not None:
            target[i * per + k] = to_target(lab_k[0], lab_k[1], w, h)
        if len(pending) >= batch:
            flush()
        if stream is not None and k == per - 1 and (i + 1) % 100 == 0:
            el = time.perf_counter() - t0
            _log(stream, f"features: {i + 1}/{len(ds)} frames ({row + len(pending)} images, {el:.0f} s, "
                         f"ETA {el / (i + 1) * (len(ds) - i - 1):.0f} s)")
    if pending:
        flush()
    bank = FeatureBank(feats, sample, aug, target, covered, group, ids, rollouts)
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        # temporary names, then renamed into place (the metadata last): a kill never leaves a torn cache
        tmp_f, tmp_m = f_path.with_suffix(".tmp.npy"), m_path.with_suffix(".tmp.npz")
        np.save(tmp_f, feats)
        np.savez(tmp_m, sample=sample, aug=aug, target=target, covered=covered, group=group)
        os.replace(tmp_f, f_path)
        os.replace(tmp_m, m_path)
    return bank


# ----------------------------------------------------------------------------- training the head


def make_net(kind: str, extractor, head: dict, freeze: bool = True):
    """A :class:`~bedtask.learning.nets.PickNet` of ``kind`` on ``extractor`` with the head sizes ``head``."""
    from .nets import INPUT_SIZE, PickNet

    kwargs = {k: tuple(v) if isinstance(v, list | tuple) else v for k, v in head.items()}
    return PickNet(kind, extractor, kwargs, freeze_extractor=freeze, input_size=INPUT_SIZE)


def evaluate_head(net, bank: FeatureBank, rows: np.ndarray, kind: str, image_size=(640, 480),
                  batch: int = 256) -> dict:
    """Metrics of the head of ``net`` on feature rows: pixel L2 error (grasp) or accuracy (success)."""
    import torch

    net.eval()
    outs = []
    with torch.no_grad():
        for i in range(0, len(rows), batch):
            f = torch.from_numpy(np.asarray(bank.feats[rows[i:i + batch]], np.float32))
            outs.append(net.decode(net.head_forward(f)).numpy())
    out = np.concatenate(outs) if outs else np.zeros((0, 2 if kind == "grasp" else 1))
    return metrics_of(kind, out, bank.target[rows] if kind == "grasp" else bank.covered[rows], image_size)


def metrics_of(kind: str, out: np.ndarray, y: np.ndarray, image_size=(640, 480)) -> dict:
    """Grasp: pixel errors from normalised outputs; success: accuracy and false-"covered" rate from logits."""
    w, h = image_size
    if kind == "grasp":
        d = (out - y) * np.array([w, h])
        err = np.hypot(d[:, 0], d[:, 1])
        return {"n": int(len(err)), "error_px_mean": float(err.mean()) if len(err) else float("nan"),
                "error_px_std": float(err.std()) if len(err) else float("nan"), "errors": err}
    p = out[:, 0] > 0
    t = y > 0.5
    neg = ~t
    return {"n": int(len(t)), "accuracy": float((p == t).mean()) if len(t) else float("nan"),
            "false_covered_rate": float((p & neg).sum() / max(neg.sum(), 1)),
            "missed_covered_rate": float((~p & t).sum() / max(t.sum(), 1)),
            "positives": int(t.sum())}


def scheduled_lr(schedule: str, lr: float, step: int, steps: int) -> float:
    """The learning rate of Adam step ``step`` (1 … ``steps``) under ``schedule`` (:data:`LR_SCHEDULES`):
    ``lr`` throughout; or, for ``cosine``, ``lr`` at the first step, then along half a cosine to nearly 0 at
    the last (``lr·(1 - cos(π/steps))/2``)."""
    if schedule == "constant":
        return float(lr)
    if schedule == "cosine":
        return float(lr * 0.5 * (1.0 + np.cos(np.pi * (step - 1) / steps)))
    raise ConfigError(f"unknown learning-rate schedule {schedule!r}; choose one of {', '.join(LR_SCHEDULES)}")


def train_head(net, bank: FeatureBank, rows: np.ndarray, kind: str, lr: float, reg: float, steps: int, batch: int,
               seed: int, val_fn=None, curve_every: int = 0, stream: TextIO | None = None,
               label: str = "", forward=None, schedule: str = "constant", val_name: str = "held-out",
               weights: np.ndarray | None = None) -> list[dict]:
    """Adam on the trainable parameters of ``net`` over the bank's ``rows`` for ``steps`` steps of ``batch``.

    ``schedule`` is the learning rate's course, one of :data:`LR_SCHEDULES` (see :func:`scheduled_lr`).

    Without ``weights`` the batches run through the rows in a fresh random order each epoch; with a weight
    per row, each batch is drawn afresh, without repeats within it, a row as likely as its weight.

    By default a batch is the cached features of its rows through the head
    (``net.head_forward``); ``forward(net, rows) -> raw head outputs`` replaces that,
    e.g. to run images through the whole network when nothing is frozen; a ``forward`` that
    transforms the images as well returns ``(outputs, targets)``.  The loss is ``net.loss``.
    Every ``curve_every`` steps a point of the learning curve is recorded: the
    mean training loss since the last point and, with ``val_fn(net) -> float``,
    a held-out figure.  Returns the curve (empty without ``curve_every``).
    """
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, 11])
    opt = torch.optim.Adam(net.trainable_parameters(), lr=lr, weight_decay=reg)
    scheduled_lr(schedule, lr, 1, steps)  # an unknown schedule fails before any work
    ys = torch.from_numpy(bank.target if kind == "grasp" else bank.covered)
    curve, running = [], []
    p = None
    if weights is not None:
        p = np.asarray(weights, float)
        if p.shape != (len(rows),) or not np.all(np.isfinite(p) & (p > 0)):
            raise ConfigError(f"train_head: weights must be one positive number per row ({len(rows)}), "
                              f"got shape {p.shape}")
        p = p / p.sum()
    order = rng.permutation(rows)
    pos = 0
    for step in range(1, steps + 1):
        if p is not None:
            idx = np.sort(rng.choice(rows, min(batch, len(rows)), replace=False, p=p))
        else:
            if pos + batch > len(order):
                order, pos = rng.permutation(rows), 0
            idx = np.sort(order[pos:pos + batch])
            pos += batch
        net.train()
        y = ys[idx]
        if forward is None:
            out = net.head_forward(torch.from_numpy(np.asarray(bank.feats[idx], np.float32)))
        else:
            out = forward(net, idx)
            if isinstance(out, tuple):  # the batch's targets changed with its images (an augmentation)
                out, y = out
        loss = net.loss(out, y)
        opt.zero_grad()
        loss.backward()
        for g in opt.param_groups:
            g["lr"] = scheduled_lr(schedule, lr, step, steps)
        opt.step()
        running.append(float(loss.detach()) / net.members)  # an ensemble's loss is its members' sum
        if curve_every and (step % curve_every == 0 or step == steps):
            point = {"step": step, "train_loss": float(np.mean(running))}
            running = []
            if val_fn is not None:
                point["val"] = float(val_fn(net))
            curve.append(point)
            if stream is not None:
                _log(stream, f"{label}step {step}/{steps}: loss {point['train_loss']:.4f}"
                             + (f", {val_name} {point['val']:.3f}" if "val" in point else ""))
    return curve


def cross_validate(bank: FeatureBank, train_mask: np.ndarray, kind: str, extractor, cfg: TrainConfig,
                   stream: TextIO | None = None) -> list[dict]:
    """Grouped ``cfg.folds``-fold cross-validation of every (lr, reg) over the samples in ``train_mask``:
    one row per setting.  The frames of a rollout all fall in the same fold."""
    labelled = kind == "grasp"
    sample_group = np.empty(len(bank.sample_ids), int)
    sample_group[bank.sample] = bank.group
    fold_groups = grouped_folds(sample_group[train_mask], cfg.folds, cfg.seed)
    table = []
    for lr in cfg.lrs:
        for reg in cfg.regs:
            scores, t0 = [], time.perf_counter()
            for k, vg in enumerate(fold_groups):
                val = train_mask & np.isin(sample_group, vg)
                tr = bank.rows(train_mask & ~val, labelled=labelled)
                va = bank.rows(val, labelled=labelled, original_only=True)
                net = make_net(kind, extractor, cfg.head_for(kind, single=True))
                train_head(net, bank, tr, kind, lr, reg, cfg.cv_steps, cfg.batch, cfg.seed + k,
                           schedule=cfg.schedule)
                m = evaluate_head(net, bank, va, kind)
                scores.append(m["error_px_mean"] if kind == "grasp" else m["accuracy"])
            row = {"kind": kind, "lr": lr, "reg": reg, "folds": cfg.folds, "steps": cfg.cv_steps,
                   "mean": float(np.mean(scores)), "std": float(np.std(scores)), "per_fold": scores,
                   "wall_s": time.perf_counter() - t0}
            table.append(row)
            unit = "px" if kind == "grasp" else "accuracy"
            _log(stream, f"cv {kind}: lr {lr:g}, reg {reg:g}: {row['mean']:.3f} ± {row['std']:.3f} {unit} "
                         f"({row['wall_s']:.0f} s)")
    return table


def best_setting(table: list[dict], kind: str) -> dict:
    """The cross-validated setting with the lowest error (grasp) or highest accuracy (success)."""
    return min(table, key=lambda r: r["mean"]) if kind == "grasp" else max(table, key=lambda r: r["mean"])


# ----------------------------------------------------------------------------- the whole run


def train(data: str | Path, out: str | Path, cfg: TrainConfig, kinds=("grasp", "success"),
          stream: TextIO | None = STDERR, command: str = "", blind: bool = False) -> dict:
    """Train ``kinds`` on the dataset ``data``; write checkpoints, CV tables and curves to ``out``.

    ``blind``: no held-out figure in the log, neither the learning curves' nor the final ones (they are still
    computed and written to ``out/train.json`` and the checkpoints; the curves then have no held-out line):
    for a network trained beside a decision that its held-out figure must not sway."""
    import torch

    from .model import save_model
    from .nets import load_extractor

    cfg.validate()
    torch.set_num_threads(cfg.threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = Dataset.open(data).filter(robots=cfg.robots)
    if len(ds) == 0:
        raise ConfigError(f"{data}: no samples of robots {', '.join(cfg.robots)}")
    prep = Preprocessing(size=_input_size(), equalize=cfg.equalize)
    train_r, test_r = split_rollouts(ds, cfg.holdout, cfg.seed)
    _log(stream, f"data: {len(ds)} frames, {len(ds.rollouts())} rollouts; {len(train_r)} rollouts for training, "
                 f"{len(test_r)} held out")
    extractor = load_extractor(cfg.extractor)
    train_ds = ds.filter(rollouts=train_r)
    t0 = time.perf_counter()
    bank = compute_features(train_ds, extractor, prep, cfg.augment, cfg.seed, stream=stream, cache_dir=out / "cache")
    test_ds = ds.filter(rollouts=test_r)
    test_bank = compute_features(test_ds, extractor, prep, False, cfg.seed, cache_dir=out / "cache") \
        if len(test_ds) else None
    t_feat = time.perf_counter() - t0
    everything = np.ones(len(train_ds), bool)
    summary = {"command": command, "config": cfg.to_dict(), "frames": len(ds), "train_frames": len(train_ds),
               "test_frames": len(test_ds), "features_s": t_feat, "split": {"train": train_r, "test": test_r}}
    for kind in kinds:
        t1 = time.perf_counter()
        table = cross_validate(bank, everything, kind, extractor, cfg, stream)
        best = best_setting(table, kind)
        t_cv = time.perf_counter() - t1
        net = make_net(kind, extractor, cfg.head_for(kind))
        rows = bank.rows(labelled=kind == "grasp")
        val_rows = test_bank.rows(labelled=kind == "grasp") if test_bank is not None else None
        t2 = time.perf_counter()
        curve = _train_with_curve(net, bank, rows, kind, best, cfg, None if blind else test_bank, val_rows,
                                  stream)
        t_final = time.perf_counter() - t2
        held = evaluate_head(net, test_bank, val_rows, kind) if test_bank is not None else {}
        held.pop("errors", None)
        tuned = None
        if kind == "grasp" and cfg.finetune_steps:
            tuned = _finetune_stage(net, train_ds, test_ds, prep, cfg, best["reg"], held, stream, blind)
            held = tuned.pop("held_out")
            _plot_curve(out / "learning_curve_grasp_finetune.png", tuned["curve"], kind,
                        _LOSS_NAMES[kind, net.head_type], "fine-tuning everything (extractor included)")
        net.mirror = kind == "grasp" and cfg.grasp_mirror  # at inference; the cached features are unmirrored
        metrics = {"cv": [{k: v for k, v in r.items()} for r in table], "best": {"lr": best["lr"], "reg": best["reg"]},
                   "held_out": held, "cv_s": t_cv, "train_s": t_final, "curve": curve}
        if tuned is not None:
            metrics["finetune"] = tuned
        path = save_model(net, out / f"{kind}.pt", prep, image_size=image_size_of(ds), config=cfg.to_dict(),
                          split={"train": train_r, "test": test_r},
                          metrics=metrics, data=str(data), command=command)
        _write_cv_csv(out / f"cv_{kind}.csv", table)
        _plot_curve(out / f"learning_curve_{kind}.png", curve, kind, _LOSS_NAMES[kind, net.head_type])
        summary[kind] = {"checkpoint": str(path), **{k: v for k, v in metrics.items() if k != "curve"}}
        nan = float("nan")
        if blind:
            res = f"not shown (blind; in {out / 'train.json'})"
        elif kind == "grasp":
            res = f"{held.get('error_px_mean', nan):.1f} ± {held.get('error_px_std', nan):.1f} px"
        else:
            res = f"accuracy {held.get('accuracy', nan):.3f}, false-covered {held.get('false_covered_rate', nan):.3f}"
        _log(stream, f"{kind}: best lr {best['lr']:g}, reg {best['reg']:g}; held-out {res} "
                     f"({t_cv:.0f} s cross-validation, {t_final:.0f} s final training) -> {path}")
    (out / "train.json").write_text(json.dumps(summary, indent=2, default=float) + "\n", encoding="utf-8")
    return summary


def _finetune_options_record(cfg: TrainConfig) -> dict:
    """The fine-tuning's augmentation and sampling as its records give them (``shift``, ``scale``,
    ``pull_weights``)."""
    return {"shift": cfg.finetune_shift, "scale": cfg.finetune_scale,
            "pull_weights": list(cfg.finetune_pull_weights)}


def _finetune_stage(net, train_ds: Dataset, test_ds: Dataset, prep: Preprocessing, cfg: TrainConfig, reg: float,
                    held_before: dict, stream: TextIO | None, blind: bool = False) -> dict:
    """:func:`finetune` on the augmented training images; the record of it, with the held-out figure after
    (``held_out``, the whole network on the held-out images) and before (the head on cached features).
    ``blind``: no held-out curve, and no held-out figure in the log (the record still has the final one)."""
    _log(stream, f"fine-tuning the whole grasp network for {cfg.finetune_steps} steps from lr {cfg.finetune_lr:g} ...")
    t0 = time.perf_counter()
    bank = ImageBank.build(train_ds.filter(labelled=True), prep, cfg.augment, cfg.seed, stream)
    test_bank = ImageBank.build(test_ds.filter(labelled=True), prep, False, cfg.seed) if len(test_ds) else None
    curve = finetune(net, bank, None if blind else test_bank, cfg, reg, stream)
    held = {}
    if test_bank is not None:
        held = evaluate_images(net, test_bank, test_bank.rows(labelled=True))
        held.pop("errors")
    rec = {"steps": cfg.finetune_steps, "lr": cfg.finetune_lr, "reg": reg, "schedule": "cosine",
           **_finetune_options_record(cfg),
           "images": int(len(bank.rows(labelled=True))), "s": time.perf_counter() - t0,
           "held_out_before": held_before, "held_out": held, "curve": curve}
    if blind:
        _log(stream, f"fine-tuned ({rec['s']:.0f} s); the held-out figures are not shown (blind)")
    else:
        _log(stream, f"fine-tuned: held-out {held_before.get('error_px_mean', float('nan')):.1f} -> "
                     f"{held.get('error_px_mean', float('nan')):.1f} px ({rec['s']:.0f} s)")
    return rec


def finetune_checkpoint(model: str | Path, data: str | Path, out: str | Path, steps: int = 2000, lr: float = 1e-3,
                        threads: int = 2, stream: TextIO | None = STDERR, command: str = "",
                        selection: dict | None = None, shift: float = 0.0, scale: float = 0.0,
                        pull_weights=(), blind: bool = False) -> dict:
    """``bedtask finetune``: fine-tune the grasp checkpoint ``model`` (trained by :func:`train` with a frozen
    extractor) as ``bedtask train --finetune`` would have, on the training rollouts of its own split of
    ``data``, and write ``out/grasp.pt`` and the fine-tuning curve; the ``success.pt`` beside ``model`` is
    copied to ``out`` when ``out`` has none, so that ``out`` is a models folder for ``bedtask evaluate``.
    ``selection``: the record of :func:`select_finetune_lr` that chose ``lr``, kept in the checkpoint's
    fine-tuning record.  ``shift`` and ``scale``: the fine-tuning's geometric augmentation
    (:attr:`TrainConfig.finetune_shift`, ``finetune_scale``); ``pull_weights``: how much more often the frames
    of the first pulls are drawn (:attr:`TrainConfig.finetune_pull_weights`).  ``blind``: no held-out figure
    in the log and no held-out learning curve, for a network made beside a validation decision still to be
    taken; the final held-out figure is still written to ``finetune.json`` and the checkpoint, to be read after
    the decision.  Returns the fine-tuning record."""
    from .model import save_model

    src, cfg, ds, split = _finetune_source(model, data, steps, threads, lr, shift, scale, pull_weights)
    rec = src.record
    net, prep = src.net, src.prep
    mirror, net.mirror = net.mirror, False  # the checkpoint's own mirror setting, kept
    held_before = rec.get("metrics", {}).get("held_out", {})
    tuned = _finetune_stage(net, ds.filter(rollouts=split["train"]), ds.filter(rollouts=split["test"]), prep, cfg,
                            float(rec.get("metrics", {}).get("best", {}).get("reg", 0.0)), held_before, stream,
                            blind)
    net.mirror = mirror
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if selection is not None:
        tuned["selection"] = {k: selection[k] for k in ("steps", "val", "validation_rollouts", "head_validation",
                                                        "table", "best_lr")}
    metrics = dict(rec.get("metrics", {}), held_out=tuned.pop("held_out"), finetune=tuned)
    keep = {k: v for k, v in rec.items() if k not in ("format", "kind", "extractor", "head", "input_size",
                                                       "image_size", "preprocessing", "mirror", "config",
                                                       "metrics", "command", "data")}
    path = save_model(net, out / "grasp.pt", prep, image_size=src.image_size, **keep, config=cfg.to_dict(),
                      metrics=metrics, data=str(data), command=command, finetuned_from=str(model))
    _plot_curve(out / "learning_curve_grasp_finetune.png", tuned["curve"], "grasp", _LOSS_NAMES["grasp", net.head_type],
                "fine-tuning everything (extractor included)")
    _copy_success(model, out, stream)
    summary = {"command": command, "from": str(model), "checkpoint": str(path), "held_out": metrics["held_out"],
               **{k: v for k, v in tuned.items() if k != "curve"}}
    (out / "finetune.json").write_text(json.dumps(summary, indent=2, default=float) + "\n", encoding="utf-8")
    return summary


def select_finetune_lr(model: str | Path, data: str | Path, out: str | Path, lrs=(1e-4, 3e-4, 1e-3),
                       steps: int = 2000, val: float = 0.1, threads: int = 2, stream: TextIO | None = STDERR,
                       command: str = "", shift: float = 0.0, scale: float = 0.0,
                       fit_head: str | Path | None = None, pull_weights=()) -> dict:
    """``bedtask finetune --select-lr``: choose the fine-tuning learning rate of the grasp checkpoint ``model``
    without looking at its held-out rollouts.

    A fraction ``val`` of each robot's *training* rollouts (of the checkpoint's own split) becomes a
    validation set.  The head is trained again, as :func:`train`'s final fit did (the checkpoint's
    configuration, its cross-validated lr and reg, the pre-trained extractor), on the rest (``fit``), so
    that no validation frame has been trained on; then each ``lr`` fine-tunes a copy of it for ``steps``
    steps on the fit rollouts' augmented images, and is scored on the validation frames.  The lowest mean
    error wins; every candidate fine-tunes with the same ``shift``, ``scale`` and ``pull_weights`` (as
    :func:`finetune_checkpoint`).  Writes ``out/finetune_selection.json``, ``.csv``, every candidate as
    ``out/lr-<lr>/grasp.pt`` (a models folder for ``bedtask evaluate``, whose held-out rollouts are the
    checkpoint's, untouched) and the refitted head before any fine-tuning as ``out/fit-head.pt``.
    ``fit_head``: such a ``fit-head.pt`` of an earlier selection of the same checkpoint, used instead of
    refitting the head (the refit took 15–30 min on two cores); it must have been fitted on exactly
    this selection's fit rollouts with this configuration's head.  Returns the selection record
    (``best_lr``, ``table``)."""
    import copy
    from dataclasses import replace

    from .model import save_model

    lrs = tuple(float(x) for x in lrs)
    if not lrs or any(not x > 0 for x in lrs):
        raise ConfigError(f"the learning rates to choose from must be positive, got {lrs}")
    if not 0.0 < val < 0.9:
        raise ConfigError(f"the validation fraction must be in (0, 0.9), got {val}")
    src, cfg, ds, split = _finetune_source(model, data, steps, threads, None, shift, scale, pull_weights)
    rec = src.record
    train_ds = ds.filter(rollouts=split["train"])
    fit_r, val_r = split_rollouts(train_ds, val, cfg.seed + 1)
    _log(stream, f"selection: {len(fit_r)} training rollouts to fit, {len(val_r)} to validate on; "
                 f"the {len(split['test'])} held-out rollouts are not touched")
    best = rec.get("metrics", {}).get("best", {})
    best = {"lr": float(best.get("lr", cfg.lrs[0])), "reg": float(best.get("reg", 0.0))}
    reg = best["reg"]
    extractor, prep = src.net.extractor, src.prep
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if fit_head is not None:
        net, head_val = _fit_head(fit_head, model, fit_r, cfg)
        _log(stream, f"selection: the head fitted on the fit rollouts is {fit_head}")
    else:
        bank = compute_features(train_ds, extractor, prep, cfg.augment, cfg.seed, stream=stream,
                                cache_dir=Path(model).parent / "cache")
        fit_mask = np.isin(np.array([s.rollout for s in train_ds]), fit_r)
        net = make_net("grasp", extractor, cfg.head_for("grasp"))
        _log(stream, "selection: training the head on the fit rollouts, as the checkpoint's final fit ...")
        _train_with_curve(net, bank, bank.rows(fit_mask, labelled=True), "grasp", best, cfg, None, None, stream)
        head_val = evaluate_head(net, bank, bank.rows(~fit_mask, labelled=True, original_only=True), "grasp")
        head_val.pop("errors")
        del bank
    save_model(net, out / "fit-head.pt", prep, image_size=src.image_size,
               config=replace(cfg, finetune_steps=0, finetune_shift=0.0, finetune_scale=0.0,
                              finetune_pull_weights=()).to_dict(),
               split={"train": fit_r, "test": split["test"]},
               validation=val_r, data=str(data), metrics={"best": best, "validation": head_val},
               command=command, fit_head_of=str(model))
    t_head = time.perf_counter() - t0
    _log(stream, f"selection: head on the fit rollouts, validation {head_val['error_px_mean']:.1f} px "
                 f"({t_head:.0f} s)")
    fit_bank = ImageBank.build(train_ds.filter(rollouts=fit_r, labelled=True), prep, cfg.augment, cfg.seed, stream)
    val_bank = ImageBank.build(train_ds.filter(rollouts=val_r, labelled=True), prep, False, cfg.seed)
    table = []
    for lr in lrs:
        t1 = time.perf_counter()
        cand = copy.deepcopy(net)
        c_cfg = replace(cfg, finetune_lr=lr)
        _log(stream, f"selection: fine-tuning from lr {lr:g} for {steps} steps ...")
        curve = finetune(cand, fit_bank, val_bank, c_cfg, reg, stream, val_name="validation")
        m = evaluate_images(cand, val_bank, val_bank.rows(labelled=True))
        errors = m.pop("errors")
        folder = out / f"lr-{lr:g}"
        row = {"lr": lr, "steps": int(steps), **m, "error_px_median": float(np.median(errors)),
               "within_20px": float(np.mean(errors <= 20)), "s": time.perf_counter() - t1,
               "checkpoint": str(folder / "grasp.pt")}
        table.append(row)
        folder.mkdir(exist_ok=True)
        cand.mirror = src.net.mirror
        save_model(cand, folder / "grasp.pt", prep, image_size=src.image_size, config=c_cfg.to_dict(),
                   split={"train": fit_r, "test": split["test"]}, validation=val_r, data=str(data),
                   metrics={"best": best, "validation": row,
                            "finetune": {"steps": int(steps), "lr": lr, "reg": reg, "schedule": "cosine",
                                         **_finetune_options_record(c_cfg),
                                         "curve": curve, "validation_before": head_val}},
                   command=command, finetuned_from=str(model))
        _plot_curve(folder / "learning_curve_grasp_finetune.png", curve, "grasp", _LOSS_NAMES["grasp", cand.head_type],
                    f"fine-tuning from lr {lr:g}", val_name="validation")
        _copy_success(model, folder, stream)
        _log(stream, f"selection: lr {lr:g}: validation {m['error_px_mean']:.1f} ± {m['error_px_std']:.1f} px, "
                     f"median {row['error_px_median']:.1f} ({row['s']:.0f} s) -> {row['checkpoint']}")
    winner = min(table, key=lambda r: r["error_px_mean"])
    summary = {"command": command, "from": str(model), "data": str(data), "steps": int(steps), "val": val,
               **_finetune_options_record(cfg),
               "fit_rollouts": fit_r, "validation_rollouts": val_r, "head_s": t_head, "head_validation": head_val,
               "table": table, "best_lr": winner["lr"], "best_checkpoint": winner["checkpoint"]}
    (out / "finetune_selection.json").write_text(json.dumps(summary, indent=2, default=float) + "\n",
                                                 encoding="utf-8")
    lines = ["lr,steps,val_mean_px,val_std_px,val_median_px,within_20px,s"]
    lines += [f"{r['lr']:g},{r['steps']},{r['error_px_mean']:.2f},{r['error_px_std']:.2f},{r['error_px_median']:.2f},"
              f"{r['within_20px']:.3f},{r['s']:.0f}" for r in table]
    (out / "finetune_selection.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _log(stream, f"selection: lr {winner['lr']:g} wins ({winner['error_px_mean']:.1f} px on validation)")
    return summary


def _fit_head(path, model, fit_r: list[str], cfg: TrainConfig):
    """The network and validation record of an earlier selection's ``fit-head.pt`` (:func:`select_finetune_lr`),
    checked to be a head of ``cfg``'s kind fitted on exactly the rollouts ``fit_r``."""
    from .model import load_model

    head = load_model(path, kind="grasp")
    rec = head.record
    if "fit_head_of" not in rec:
        raise ConfigError(f"{path} is not the head of a fine-tuning selection (no fit_head_of record; "
                          "give the fit-head.pt of an earlier `bedtask finetune --select-lr`)")
    if sorted(rec.get("split", {}).get("train", [])) != sorted(fit_r):
        raise ConfigError(f"{path} was fitted on other rollouts than this selection's {len(fit_r)} fit rollouts "
                          f"(it is {rec['fit_head_of']}'s; this selection is {model}'s, or its validation "
                          "fraction differs)")

    def plain(d) -> dict:
        return json.loads(json.dumps(dict(d)))  # tuples and lists alike

    if plain(head.net.head_kwargs) != plain(cfg.head_for("grasp")):
        raise ConfigError(f"{path} has another head than {model}'s configuration")
    return head.net, dict(rec.get("metrics", {}).get("validation", {}))


def _finetune_source(model, data, steps: int, threads: int, lr: float | None = None, shift: float = 0.0,
                     scale: float = 0.0, pull_weights=()):
    """``(checkpoint, config, dataset, split)`` for fine-tuning the grasp checkpoint ``model`` on ``data``:
    the checkpoint's configuration with ``steps`` fine-tuning steps (and ``lr``, if given), the geometric
    augmentation ``shift`` and ``scale`` and the ``pull_weights``, checked; a checkpoint already fine-tuned is
    refused (fine-tune the one it came from)."""
    import torch

    from .model import load_model

    src = load_model(model, kind="grasp")
    cfg = TrainConfig.from_dict(src.record.get("config", {}))
    if cfg.finetune_steps:
        raise ConfigError(f"{model} is already fine-tuned ({cfg.finetune_steps} steps); fine-tune the "
                          "checkpoint it was fine-tuned from")
    cfg.finetune_steps, cfg.threads = int(steps), int(threads)
    cfg.finetune_shift, cfg.finetune_scale = float(shift), float(scale)
    cfg.finetune_pull_weights = tuple(float(w) for w in pull_weights)
    if lr is not None:
        cfg.finetune_lr = float(lr)
    cfg.validate()
    if not cfg.finetune_steps:
        raise ConfigError("fine-tuning needs at least one step")
    torch.set_num_threads(cfg.threads)
    ds, split = _checkpoint_data(model, data, src.record, cfg)
    return src, cfg, ds, split


def _checkpoint_data(model, data, rec: dict, cfg: TrainConfig) -> tuple[Dataset, dict]:
    """The dataset ``data`` (the checkpoint's robots) and the checkpoint's split, checked to be in it."""
    split = rec.get("split") or {}
    ds = Dataset.open(data).filter(robots=cfg.robots)
    known = set(ds.rollouts())
    missing = [r for r in split.get("train", []) + split.get("test", []) if r not in known]
    if not split.get("train") or missing:
        raise ConfigError(f"{data} does not hold the rollouts {model} was trained on "
                          f"({len(missing)} of its split missing, e.g. {missing[:3]})")
    return ds, split


def _copy_success(model, out: Path, stream: TextIO | None) -> None:
    """Copy the ``success.pt`` beside ``model`` to ``out`` (when it has none), so that ``out`` is a models
    folder for ``bedtask evaluate``."""
    success = Path(model).parent / "success.pt"
    if success.is_file() and not (out / "success.pt").exists():
        import shutil

        shutil.copy2(success, out / "success.pt")
        _log(stream, f"copied {success} beside it (the success network is not fine-tuned)")


def _input_size() -> tuple[int, int]:
    from .nets import INPUT_SIZE

    return tuple(INPUT_SIZE)


def _train_with_curve(net, bank, rows, kind, best, cfg, test_bank, val_rows, stream):
    """Final training on all folds, recording the training loss and the held-out figure every few steps
    (the held-out frames are only watched, never used to choose anything)."""
    val_fn = None
    if test_bank is not None and len(val_rows):
        key = "error_px_mean" if kind == "grasp" else "accuracy"

        def val_fn(n):
            return evaluate_head(n, test_bank, val_rows, kind)[key]

    return train_head(net, bank, rows, kind, best["lr"], best["reg"], cfg.steps, cfg.batch, cfg.seed,
                      val_fn=val_fn, curve_every=max(1, cfg.steps // 20), stream=stream, label=f"{kind} ",
                      schedule=cfg.schedule)


_LOSS_NAMES = {("grasp", "regression"): "L2", ("grasp", "heatmap"): "KL divergence over cells",
               ("success", "regression"): "BCE"}


def _write_cv_csv(path: Path, table: list[dict]) -> None:
    lines = ["kind,lr,reg,folds,steps,mean,std,wall_s," + ",".join(f"fold{i}" for i in range(table[0]["folds"]))]
    for r in table:
        lines.append(f"{r['kind']},{r['lr']:g},{r['reg']:g},{r['folds']},{r['steps']},{r['mean']:.4f},{r['std']:.4f},"
                     f"{r['wall_s']:.1f}," + ",".join(f"{x:.4f}" for x in r["per_fold"]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _plot_curve(path: Path, curve: list[dict], kind: str, loss_name: str = "L2", stage: str = "learning curve",
                val_name: str = "held-out") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    steps = [p["step"] for p in curve]
    ax.plot(steps, [p["train_loss"] for p in curve], label="training loss", color="tab:blue")
    ax.set_xlabel("Adam step")
    ax.set_ylabel(f"training loss ({loss_name})")
    if any("val" in p for p in curve):
        ax2 = ax.twinx()
        ax2.plot(steps, [p.get("val", np.nan) for p in curve], color="tab:red",
                 label=f"{val_name} error (px)" if kind == "grasp" else f"{val_name} accuracy")
        ax2.set_ylabel(f"{val_name} L2 error at 640x480 (px)" if kind == "grasp" else f"{val_name} accuracy")
        fig.legend(loc="upper right", bbox_to_anchor=(0.86, 0.86), fontsize=8)
    ax.set_title(f"{kind} network: {stage}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
