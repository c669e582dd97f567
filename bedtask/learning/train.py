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
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .banks import FeatureBank, ImageBank, compute_features, extractor_key, image_size_of, network_inputs
from .config import DEFAULT_HEAD, GRASP_HEADS, TrainConfig
from .crossval import best_setting, cross_validate, grouped_folds, split_rollouts
from .dataset import data_text, open_datasets, sampling_weights, truth_mask
from .fit import (
    _LOSS_NAMES,
    _train_with_curve,
    cosine_schedule,
    evaluate_head,
    evaluate_images,
    make_net,
    metrics_of,
    train_head,
)
from .outputs import _plot_curve, _write_cv_csv
from .preprocess import Preprocessing
from .tuning import _finetune_stage, finetune, finetune_checkpoint, select_finetune_lr

__all__ = ["DEFAULT_HEAD", "GRASP_HEADS", "FeatureBank", "ImageBank", "TrainConfig", "best_setting",
           "compute_features", "cosine_schedule", "cross_validate", "evaluate_head", "evaluate_images",
           "extractor_key", "finetune", "finetune_checkpoint", "grouped_folds", "image_size_of", "make_net",
           "metrics_of", "network_inputs", "select_finetune_lr", "split_rollouts", "train", "train_head"]

log = logging.getLogger(__name__)


def train(data, out: str | Path, cfg: TrainConfig, kinds=("grasp", "success"), command: str = "") -> dict:
    """Train ``kinds`` on the dataset ``data``; write checkpoints, CV tables and curves to ``out``.

    ``data`` is a folder, or several as a list of folders or ``(folder, weight)`` pairs
    (:func:`~bedtask.learning.dataset.open_datasets`): each dataset's rollouts are split apart, and training
    (cross-validation too) draws each dataset's frames in proportion to its weight.  The success network trains
    only on datasets whose frames have the simulator's coverage (not on recorded frames, ``bedtask import-bag``).
    """
    import torch

    from .extractor import load_extractor
    from .model import save_model

    cfg.validate()
    if cfg.input != "depth" and any(k != "grasp" for k in kinds):
        raise ConfigError(f"only the grasp network can take {cfg.input} images (the success network takes depth); "
                          "train it alone (--kinds grasp) and the success network in a depth run")
    torch.set_num_threads(cfg.threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ds = open_datasets(data).filter(robots=cfg.robots)
    data = data_text(data)
    if len(ds) == 0:
        raise ConfigError(f"{data}: no samples of robots {', '.join(cfg.robots)}")
    truth = truth_mask(ds)
    if "success" in kinds and not truth.any():
        raise ConfigError(f"{data}: recorded frames have no coverage truth, so the success network cannot train on "
                          "them: train the grasp network alone (--kinds grasp), or add a simulated dataset")
    for src in ds.sources:
        log.info(f"data: {src.name} ({src.root}), weight {src.weight:g}: "
                 f"{sum(s.source == src.name for s in ds)} frames" + ("" if src.truth else ", no coverage truth"))
    prep = Preprocessing(size=_input_size(), input=cfg.input)
    if cfg.input != "depth":
        log.info(f"input: the frames' {cfg.input} images (the grasp network's preprocessing records it)")
    train_r, test_r = split_rollouts(ds, cfg.holdout, cfg.seed)
    log.info(f"data: {len(ds)} frames, {len(ds.rollouts())} rollouts; {len(train_r)} rollouts for training, "
                 f"{len(test_r)} held out")
    extractor = load_extractor(cfg.extractor)
    train_ds = ds.filter(rollouts=train_r)
    t0 = time.perf_counter()
    bank = compute_features(train_ds, extractor, prep, cfg.augment, cfg.seed, cache_dir=out / "cache")
    test_ds = ds.filter(rollouts=test_r)
    test_bank = compute_features(test_ds, extractor, prep, False, cfg.seed, cache_dir=out / "cache") \
        if len(test_ds) else None
    t_feat = time.perf_counter() - t0
    everything = np.ones(len(train_ds), bool)
    train_truth = truth_mask(train_ds)
    summary = {"command": command, "config": cfg.to_dict(), "frames": len(ds), "train_frames": len(train_ds),
               "test_frames": len(test_ds), "features_s": t_feat, "split": {"train": train_r, "test": test_r}}
    for kind in kinds:
        t1 = time.perf_counter()
        mask = everything if kind == "grasp" else train_truth
        table = cross_validate(bank, mask, kind, extractor, cfg, ds=train_ds if ds.sources else None)
        best = best_setting(table, kind)
        t_cv = time.perf_counter() - t1
        net = make_net(kind, extractor, cfg.head_for(kind))
        rows = bank.rows(mask, labelled=kind == "grasp")
        val_rows = test_bank.rows(None if kind == "grasp" else truth_mask(test_ds), labelled=kind == "grasp") \
            if test_bank is not None else None
        t2 = time.perf_counter()
        curve = _train_with_curve(net, bank, rows, kind, best, cfg, test_bank, val_rows,
                                  weights=sampling_weights(train_ds, bank.sample, rows))
        t_final = time.perf_counter() - t2
        held = evaluate_head(net, test_bank, val_rows, kind) if test_bank is not None else {}
        held.pop("errors", None)
        tuned = None
        if kind == "grasp" and cfg.finetune_steps:
            tuned = _finetune_stage(net, train_ds, test_ds, prep, cfg, best["reg"], held)
            held = tuned.pop("held_out")
            _plot_curve(out / "learning_curve_grasp_finetune.png", tuned["curve"], kind,
                        _LOSS_NAMES[kind, net.head_type], "fine-tuning everything (extractor included)")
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
        if kind == "grasp":
            res = f"{held.get('error_px_mean', nan):.1f} ± {held.get('error_px_std', nan):.1f} px"
        else:
            res = f"accuracy {held.get('accuracy', nan):.3f}, false-covered {held.get('false_covered_rate', nan):.3f}"
        log.info(f"{kind}: best lr {best['lr']:g}, reg {best['reg']:g}; held-out {res} "
                     f"({t_cv:.0f} s cross-validation, {t_final:.0f} s final training) -> {path}")
    if ds.sources:
        summary["datasets"] = [{"name": s.name, "data": str(s.root), "weight": s.weight, "truth": s.truth,
                                "frames": sum(x.source == s.name for x in ds)} for s in ds.sources]
    (out / "train.json").write_text(json.dumps(summary, indent=2, default=float) + "\n", encoding="utf-8")
    return summary


def _input_size() -> tuple[int, int]:
    from .nets import INPUT_SIZE

    return tuple(INPUT_SIZE)
