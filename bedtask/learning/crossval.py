"""The split and the choice of a setting: held-out rollouts (:func:`split_rollouts`) and cross-validation
grouped by rollout (:func:`cross_validate`, :func:`best_setting`)."""

from __future__ import annotations

import logging
import time

import numpy as np

from ..errors import ConfigError
from .banks import FeatureBank
from .config import TrainConfig
from .dataset import Dataset, sampling_weights
from .fit import evaluate_head, make_net, train_head

log = logging.getLogger(__name__)


def split_rollouts(ds: Dataset, holdout: float, seed: int) -> tuple[list[str], list[str]]:
    """``(train, test)`` rollout ids: ``holdout`` of each robot's rollouts (at least one) held out; of a run on
    several datasets, of each dataset's robot's rollouts."""
    rng = np.random.default_rng([seed, 77])
    train, test = [], []
    for source, robot in sorted({(s.source, s.robot) for s in ds}):
        rids = sorted({s.rollout for s in ds if s.robot == robot and s.source == source})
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


def cross_validate(bank: FeatureBank, train_mask: np.ndarray, kind: str, extractor, cfg: TrainConfig,
                   ds: Dataset | None = None) -> list[dict]:
    """Grouped ``cfg.folds``-fold cross-validation of every (lr, reg) over the samples in ``train_mask``:
    one row per setting.  The frames of a rollout all fall in the same fold.  ``ds``: the bank's dataset, when
    it is several, whose weights the training draws by (:func:`~bedtask.learning.dataset.sampling_weights`)."""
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
                w = sampling_weights(ds, bank.sample, tr) if ds is not None else None
                train_head(net, bank, tr, kind, lr, reg, cfg.cv_steps, cfg.batch, cfg.seed + k, weights=w)
                m = evaluate_head(net, bank, va, kind)
                scores.append(m["error_px_mean"] if kind == "grasp" else m["accuracy"])
            row = {"kind": kind, "lr": lr, "reg": reg, "folds": cfg.folds, "steps": cfg.cv_steps,
                   "mean": float(np.mean(scores)), "std": float(np.std(scores)), "per_fold": scores,
                   "wall_s": time.perf_counter() - t0}
            table.append(row)
            unit = "px" if kind == "grasp" else "accuracy"
            log.info(f"cv {kind}: lr {lr:g}, reg {reg:g}: {row['mean']:.3f} ± {row['std']:.3f} {unit} "
                         f"({row['wall_s']:.0f} s)")
    return table


def best_setting(table: list[dict], kind: str) -> dict:
    """The cross-validated setting with the lowest error (grasp) or highest accuracy (success)."""
    return min(table, key=lambda r: r["mean"]) if kind == "grasp" else max(table, key=lambda r: r["mean"])
