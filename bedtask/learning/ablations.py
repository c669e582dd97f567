"""The evaluation's ablations (``bedtask evaluate``): the grasp network's head retrained on fractions of the
training rollouts (the paper's Fig. 7, :func:`ablate_size`), and the frozen pre-trained extractor against
training everything (Section 3.2, :func:`ablate_frozen`)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from .banks import ImageBank
from .dataset import Dataset
from .evalplots import error_plot
from .fit import evaluate_head, evaluate_images, make_net, train_head

log = logging.getLogger(__name__)

#: The fractions of the training rollouts the data-size ablation retrains on.
SIZE_FRACTIONS = ((1, 9), (2, 9), (4, 9), (6, 9), (9, 9))


def ablate_size(train: Dataset, bank, tbank, val_rows, extractor, tcfg, best, steps: int, out: Path) -> list[dict]:
    """The head retrained on each of :data:`SIZE_FRACTIONS` of ``train``'s rollouts (drawn in a fixed order from
    ``tcfg.seed``) for ``steps`` steps with the cross-validated setting ``best``, scored on the held-out rows
    ``val_rows`` of ``tbank``; writes ``ablation_size.csv`` and ``.png`` to ``out``."""
    rollouts = train.rollouts()
    perm = [rollouts[i] for i in np.random.default_rng([tcfg.seed, 9]).permutation(len(rollouts))]
    sample_rollout = np.array([s.rollout for s in train])
    res = []
    for num, den in SIZE_FRACTIONS:
        keep = set(perm[: max(1, round(len(perm) * num / den))])
        mask = np.isin(sample_rollout, list(keep))
        rows = bank.rows(mask, labelled=True)
        net = make_net("grasp", extractor, tcfg.head_for("grasp", single=True))
        t0 = time.perf_counter()
        train_head(net, bank, rows, "grasp", best["lr"], best["reg"], steps, tcfg.batch, tcfg.seed)
        m = evaluate_head(net, tbank, val_rows, "grasp")
        r = {"fraction": f"{num}/{den}", "rollouts": len(keep), "frames": int(mask.sum()),
             "images": int(len(rows)), "steps": steps, "error_px_mean": m["error_px_mean"],
             "error_px_std": m["error_px_std"], "wall_s": time.perf_counter() - t0}
        res.append(r)
        log.info(f"data-size ablation {num}/{den}: {r['frames']} frames -> {r['error_px_mean']:.1f} ± "
                     f"{r['error_px_std']:.1f} px")
    lines = ["fraction,rollouts,frames,images,steps,error_px_mean,error_px_std"]
    lines += [f"{r['fraction']},{r['rollouts']},{r['frames']},{r['images']},{r['steps']},{r['error_px_mean']:.2f},"
              f"{r['error_px_std']:.2f}" for r in res]
    (out / "ablation_size.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with error_plot(out / "ablation_size.png", "training frames (before 10x augmentation)",
                     "grasp network: error vs training-set size") as ax:
        ax.errorbar([r["frames"] for r in res], [r["error_px_mean"] for r in res],
                    yerr=[r["error_px_std"] / np.sqrt(max(len(val_rows), 1)) for r in res], marker="o", capsize=3)
    return res


def ablate_frozen(train, test, bank, tbank, val_rows, extractor, prep, tcfg, best, steps: int, batch: int,
                  out: Path) -> dict:
    """Frozen extractor vs training everything: same frames, setting, ``steps`` and ``batch`` size; writes
    ``ablation_frozen.png`` to ``out``."""
    from .extractor import load_extractor

    # frozen: the head on cached features
    net_f = make_net("grasp", extractor, tcfg.head_for("grasp", single=True))
    t0 = time.perf_counter()
    rows = bank.rows(labelled=True)
    curve_f = train_head(net_f, bank, rows, "grasp", best["lr"], best["reg"], steps, batch, tcfg.seed,
                         val_fn=lambda n: evaluate_head(n, tbank, val_rows, "grasp")["error_px_mean"],
                         curve_every=max(1, steps // 8))
    wall_f = time.perf_counter() - t0
    m_f = evaluate_head(net_f, tbank, val_rows, "grasp")
    # everything trained: the same rows, drawn in the same order, as images through the whole network
    log.info("frozen-vs-full ablation: building the augmented training images ...")
    images = ImageBank.build(train, prep, tcfg.augment, tcfg.seed)  # the very images of the bank, row for row
    net_u = make_net("grasp", load_extractor(tcfg.extractor), tcfg.head_for("grasp", single=True), freeze=False)
    test_images = ImageBank.build(test, prep, False, tcfg.seed)
    test_rows = test_images.rows(labelled=True)
    t0 = time.perf_counter()
    curve_u = train_head(net_u, bank, rows, "grasp", best["lr"], best["reg"], steps, batch, tcfg.seed,
                         val_fn=lambda n: evaluate_images(n, test_images, test_rows)["error_px_mean"],
                         curve_every=max(1, steps // 8), label="trained-everything ",
                         forward=images.through_network)
    wall_u = time.perf_counter() - t0
    res = {"steps": steps, "batch": batch, "lr": best["lr"], "reg": best["reg"], "images": int(len(rows)),
           "frozen": {"error_px_mean": m_f["error_px_mean"], "error_px_std": m_f["error_px_std"], "wall_s": wall_f,
                      "curve": curve_f},
           "full": {"error_px_mean": curve_u[-1]["val"], "wall_s": wall_u, "curve": curve_u}}
    log.info(f"frozen extractor: {m_f['error_px_mean']:.1f} px; everything trained: {curve_u[-1]['val']:.1f} px "
                 f"({steps} steps of batch {batch} each)")
    with error_plot(out / "ablation_frozen.png", f"Adam step (batch {batch})",
                     "frozen pre-trained extractor vs training everything") as ax:
        ax.plot([p["step"] for p in curve_f], [p["val"] for p in curve_f], marker="o", label="extractor frozen")
        ax.plot([p["step"] for p in curve_u], [p["val"] for p in curve_u], marker="s", label="everything trained")
        ax.legend()
    return res
