"""Pre-train the shipped ``bedtask-tiny`` feature extractor on a synthetic depth-image task.

The paper's extractor was pre-trained on Pascal VOC.  Nothing can be downloaded
here, so this module stands in for ImageNet/VOC pre-training with a broad,
procedurally generated task on depth-like images (:mod:`bedtask.learning.scenes`).  It uses no bed-making
data and not the bedtask simulator: the scenes are generic (planes and ramps, tables,
boxes, Gaussian bumps, sheets with folds and creases, seen from above at an angle
by a noisy depth sensor), so the features learnt are generic too — edges,
corners, local maxima, slopes and heights.

Each scene comes with targets (element types, corner and peak heatmaps, edges, depth gradient and depth at
the extractor's stride: :mod:`bedtask.learning.scenes`).  Small heads on the extractor's features predict
these during pre-training only; they are discarded and only the extractor is saved (with
:func:`bedtask.learning.extractor.save_extractor`, plus a JSON training record).

Run::

    .venv/bin/python -m bedtask.learning.pretrain --out bedtask/models/extractor.pt --minutes 35 --seed 0 --threads 2

(the shipped file's run; its record, ``bedtask/models/extractor.json``, has the steps and losses).

``--init FILE`` continues from an earlier run's extractor file instead of random weights (a warm restart:
the same recipe on scenes that run did not see, with fresh pre-training heads); the record keeps the earlier
run's and counts the images of both.

Training uses one thread by default (``--threads``).  Given the seed it is
deterministic except for the number of steps, which is fitted to ``--minutes``
from the timing of the first steps; ``--steps N`` fixes it (the record says how
many steps were run, so a run can be repeated exactly).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from bedtask.errors import ConfigError
from bedtask.learning.extractor import ExtractorSpec, FeatureExtractor, build_extractor, load_extractor, save_extractor
from bedtask.learning.nets import INPUT_SIZE
from bedtask.learning.scenes import ELEMENTS, make_batch, save_preview

log = logging.getLogger(__name__)

#: Default shipped-extractor location (relative to the repository root).
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "models" / "extractor.pt"

TASK_NAME = "bedtask-synthetic-depth-v1"

#: Scene size of the cheaper first part of training, and the fraction of the steps spent on it.
SMALL_SIZE = 160
SMALL_FRACTION = 0.7

#: What the record says of the task (the scenes of :mod:`bedtask.learning.scenes`).
TASK_DESCRIPTION = (
    "synthetic depth-like scenes (ramps and steps, tables, boxes, Gaussian bumps, draped polygon sheets with "
    "folds and creases, sensor noise and blur, holes and dots, random depth scale and height contrast), "
    "single channel triplicated; targets: element-type multi-label classification, corner and bump-peak "
    "heatmaps, object-boundary/discontinuity map, depth gradient and clean depth at stride 8; "
    "no bed-making data and no simulator"
)


# ----------------------------------------------------------------------------- model and losses

class PretrainHeads(nn.Module):
    """Pre-training-only heads on the extractor's features: light, so the information must be in the features."""

    def __init__(self, channels: int, n_labels: int = len(ELEMENTS), hidden: int = 64) -> None:
        super().__init__()
        self.dense = nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, 6, 1))
        self.cls = nn.Linear(2 * channels, n_labels)

    def forward(self, f: Tensor) -> dict[str, Tensor]:
        """Logits and regressions: ``labels`` (B, L), ``heat`` (B, 2, G, G), ``edge``, ``grad``, ``depth``."""
        d = self.dense(f)
        pooled = torch.cat([f.mean(dim=(2, 3)), f.amax(dim=(2, 3))], dim=1)
        return {"labels": self.cls(pooled), "heat": d[:, 0:2], "edge": d[:, 2], "grad": d[:, 3:5], "depth": d[:, 5]}


LOSS_WEIGHTS = {"labels": 1.0, "heat": 4.0, "edge": 1.0, "grad": 1.0, "depth": 10.0}


def losses(pred: dict[str, Tensor], batch: dict[str, Tensor]) -> dict[str, Tensor]:
    """Per-task losses (unweighted) and their weighted ``total``."""
    heat_w = 1.0 + 9.0 * batch["heat"]  # corners are sparse: weight the positives
    out = {
        "labels": F.binary_cross_entropy_with_logits(pred["labels"], batch["labels"]),
        "heat": F.binary_cross_entropy_with_logits(pred["heat"], batch["heat"], weight=heat_w),
        "edge": F.binary_cross_entropy_with_logits(pred["edge"], batch["edge"]),
        "grad": F.mse_loss(pred["grad"], batch["grad"]),
        "depth": F.mse_loss(pred["depth"], batch["depth"]),
    }
    out["total"] = sum(LOSS_WEIGHTS[k] * v for k, v in out.items())
    return out


