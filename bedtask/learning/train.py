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
Gaussian at the label (:class:`~bedtask.learning.heads.HeatmapHead`); or the
paper's head, regressing the pick point ``(x/640 - 0.5, y/480 - 0.5)`` with the
L2 loss.  The default heatmap head is an ensemble of 5 such heads (``members``)
whose score maps are averaged.  The held-out figures ``train`` prints are the
head's on cached features (or, once fine-tuned, the whole network's);
``bedtask evaluate`` measures the deployed network.  L2 regularisation is Adam's weight
decay.  The success network has the paper's head with one logit (binary cross-entropy): is the near side
covered enough (``covered`` in the dataset).  The grasp network trains on
frames with a label; the success network on all frames.

With ``TrainConfig(input="rgb")`` (``bedtask train --input rgb``) the grasp network is trained the same way
on the frames' RGB images instead (the paper's Section 5.3.1); its checkpoint's preprocessing records
``"input": "rgb"`` and everything that loads it feeds it ``obs.rgb``.  Only the grasp network has an RGB
variant: a run with ``input="rgb"`` trains ``kinds=("grasp",)``.

The pieces live in their own modules: :mod:`~bedtask.learning.config` (:class:`TrainConfig`),
:mod:`~bedtask.learning.banks` (features and images in memory), :mod:`~bedtask.learning.fit` (the training
loop), :mod:`~bedtask.learning.crossval` (split and cross-validation), :mod:`~bedtask.learning.tuning`
(fine-tuning) and :mod:`~bedtask.learning.outputs` (tables and curves); their public names are importable
from here too.
"""


from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .banks import FeatureBank, ImageBank, compute_features, extractor_key, image_size_of, network_inputs
from .config import DEFAULT_HEAD, GRASP_HEADS, TrainConfig
from .crossval import best_setting, cross_validate, grouped_folds, split_rollouts
from .dataset import Dataset, data_text, open_datasets, sampling_weights, truth_mask
from .fit import (
    LOSS_NAMES,
    cosine_schedule,
    evaluate_head,
    evaluate_images,
    make_net,
    metrics_of,
    train_head,
    train_with_curve,
)
from .outputs import plot_curve, write_cv_csv
from .preprocess import Preprocessing
from .tuning import finetune, finetune_checkpoint, finetune_stage, select_finetune_lr

__all__ = ["DEFAULT_HEAD", "GRASP_HEADS", "FeatureBank", "ImageBank", "TrainConfig", "best_setting",
           "compute_features", "cosine_schedule", "cross_validate", "evaluate_head", "evaluate_images",
           "extractor_key", "finetune", "finetune_checkpoint", "grouped_folds", "image_size_of", "make_net",
           "metrics_of", "network_inputs", "select_finetune_lr", "split_rollouts", "train", "train_head"]

log = logging.getLogger(__name__)


@dataclass
class _Frames:
    """The frames of a training run: the dataset, its training and held-out parts (``split``: their rollout
    ids), the extractor, and the feature banks (the training part's augmented, the held-out part's not;
    ``test_bank`` is ``None`` without held-out frames)."""

    ds: Dataset
    train: Dataset
    test: Dataset
    split: dict
    extractor: Any
    bank: FeatureBank
    test_bank: FeatureBank | None


def train(data, out: str | Path, cfg: TrainConfig, kinds=("grasp", "success"), command: str = "") -> dict:
    """Train ``kinds`` on the dataset ``data``; write checkpoints, CV tables and curves to ``out``.

    ``data`` is a folder, or several as a list of folders or ``(folder, weight)`` pairs
    (:func:`~bedtask.learning.dataset.open_datasets`): each dataset's rollouts are split apart, and training
    (cross-validation too) draws each dataset's frames in proportion to its weight.  The success network trains
    only on datasets whose frames have the simulator's coverage (not on recorded frames, ``bedtask import-bag``).
    """
    import torch

    cfg.validate()
    if cfg.input != "depth" and any(k != "grasp" for k in kinds):
        raise ConfigError(f"only the grasp network can take {cfg.input} images (the success network takes depth); "
                          "train it alone (--kinds grasp) and the success network in a depth run")
    torch.set_num_threads(cfg.threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = open_datasets(data).filter(robots=cfg.robots)
    data = data_text(data)
    _check_data(ds, data, cfg, kinds)
    prep = Preprocessing(size=_input_size(), input=cfg.input)
    if cfg.input != "depth":
        log.info(f"input: the frames' {cfg.input} images (the grasp network's preprocessing records it)")
    frames, t_feat = _frames(ds, cfg, prep, out / "cache")
    summary = {"command": command, "config": cfg.to_dict(), "frames": len(ds), "train_frames": len(frames.train),
               "test_frames": len(frames.test), "features_s": t_feat, "split": frames.split}
    for kind in kinds:
        summary[kind] = _train_network(kind, frames, prep, cfg, out, data, command)
    if ds.sources:
        summary["datasets"] = [{"name": s.name, "data": str(s.root), "weight": s.weight, "truth": s.truth,
                                "frames": sum(x.source == s.name for x in ds)} for s in ds.sources]
    (out / "train.json").write_text(json.dumps(summary, indent=2, default=float) + "\n", encoding="utf-8")
    return summary


def _check_data(ds: Dataset, data: str, cfg: TrainConfig, kinds) -> None:
    """Refuse data with nothing to train ``kinds`` on (no frames of the robots; the success network without
    coverage truth), and say what each dataset brings."""
    if len(ds) == 0:
        raise ConfigError(f"{data}: no samples of robots {', '.join(cfg.robots)}")
    if "success" in kinds and not truth_mask(ds).any():
        raise ConfigError(f"{data}: recorded frames have no coverage truth, so the success network cannot train on "
                          "them: train the grasp network alone (--kinds grasp), or add a simulated dataset")
    for src in ds.sources:
        log.info(f"data: {src.name} ({src.root}), weight {src.weight:g}: "
                 f"{sum(s.source == src.name for s in ds)} frames" + ("" if src.truth else ", no coverage truth"))


def _frames(ds: Dataset, cfg: TrainConfig, prep: Preprocessing, cache_dir: Path) -> tuple[_Frames, float]:
    """Hold out rollouts and compute the feature banks of both parts (:func:`compute_features`); the frames
    and the seconds the features took."""
    from .extractor import load_extractor

    train_r, test_r = split_rollouts(ds, cfg.holdout, cfg.seed)
    log.info(f"data: {len(ds)} frames, {len(ds.rollouts())} rollouts; {len(train_r)} rollouts for training, "
             f"{len(test_r)} held out")
    extractor = load_extractor(cfg.extractor)
    train_ds = ds.filter(rollouts=train_r)
    t0 = time.perf_counter()
    bank = compute_features(train_ds, extractor, prep, cfg.augment, cfg.seed, cache_dir=cache_dir)
    test_ds = ds.filter(rollouts=test_r)
    test_bank = compute_features(test_ds, extractor, prep, False, cfg.seed, cache_dir=cache_dir) \
        if len(test_ds) else None
    frames = _Frames(ds, train_ds, test_ds, {"train": train_r, "test": test_r}, extractor, bank, test_bank)
    return frames, time.perf_counter() - t0


def _train_network(kind: str, frames: _Frames, prep: Preprocessing, cfg: TrainConfig, out: Path, data: str,
                   command: str) -> dict:
    """One network of a run: cross-validate its setting, train it on all folds (and fine-tune a grasp network
    when ``cfg`` asks), write its checkpoint, CV table and curves to ``out``; its entry of ``train.json``."""
    from .model import save_model

    bank, test_bank, extractor = frames.bank, frames.test_bank, frames.extractor
    t1 = time.perf_counter()
    mask = np.ones(len(frames.train), bool) if kind == "grasp" else truth_mask(frames.train)
    table = cross_validate(bank, mask, kind, extractor, cfg, ds=frames.train if frames.ds.sources else None)
    best = best_setting(table, kind)
    t_cv = time.perf_counter() - t1
    net = make_net(kind, extractor, cfg.head_for(kind))
    rows = bank.rows(mask, labelled=kind == "grasp")
    val_rows = test_bank.rows(None if kind == "grasp" else truth_mask(frames.test), labelled=kind == "grasp") \
        if test_bank is not None else None
    t2 = time.perf_counter()
    curve = train_with_curve(net, bank, rows, kind, best, cfg, test_bank, val_rows,
                             weights=sampling_weights(frames.train, bank.sample, rows))
    t_final = time.perf_counter() - t2
    held = evaluate_head(net, test_bank, val_rows, kind) if test_bank is not None else {}
    held.pop("errors", None)
    tuned = None
    if kind == "grasp" and cfg.finetune_steps:
        tuned = finetune_stage(net, frames.train, frames.test, prep, cfg, best["reg"], held)
        held = tuned.pop("held_out")
        plot_curve(out / "learning_curve_grasp_finetune.png", tuned["curve"], kind,
                   LOSS_NAMES[kind, net.head_type], "fine-tuning everything (extractor included)")
    metrics = {"cv": [{k: v for k, v in r.items()} for r in table], "best": {"lr": best["lr"], "reg": best["reg"]},
               "held_out": held, "cv_s": t_cv, "train_s": t_final, "curve": curve}
    if tuned is not None:
        metrics["finetune"] = tuned
    path = save_model(net, out / f"{kind}.pt", prep, image_size=image_size_of(frames.ds), config=cfg.to_dict(),
                      split=dict(frames.split), metrics=metrics, data=str(data), command=command)
    write_cv_csv(out / f"cv_{kind}.csv", table)
    plot_curve(out / f"learning_curve_{kind}.png", curve, kind, LOSS_NAMES[kind, net.head_type])
    log.info(f"{kind}: best lr {best['lr']:g}, reg {best['reg']:g}; held-out {_held_out_text(kind, held)} "
             f"({t_cv:.0f} s cross-validation, {t_final:.0f} s final training) -> {path}")
    return {"checkpoint": str(path), **{k: v for k, v in metrics.items() if k != "curve"}}


def _held_out_text(kind: str, held: dict) -> str:
    """The held-out figure of a network as the log says it."""
    nan = float("nan")
    if kind == "grasp":
        return f"{held.get('error_px_mean', nan):.1f} ± {held.get('error_px_std', nan):.1f} px"
    return f"accuracy {held.get('accuracy', nan):.3f}, false-covered {held.get('false_covered_rate', nan):.3f}"


def _input_size() -> tuple[int, int]:
    from .nets import INPUT_SIZE

    return tuple(INPUT_SIZE)
