"""Fine-tuning the grasp network whole, extractor included (:func:`finetune`), after ``bedtask train`` or on a
checkpoint of it (``bedtask finetune``: :func:`finetune_checkpoint`, the shipped network too, on new datasets),
and the choice of its learning rate on a validation split of the training rollouts (``bedtask finetune
--select-lr``: :func:`select_finetune_lr`)."""

from __future__ import annotations

import copy
import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .banks import ImageBank, compute_features, image_size_of
from .config import TrainConfig
from .crossval import split_rollouts
from .dataset import Dataset, data_text, open_datasets, sampling_weights
from .fit import LOSS_NAMES, evaluate_head, evaluate_images, make_net, train_head, train_with_curve
from .outputs import plot_curve
from .preprocess import Preprocessing

log = logging.getLogger(__name__)


def finetune(net, bank: ImageBank, test_bank: ImageBank | None, cfg: TrainConfig, reg: float,
             val_name: str = "held-out", weights: np.ndarray | None = None) -> list[dict]:
    """Fine-tune the trained grasp network ``net`` whole: its extractor (BatchNorm statistics kept, see
    :meth:`~bedtask.learning.nets.PickNet.unfreeze`) and its head, on the augmented training images of
    ``bank``, for ``cfg.finetune_steps`` Adam steps from ``cfg.finetune_lr`` along a cosine, with L2 ``reg``.
    The extractor is first copied, so an extractor shared with another network
    is not changed.  Returns the learning curve (the error on ``test_bank`` run through the whole network,
    only watched; ``val_name`` names it in the log: the held-out rollouts, or a validation split).  ``weights``:
    the probability of drawing each labelled row (several datasets' weights).  The network is left frozen again."""
    net.extractor = copy.deepcopy(net.extractor)
    net.unfreeze(fixed_bn=True)
    val_fn = None
    if test_bank is not None and len(test_bank.rows(labelled=True)):
        test_rows = test_bank.rows(labelled=True)

        def val_fn(n):
            return evaluate_images(n, test_bank, test_rows)["error_px_mean"]

    steps = cfg.finetune_steps
    curve = train_head(net, bank, bank.rows(labelled=True), "grasp", cfg.finetune_lr, reg, steps, cfg.batch,
                       cfg.seed + 1, val_fn=val_fn, curve_every=max(1, steps // 10),
                       label="fine-tune ", forward=bank.through_network, cosine=True, val_name=val_name,
                       weights=weights)
    net.freeze().eval()
    return curve


def finetune_stage(net, train_ds: Dataset, test_ds: Dataset, prep: Preprocessing, cfg: TrainConfig, reg: float,
                    held_before: dict | None) -> dict:
    """:func:`finetune` on the augmented training images; the record of it, with the held-out figure after
    (``held_out``, the whole network on the held-out images) and before (``held_before``: the head on cached
    features; ``None``: the whole network on the held-out images, measured here)."""
    log.info(f"fine-tuning the whole grasp network for {cfg.finetune_steps} steps from lr {cfg.finetune_lr:g} ...")
    t0 = time.perf_counter()
    lab = train_ds.filter(labelled=True)
    bank = ImageBank.build(lab, prep, cfg.augment, cfg.seed)
    test_bank = ImageBank.build(test_ds.filter(labelled=True), prep, False, cfg.seed) if len(test_ds) else None
    rows = bank.rows(labelled=True)  # the bank's rows are 10 (or 1) per frame, in order
    weights = sampling_weights(lab, np.repeat(np.arange(len(lab)), len(bank.images) // max(len(lab), 1)), rows)
    if held_before is None:
        held_before = {}
        if test_bank is not None:
            held_before = evaluate_images(net, test_bank, test_bank.rows(labelled=True))
            held_before.pop("errors")
    curve = finetune(net, bank, test_bank, cfg, reg, weights=weights)
    held = {}
    if test_bank is not None:
        held = evaluate_images(net, test_bank, test_bank.rows(labelled=True))
        held.pop("errors")
    rec = {"steps": cfg.finetune_steps, "lr": cfg.finetune_lr, "reg": reg, "schedule": "cosine",
           "images": int(len(bank.rows(labelled=True))), "s": time.perf_counter() - t0,
           "held_out_before": held_before, "held_out": held, "curve": curve}
    log.info(f"fine-tuned: held-out {held_before.get('error_px_mean', float('nan')):.1f} -> "
             f"{held.get('error_px_mean', float('nan')):.1f} px ({rec['s']:.0f} s)")
    return rec


def finetune_checkpoint(model: str | Path, data, out: str | Path, steps: int = 2000, lr: float = 1e-3,
                        threads: int = 2, command: str = "",
                        selection: dict | None = None, holdout: float | None = None) -> dict:
    """``bedtask finetune``: go on training the grasp checkpoint ``model`` whole (extractor included), from its
    weights, as ``bedtask train --finetune`` does, on ``data`` -- a folder, or several with weights (``DIR:WEIGHT``,
    :func:`~bedtask.learning.dataset.open_datasets`) -- and write ``out/grasp.pt`` and the fine-tuning curve;
    the ``success.pt`` beside ``model`` is copied to ``out`` when ``out`` has none, so that ``out`` is a models
    folder for ``bedtask evaluate``.  ``model`` may be fine-tuned already (the shipped network is).

    The split (:func:`_finetune_split`): the rollouts of ``data`` that the checkpoint trained on are trained on
    again, never held out; those it held out stay held out; of the others, the frames it never saw, a fraction
    ``holdout`` (default: the checkpoint's) of each dataset's robot's rollouts is held out.  On the dataset the
    checkpoint was trained on this is its own split.  ``selection``: the record of :func:`select_finetune_lr`
    that chose ``lr``, kept in the checkpoint's fine-tuning record.  Returns the fine-tuning record, with the
    split (``held_out_rollouts``, ``held_out_frames``, ``trained_before``)."""
    from .model import save_model

    src, cfg, ds, split = _finetune_source(model, data, steps, threads, lr, holdout=holdout)
    rec = src.record
    net, prep = src.net, src.prep
    held_before = rec.get("metrics", {}).get("held_out", {}) if split["own"] else None
    tuned = finetune_stage(net, ds.filter(rollouts=split["train"]), ds.filter(rollouts=split["test"]), prep, cfg,
                            float(rec.get("metrics", {}).get("best", {}).get("reg", 0.0)), held_before)
    if src.record.get("config", {}).get("finetune_steps"):
        tuned["steps_before"] = int(src.record["config"]["finetune_steps"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if selection is not None:
        tuned["selection"] = {k: selection[k] for k in ("steps", "val", "validation_rollouts", "head_validation",
                                                        "table", "best_lr")}
    metrics = dict(rec.get("metrics", {}), held_out=tuned.pop("held_out"), finetune=tuned)
    keep = {k: v for k, v in rec.items() if k not in ("format", "kind", "extractor", "head", "input_size",
                                                       "image_size", "preprocessing", "mirror", "config",
                                                       "metrics", "command", "data", "split", "finetuned_from")}
    path = save_model(net, out / "grasp.pt", prep, image_size=image_size_of(ds), **keep, config=cfg.to_dict(),
                      split={"train": split["train"], "test": split["test"]}, metrics=metrics,
                      data=data_text(data), command=command, finetuned_from=str(model))
    plot_curve(out / "learning_curve_grasp_finetune.png", tuned["curve"], "grasp", LOSS_NAMES["grasp", net.head_type],
                "fine-tuning everything (extractor included)")
    _copy_success(model, out)
    summary = {"command": command, "from": str(model), "checkpoint": str(path), "held_out": metrics["held_out"],
               "held_out_rollouts": split["test"], "held_out_frames": len(ds.filter(rollouts=split["test"])),
               "trained_before": split["trained_before"], "own_split": split["own"],
               **{k: v for k, v in tuned.items() if k != "curve"}}
    (out / "finetune.json").write_text(json.dumps(summary, indent=2, default=float) + "\n", encoding="utf-8")
    return summary


def select_finetune_lr(model: str | Path, data: str | Path, out: str | Path, lrs=(1e-4, 3e-4, 1e-3),
                       steps: int = 2000, val: float = 0.1, threads: int = 2,
                       command: str = "") -> dict:
    """``bedtask finetune --select-lr``: choose the fine-tuning learning rate of the grasp checkpoint ``model``
    without looking at its held-out rollouts.

    A fraction ``val`` of each robot's *training* rollouts (of the checkpoint's own split) becomes a
    validation set.  The head is trained again, as :func:`~bedtask.learning.train.train`'s final fit did
    (the checkpoint's configuration, its cross-validated lr and reg, the pre-trained extractor), on the rest
    (``fit``), so
    that no validation frame has been trained on; then each ``lr`` fine-tunes a copy of it for ``steps``
    steps on the fit rollouts' augmented images, and is scored on the validation frames.  The lowest mean
    error wins.  Writes ``out/finetune_selection.json``, ``.csv``, every candidate as
    ``out/lr-<lr>/grasp.pt`` (a models folder for ``bedtask evaluate``, whose held-out rollouts are the
    checkpoint's, untouched) and the refitted head before any fine-tuning as ``out/fit-head.pt``.
    Returns the selection record
    (``best_lr``, ``table``)."""
    lrs = tuple(float(x) for x in lrs)
    if not lrs or any(not x > 0 for x in lrs):
        raise ConfigError(f"the learning rates to choose from must be positive, got {lrs}")
    if not 0.0 < val < 0.9:
        raise ConfigError(f"the validation fraction must be in (0, 0.9), got {val}")
    src, cfg, ds, split = _finetune_source(model, data, steps, threads, fresh=True)
    train_ds = ds.filter(rollouts=split["train"])
    fit_r, val_r = split_rollouts(train_ds, val, cfg.seed + 1)
    log.info(f"selection: {len(fit_r)} training rollouts to fit, {len(val_r)} to validate on; "
             f"the {len(split['test'])} held-out rollouts are not touched")
    best = src.record.get("metrics", {}).get("best", {})
    best = {"lr": float(best.get("lr", cfg.lrs[0])), "reg": float(best.get("reg", 0.0))}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sel = _Selection(model, data, out, src, cfg, fit_r, val_r, split["test"], best, command)
    t0 = time.perf_counter()
    net, head_val = _refit_head(sel, train_ds)
    t_head = time.perf_counter() - t0
    log.info(f"selection: head on the fit rollouts, validation {head_val['error_px_mean']:.1f} px "
             f"({t_head:.0f} s)")
    fit_bank = ImageBank.build(train_ds.filter(rollouts=fit_r, labelled=True), src.prep, cfg.augment, cfg.seed)
    val_bank = ImageBank.build(train_ds.filter(rollouts=val_r, labelled=True), src.prep, False, cfg.seed)
    table = [_try_lr(sel, net, lr, steps, fit_bank, val_bank, head_val) for lr in lrs]
    winner = min(table, key=lambda r: r["error_px_mean"])
    summary = {"command": command, "from": str(model), "data": data_text(data), "steps": int(steps), "val": val,
               "fit_rollouts": fit_r, "validation_rollouts": val_r, "head_s": t_head, "head_validation": head_val,
               "table": table, "best_lr": winner["lr"], "best_checkpoint": winner["checkpoint"]}
    _write_selection(out, summary)
    log.info(f"selection: lr {winner['lr']:g} wins ({winner['error_px_mean']:.1f} px on validation)")
    return summary


@dataclass
class _Selection:
    """What a learning-rate selection works from: the checkpoint ``model`` (its path as given, and ``src``,
    loaded), the data (as given), the output folder, the configuration, the rollouts to fit on, to validate
    on and held out (the checkpoint's, never touched), the checkpoint's cross-validated setting, the command."""

    model: Any
    data: Any
    out: Path
    src: Any
    cfg: TrainConfig
    fit: list[str]
    val: list[str]
    test: list[str]
    best: dict
    command: str


def _refit_head(sel: _Selection, train_ds: Dataset) -> tuple[Any, dict]:
    """The head trained again on the fit rollouts, as the checkpoint's final fit was, and its validation
    figures; written as ``out/fit-head.pt``."""
    from .model import save_model

    cfg, extractor, prep = sel.cfg, sel.src.net.extractor, sel.src.prep
    bank = compute_features(train_ds, extractor, prep, cfg.augment, cfg.seed,
                            cache_dir=Path(sel.model).parent / "cache")
    fit_mask = np.isin(np.array([s.rollout for s in train_ds]), sel.fit)
    net = make_net("grasp", extractor, cfg.head_for("grasp"))
    log.info("selection: training the head on the fit rollouts, as the checkpoint's final fit ...")
    train_with_curve(net, bank, bank.rows(fit_mask, labelled=True), "grasp", sel.best, cfg, None, None)
    head_val = evaluate_head(net, bank, bank.rows(~fit_mask, labelled=True, original_only=True), "grasp")
    head_val.pop("errors")
    del bank
    save_model(net, sel.out / "fit-head.pt", prep, image_size=sel.src.image_size,
               config=replace(cfg, finetune_steps=0).to_dict(),
               split={"train": sel.fit, "test": sel.test},
               validation=sel.val, data=data_text(sel.data), metrics={"best": sel.best, "validation": head_val},
               command=sel.command, fit_head_of=str(sel.model))
    return net, head_val


def _try_lr(sel: _Selection, net, lr: float, steps: int, fit_bank: ImageBank, val_bank: ImageBank,
            head_val: dict) -> dict:
    """Fine-tune a copy of the refitted ``net`` from ``lr`` and score it on the validation frames; written as
    ``out/lr-<lr>/`` (a models folder); its row of the selection table."""
    from .model import save_model

    t1 = time.perf_counter()
    cand = copy.deepcopy(net)
    c_cfg = replace(sel.cfg, finetune_lr=lr)
    reg = sel.best["reg"]
    log.info(f"selection: fine-tuning from lr {lr:g} for {steps} steps ...")
    curve = finetune(cand, fit_bank, val_bank, c_cfg, reg, val_name="validation")
    m = evaluate_images(cand, val_bank, val_bank.rows(labelled=True))
    errors = m.pop("errors")
    folder = sel.out / f"lr-{lr:g}"
    row = {"lr": lr, "steps": int(steps), **m, "error_px_median": float(np.median(errors)),
           "within_20px": float(np.mean(errors <= 20)), "s": time.perf_counter() - t1,
           "checkpoint": str(folder / "grasp.pt")}
    folder.mkdir(exist_ok=True)
    save_model(cand, folder / "grasp.pt", sel.src.prep, image_size=sel.src.image_size, config=c_cfg.to_dict(),
               split={"train": sel.fit, "test": sel.test}, validation=sel.val, data=data_text(sel.data),
               metrics={"best": sel.best, "validation": row,
                        "finetune": {"steps": int(steps), "lr": lr, "reg": reg, "schedule": "cosine",
                                     "curve": curve, "validation_before": head_val}},
               command=sel.command, finetuned_from=str(sel.model))
    plot_curve(folder / "learning_curve_grasp_finetune.png", curve, "grasp", LOSS_NAMES["grasp", cand.head_type],
               f"fine-tuning from lr {lr:g}", val_name="validation")
    _copy_success(sel.model, folder)
    log.info(f"selection: lr {lr:g}: validation {m['error_px_mean']:.1f} ± {m['error_px_std']:.1f} px, "
             f"median {row['error_px_median']:.1f} ({row['s']:.0f} s) -> {row['checkpoint']}")
    return row


def _write_selection(out: Path, summary: dict) -> None:
    """``out/finetune_selection.json`` (the whole record) and ``.csv`` (its table)."""
    (out / "finetune_selection.json").write_text(json.dumps(summary, indent=2, default=float) + "\n",
                                                 encoding="utf-8")
    lines = ["lr,steps,val_mean_px,val_std_px,val_median_px,within_20px,s"]
    lines += [f"{r['lr']:g},{r['steps']},{r['error_px_mean']:.2f},{r['error_px_std']:.2f},{r['error_px_median']:.2f},"
              f"{r['within_20px']:.3f},{r['s']:.0f}" for r in summary["table"]]
    (out / "finetune_selection.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


def _finetune_source(model, data, steps: int, threads: int, lr: float | None = None, holdout: float | None = None,
                     fresh: bool = False):
    """``(checkpoint, config, dataset, split)`` for fine-tuning the grasp checkpoint ``model`` on ``data``:
    the checkpoint's configuration with ``steps`` fine-tuning steps (and ``lr``, ``holdout`` if given), checked,
    and the split of :func:`_finetune_split`.  ``fresh`` (the lr selection, which refits the head on the
    pre-trained extractor): a checkpoint already fine-tuned is refused."""
    import torch

    from .model import load_model

    src = load_model(model, kind="grasp")
    cfg = TrainConfig.from_dict(src.record.get("config", {}))
    if fresh and cfg.finetune_steps:
        raise ConfigError(f"{model} is already fine-tuned ({cfg.finetune_steps} steps): --select-lr refits its head "
                          "on the pre-trained extractor, so choose the lr on the checkpoint it was fine-tuned from, "
                          "or go on fine-tuning this one with --lr")
    cfg.finetune_steps, cfg.threads = int(steps), int(threads)
    if lr is not None:
        cfg.finetune_lr = float(lr)
    if holdout is not None:
        cfg.holdout = float(holdout)
    cfg.validate()
    if not cfg.finetune_steps:
        raise ConfigError("fine-tuning needs at least one step")
    torch.set_num_threads(cfg.threads)
    ds = open_datasets(data).filter(robots=cfg.robots)
    if not len(ds):
        raise ConfigError(f"{data}: no frames of the robots {model} takes ({', '.join(cfg.robots)})")
    split = _finetune_split(ds, src.record, cfg)
    test = ds.filter(rollouts=split["test"])
    log.info(f"split: {len(split['train'])} rollouts to fine-tune on ({split['trained_before']} of them {model} "
             f"trained on before), {len(split['test'])} held out ({len(test)} frames it never trained on): "
             + ", ".join(split["test"][:8]) + (" ..." if len(split["test"]) > 8 else ""))
    return src, cfg, ds, split


def _finetune_split(ds: Dataset, rec: dict, cfg: TrainConfig) -> dict:
    """The split of a fine-tuning of the checkpoint whose record is ``rec`` on ``ds``: ``train`` -- the rollouts
    of ``ds`` the checkpoint trained (or validated) on, which are never held out, then the training part of the
    others; ``test`` -- the rollouts it held out, then ``cfg.holdout`` of each dataset's robot's other rollouts
    (:func:`~bedtask.learning.crossval.split_rollouts`): frames the checkpoint never saw.  A rollout is the
    checkpoint's if its id, or its id in its own dataset (without ``NAME/``), is in the checkpoint's split,
    so a collection whose rollout ids are the checkpoint's is taken as trained on.  ``own``: ``ds`` holds
    nothing else (the checkpoint's own split, whose held-out figure its record has); ``trained_before``: how
    many training rollouts the checkpoint trained on."""
    old = rec.get("split") or {}
    by_key: dict[str, list[str]] = {}
    for r in ds.rollouts():
        by_key.setdefault(r, []).append(r)
        if ds.sources:
            by_key.setdefault(r.split("/", 1)[1], []).append(r)

    def present(ids):
        return list(dict.fromkeys(x for r in ids for x in by_key.get(r, [])))

    seen = present(list(old.get("train", [])) + list(rec.get("validation") or []))
    kept_test = [r for r in present(old.get("test", [])) if r not in seen]
    new = [r for r in ds.rollouts() if r not in seen and r not in kept_test]
    new_train, new_test = split_rollouts(ds.filter(rollouts=new), cfg.holdout, cfg.seed) if new else ([], [])
    train, test = seen + new_train, kept_test + new_test
    if not ds.filter(rollouts=train, labelled=True).samples:
        raise ConfigError("no labelled frame to fine-tune on: every rollout is held out (add rollouts, or lower "
                          "--holdout)")
    own = not new and len(seen) == len(old.get("train", [])) and len(kept_test) == len(old.get("test", []))
    return {"train": train, "test": test, "own": own, "trained_before": len(seen)}


def _copy_success(model, out: Path) -> None:
    """Copy the ``success.pt`` beside ``model`` to ``out`` (when it has none), so that ``out`` is a models
    folder for ``bedtask evaluate``."""
    success = Path(model).parent / "success.pt"
    if success.is_file() and not (out / "success.pt").exists():
        import shutil

        shutil.copy2(success, out / "success.pt")
        log.info(f"copied {success} beside it (the success network is not fine-tuned)")