@torch.no_grad()
def evaluate(extractor: FeatureExtractor, heads: PretrainHeads, val: list[dict[str, Tensor]]) -> dict[str, float]:
    """Validation losses and metrics in eval mode: label accuracy, corner recall/precision, edge F1."""
    extractor.eval()
    heads.eval()
    sums: dict[str, float] = {}
    tp_c = n_true = n_pred = tp_p = 0
    edge_tp = edge_fp = edge_fn = 0.0
    correct = total = 0
    for batch in val:
        pred = heads(extractor(batch["image"]))
        for k, v in losses(pred, batch).items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(batch["image"])
        correct += int(((pred["labels"] > 0) == (batch["labels"] > 0.5)).sum())
        total += batch["labels"].numel()
        e_pred, e_true = pred["edge"] > 0, batch["edge"] > 0.5
        edge_tp += float((e_pred & e_true).sum())
        edge_fp += float((e_pred & ~e_true).sum())
        edge_fn += float((~e_pred & e_true).sum())
        # corners: a true corner is a target cell >= 0.99; a predicted one a local maximum with p > 0.5
        prob = torch.sigmoid(pred["heat"][:, 0:1])
        local_max = (prob == F.max_pool2d(prob, 3, 1, 1)) & (prob > 0.5)
        true = batch["heat"][:, 0:1] > 0.6
        near_true = F.max_pool2d(true.float(), 3, 1, 1) > 0
        near_pred = F.max_pool2d(local_max.float(), 3, 1, 1) > 0
        n_true += int(true.sum())
        tp_c += int((true & near_pred).sum())
        n_pred += int(local_max.sum())
        tp_p += int((local_max & near_true).sum())
    n = sum(len(b["image"]) for b in val)
    out = {f"val_{k}": v / n for k, v in sums.items()}
    out["val_label_accuracy"] = correct / max(total, 1)
    out["val_corner_recall"] = tp_c / max(n_true, 1)
    out["val_corner_precision"] = tp_p / max(n_pred, 1)
    out["val_edge_f1"] = 2 * edge_tp / max(2 * edge_tp + edge_fp + edge_fn, 1.0)
    return out


@torch.no_grad()
def recalibrate_batchnorm(extractor: FeatureExtractor, rng: np.random.Generator, batches: int, batch_size: int) -> None:
    """Re-estimate BatchNorm statistics (cumulative average) with the final weights, as they will be frozen."""
    bns = [m for m in extractor.modules() if isinstance(m, nn.BatchNorm2d)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None
    extractor.train()
    for _ in range(batches):
        extractor(make_batch(rng, batch_size)["image"])
    for m in bns:
        m.momentum = 0.1
    extractor.eval()


# ----------------------------------------------------------------------------- training

#: Steps of the linear learning-rate warm-up; the cosine then decays to :data:`LR_FLOOR` of the peak.
WARMUP = 50
LR_FLOOR = 0.02


def warmup_cosine(step: int, total: int, warmup: int = WARMUP) -> float:
    """The learning rate of ``step`` (from 0) as a fraction of the peak: a linear warm-up over ``warmup`` steps,
    then a cosine from 1 down to :data:`LR_FLOOR` at ``total`` steps (and the floor after)."""
    if step < warmup:
        return (step + 1) / warmup
    done = min(1.0, (step - warmup) / max(1, total - warmup))
    return LR_FLOOR + (1 - LR_FLOOR) * 0.5 * (1 + math.cos(math.pi * done))


def lr_schedule(opt: torch.optim.Optimizer, total) -> torch.optim.lr_scheduler.LambdaLR:
    """:func:`warmup_cosine` as a scheduler of ``opt`` (stepped once after each optimiser step); ``total``: the
    number of steps, or a function returning it, read at each step (pre-training fits it to its time budget
    during the warm-up, which does not depend on it)."""
    n = total if callable(total) else (lambda: total)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda step: warmup_cosine(step, n()))



@dataclass
class _Run:
    """What a pre-training's loop did: its steps, the smoothed losses, the learning curve and its times."""

    steps: int
    ema: dict[str, float]
    history: list[dict]
    train_s: float
    data_s: float


def pretrain(
    out: Path,
    minutes: float = 10.0,
    seed: int = 0,
    steps: int | None = None,
    batch_size: int = 8,
    lr: float = 2e-3,
    val_images: int = 96,
    spec: ExtractorSpec | None = None,
    init: str | Path | None = None,
) -> dict:
    """Train, save the extractor to ``out`` and its record to ``out.with_suffix('.json')``; return the record.

    The first :data:`SMALL_FRACTION` of the steps use 160×160 scenes (about half the cost of a step), the rest
    the real 224×224 input; BatchNorm statistics are re-estimated at 224×224 with the final weights.

    ``init``: a bedtask extractor file (an earlier run's) to continue from, a warm restart of the same recipe:
    its weights and spec (``spec`` must then be None or the same), fresh pre-training heads (they are not
    saved), the same warm-up and cosine, and training scenes the earlier run did not see (drawn from
    ``[seed, 4]`` instead of ``seed``); the validation scenes are the same.  The record keeps the earlier
    run's (``init``), and ``images_seen_total`` counts both.

    Progress is a :func:`~bedtask.learning.log.progress` bar and messages go to this module's logger
    (``python -m bedtask.learning.pretrain`` prints them, :func:`~bedtask.learning.log.log_to_terminal`).
    """
    t_start = time.perf_counter()
    torch.manual_seed(seed)
    if init is not None:
        extractor, init_record = _initial_extractor(init, spec)
        rng = np.random.default_rng([seed, 4])
    else:
        extractor, init_record = build_extractor(spec or ExtractorSpec.tiny()), None
        rng = np.random.default_rng(seed)
    heads = PretrainHeads(extractor.out_channels)
    params = list(extractor.parameters()) + list(heads.parameters())
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    val = [make_batch(np.random.default_rng([seed, 1, i]), 32) for i in range(max(1, val_images // 32))]
    budget = minutes * 60.0 - (time.perf_counter() - t_start) - 30.0  # leave time for validation and saving
    run = _train(extractor, heads, opt, rng, steps, batch_size, budget, minutes)
    recalibrate_batchnorm(extractor, np.random.default_rng([seed, 2]), 8, 16)
    metrics = evaluate(extractor, heads, val)
    log.info("validation: " + "  ".join(f"{k} {v:.4f}" for k, v in metrics.items()))
    record = _record(extractor, run, init_record, metrics, val, seed=seed, batch_size=batch_size, lr=lr,
                     minutes=minutes, t_start=t_start)
    return _save(extractor, Path(out), record)


def _fitted_steps(step: int, t_train: float, budget: float, minutes: float) -> int:
    """The number of steps that fits the time ``budget`` (seconds), from the time of the first ``step``."""
    small, full = SMALL_SIZE, INPUT_SIZE[0]
    per_small = (time.perf_counter() - t_train) / step
    per_full = per_small * (full / small) ** 2
    total = max(step + 1, int(budget / (SMALL_FRACTION * per_small + (1 - SMALL_FRACTION) * per_full)))
    log.info(f"{per_small:.2f} s/step at {small}x{small}, ~{per_full:.2f} at {full}x{full} -> {total} "
             f"steps in {minutes:g} min")
    return total


def _train(extractor: FeatureExtractor, heads: PretrainHeads, opt: torch.optim.Optimizer, rng: np.random.Generator,
           steps: int | None, batch_size: int, budget: float, minutes: float) -> _Run:
    """The training loop: ``steps`` steps (``None``: as many as fit ``budget``, fitted after the first 15)."""
    from .log import progress

    total = steps
    sched = lr_schedule(opt, lambda: total if total is not None else 10_000)
    bar = progress(total=total, desc="pre-training", unit="step")
    step, ema, history = 0, {}, []
    t_train, t_data = time.perf_counter(), 0.0
    while True:
        if total is None and step == 15:  # fit the number of steps to the time budget
            total = _fitted_steps(step, t_train, budget, minutes)
            bar.total = total
            bar.refresh()
        if total is not None and step >= total:
            break
        size = SMALL_SIZE if step < SMALL_FRACTION * (total if total is not None else 1e9) else INPUT_SIZE[0]
        extractor.train()
        heads.train()
        t0 = time.perf_counter()
        batch = make_batch(rng, batch_size, size)
        t_data += time.perf_counter() - t0
        loss = losses(heads(extractor(batch["image"])), batch)
        opt.zero_grad(set_to_none=True)
        loss["total"].backward()
        lr_now = opt.param_groups[0]["lr"]
        opt.step()
        sched.step()
        for k, v in loss.items():
            ema[k] = v.item() if k not in ema else 0.98 * ema[k] + 0.02 * v.item()
        step += 1
        bar.update(1)
        if step % 50 == 0 or step == 1:
            elapsed = time.perf_counter() - t_train
            bar.set_postfix_str(f"{size}px lr {lr_now:.1e} loss {ema['total']:.4f}", refresh=False)
            history.append({"step": step, "size": size, "time_s": round(elapsed, 1),
                            **{k: round(v, 5) for k, v in ema.items()}})
    bar.close()
    return _Run(step, ema, history, time.perf_counter() - t_train, t_data)


def _record(extractor: FeatureExtractor, run: _Run, init_record: dict | None, metrics: dict, val: list,
            *, seed: int, batch_size: int, lr: float, minutes: float, t_start: float) -> dict:
    """How the extractor was made: the task, the recipe, the steps, the losses and validation, the times."""
    step, small, full = run.steps, SMALL_SIZE, INPUT_SIZE[0]
    n_small = min(step, math.ceil(SMALL_FRACTION * step))
    return {
        "task": TASK_NAME,
        "task_description": TASK_DESCRIPTION,
        "elements": list(ELEMENTS),
        "loss_weights": LOSS_WEIGHTS,
        "spec": extractor.spec.to_dict(),
        "parameters": sum(p.numel() for p in extractor.parameters()),
        "seed": seed,
        "steps": step,
        "steps_at_size": {str(small): n_small, str(full): step - n_small},
        "batch_size": batch_size,
        "images_seen": step * batch_size,
        "images_seen_total": step * batch_size + (init_record["images_seen_total"] if init_record else 0),
        "init": init_record,
        "optimizer": f"AdamW lr {lr} (linear warm-up {WARMUP} steps, cosine to {LR_FLOOR:.0%}), weight decay 1e-4",
        "batchnorm": "statistics re-estimated after training on 8 batches of 16 scenes at 224x224",
        "minutes_budget": minutes,
        "train_time_s": round(run.train_s, 1),
        "data_time_s": round(run.data_s, 1),
        "total_time_s": round(time.perf_counter() - t_start, 1),
        "threads": torch.get_num_threads(),
        "final_train_losses_ema": {k: round(v, 5) for k, v in run.ema.items()},
        "validation": {k: round(v, 5) for k, v in metrics.items()},
        "validation_images": sum(len(b["image"]) for b in val),
        "history": run.history,
        "command": " ".join(["python", "-m", "bedtask.learning.pretrain", *sys.argv[1:]]),
        "torch": str(torch.__version__),
        "python": platform.python_version(),
    }


def _save(extractor: FeatureExtractor, out: Path, record: dict) -> dict:
    """Write the extractor (its record without the history) to ``out`` and the whole record beside it; the
    record, with the file's name, size and sha256."""
    path = save_extractor(extractor, out, **{k: v for k, v in record.items() if k != "history"})
    record["file"] = out.name
    record["file_bytes"] = path.stat().st_size
    record["file_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    log.info(f"saved {path} ({record['file_bytes'] / 1e6:.2f} MB) and {out.with_suffix('.json')}")
    return record


def _initial_extractor(path: str | Path, spec: ExtractorSpec | None) -> tuple[FeatureExtractor, dict]:
    """The extractor of the bedtask extractor file ``path`` and the record of how it was made (for ``init``)."""
    path = Path(path)
    extractor = load_extractor(path)
    rec = extractor.record
    if rec is None:
        raise ConfigError(f"{path}: a pre-training can only continue from a bedtask extractor file, "
                          f"not a torchvision state_dict")
    if spec is not None and spec.to_dict() != extractor.spec.to_dict():
        raise ConfigError(f"{path}: its extractor is {extractor.spec.to_dict()}, not the requested {spec.to_dict()}")
    seen = rec.get("images_seen", 0)
    return extractor, {"file": str(path), "file_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                       "command": rec.get("command", ""), "steps": rec.get("steps", 0), "images_seen": seen,
                       "images_seen_total": rec.get("images_seen_total", seen), "validation": rec.get("validation")}


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m bedtask.learning.pretrain --out PATH [--minutes M] [--seed S]``."""
    from .log import log_to_terminal
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="extractor file to write (JSON record beside it)")
    ap.add_argument("--minutes", type=float, default=10.0, help="time budget (default 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None, help="fixed number of steps (otherwise fitted to --minutes)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--init", type=Path, default=None,
                    help="continue from this bedtask extractor file (a warm restart: new scenes, fresh heads)")
    ap.add_argument("--preview", type=Path, default=None, help="only write a PNG of sample scenes and targets")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    if args.preview is not None:
        save_preview(args.preview, args.seed)
        print(f"wrote {args.preview}")
        return 0
    log_to_terminal()
    try:
        pretrain(args.out, args.minutes, args.seed, args.steps, args.batch, args.lr, init=args.init)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
