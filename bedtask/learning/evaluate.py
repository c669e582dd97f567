"""``bedtask evaluate``: the paper's Section 5 on held-out rollouts.

Given the checkpoints ``bedtask train`` wrote and the dataset, this reports:

* the grasp network's **L2 pixel error** at 640 × 480 (mean ± std, per robot
  and overall) on the held-out rollouts — against the RGB labels (as the
  paper measures) and against the simulator's true corner — with a per-image
  CSV;
* the **scatter plot** of the training labels and the **heat map** of the
  held-out errors over a representative image (the paper's Fig. 6);
* the **Harris corner detector** on the same images (failure rate, and error
  when it finds a corner: Section 5.2);
* the **success network's** accuracy and false-"covered" rate;
* the **data-size ablation** (Fig. 7): the head retrained on 1/9, 2/9, 4/9,
  6/9 and all of the training rollouts, with the cross-validated setting;
* the **frozen vs trained-everything ablation** (Section 3.2): the same data
  (augmented training frames), the same optimiser setting, the same number of
  steps and batch size, once with the extractor frozen and once with it
  trained too.

Everything goes to ``OUT/``: ``evaluation.json``, ``per_image.csv``,
``scatter.png``, ``heatmap.png``, ``harris_examples.png``,
``ablation_size.png``/``.csv``, ``ablation_frozen.png``, ``report.md``.

A grasp network trained on RGB images (its checkpoint's preprocessing records ``"input": "rgb"``) is fed
the frames' RGB images, and everything else is the same (Harris and the success network keep the depth
images; the ablations retrain on the RGB images).

``EvalConfig(frames="unseen")`` (``bedtask evaluate --frames unseen``) scores every rollout of a dataset
collected apart instead (a test set from new seeds), without the ablations.
"""

from __future__ import annotations

import contextlib
import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..imageio import colorize_depth
from .banks import ImageBank, compute_features
from .config import TrainConfig
from .dataset import Dataset, open_datasets
from .fit import evaluate_head, evaluate_images, make_net, train_head

log = logging.getLogger(__name__)

SIZE_FRACTIONS = ((1, 9), (2, 9), (4, 9), (6, 9), (9, 9))

#: The rollouts :func:`evaluate` can score (``EvalConfig.frames``).
FRAMES = ("held-out", "unseen")


@dataclass
class EvalConfig:
    """What :func:`evaluate` runs besides the held-out error."""

    ablate_size: bool = True
    ablate_frozen: bool = True
    frozen_steps: int = 400
    frozen_batch: int = 16
    size_steps: int | None = None  # None: the checkpoint's own training steps
    threads: int = 2
    #: which rollouts to score: ``"held-out"`` (the checkpoint's split) or ``"unseen"``: every rollout of the
    #: dataset, one collected apart from the checkpoint's (a fresh test set
    #: from new seeds), none of whose rollouts either network trained or was validated on (no ablations then)
    frames: str = "held-out"


def _stats(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"n": 0, "mean": None, "std": None, "median": None}
    return {"n": int(x.size), "mean": float(x.mean()), "std": float(x.std()), "median": float(np.median(x))}


def evaluate(data, model_dir: str | Path, out: str | Path, cfg: EvalConfig | None = None,
             command: str = "") -> dict:
    """Evaluate the checkpoints in ``model_dir`` (``grasp.pt``, ``success.pt``) on ``data``; write to ``out``.

    ``data``: a folder, or the several the networks trained on (:func:`~bedtask.learning.dataset.open_datasets`;
    weights are ignored): then each dataset's frames are also reported apart (``per_dataset``).  The success
    network is scored only on frames with the simulator's coverage (not on recorded ones)."""
    import torch

    from ..pickpoints.harris import HarrisStrategy
    from .dataset import data_text, truth_mask
    from .model import load_model

    cfg = cfg or EvalConfig()
    if cfg.frames not in FRAMES:
        raise ConfigError(f"frames must be one of {', '.join(FRAMES)}, got {cfg.frames!r}")
    model_dir, out = Path(model_dir), Path(out)
    grasp = load_model(model_dir / "grasp.pt", kind="grasp")
    split = grasp.record.get("split") or {}
    ds = open_datasets(data)
    data = data_text(data)
    if cfg.frames == "unseen":
        scored = ds.rollouts()  # every rollout of the dataset, checked against both networks below
    else:
        scored = list(split.get("test") or [])
        if not scored:
            raise ConfigError(f"{model_dir / 'grasp.pt'} records no held-out rollouts to evaluate on")
    what = cfg.frames
    if what != "held-out" and (cfg.ablate_size or cfg.ablate_frozen):
        log.info(f"{what} frames: no ablations (they retrain on the checkpoint's own dataset)")
        cfg = replace(cfg, ablate_size=False, ablate_frozen=False)
    torch.set_num_threads(cfg.threads)
    success = None
    if (model_dir / "success.pt").is_file():
        success = load_model(model_dir / "success.pt", kind="success")
    if what == "unseen":
        _refuse_seen(scored, [(model_dir / "grasp.pt", grasp.record)]
                     + ([(model_dir / "success.pt", success.record)] if success is not None else []), data)
    out.mkdir(parents=True, exist_ok=True)
    test = ds.filter(rollouts=scored)
    train = ds.filter(rollouts=split["train"])
    if len(test) == 0:
        raise ConfigError(f"{data}: none of the checkpoint's {what} rollouts are in this dataset")
    report: dict = {"command": command, "data": str(data), "models": str(model_dir), "frames": what,
                    "test_rollouts": len(scored), "test_frames": len(test),
                    "grasp_head": {"type": grasp.net.head_type, **grasp.net.head_kwargs},
                    "grasp_finetune_steps": int(grasp.record.get("config", {}).get("finetune_steps", 0))}
    rgb = grasp.input == "rgb"
    if rgb:  # recorded only for RGB, so that a depth network's report is what it was
        report["grasp_input"] = grasp.input

    # -- grasp network and Harris on the held-out frames ----------------------------------------------
    harris = HarrisStrategy()
    rows, t_net = [], []
    depths = {s.id: s.depth() for s in test}  # each held-out image is read once
    labelled = [s for s in test if s.label is not None]
    images = {s.id: s.rgb() for s in labelled} if rgb else depths  # what the grasp network takes
    for s in labelled:
        obs = s.observation(rgb=False, depth=depths[s.id])
        t0 = time.perf_counter()
        (pu, pv), = grasp.predict_points([images[s.id]])
        t_net.append(time.perf_counter() - t0)
        lu, lv = s.label
        tr = s.truth
        h = harris.select(obs, s.side)
        row = {"sample": s.id, "robot": s.robot, "rollout": s.rollout, "pull": s.pull, "side": s.side.value,
               "label_u": lu, "label_v": lv, "pred_u": float(pu), "pred_v": float(pv),
               "error_px": float(np.hypot(pu - lu, pv - lv)),
               "true_u": tr[0] if tr else None, "true_v": tr[1] if tr else None,
               "error_vs_truth_px": float(np.hypot(pu - tr[0], pv - tr[1])) if tr else None,
               "harris_status": h.status, "harris_u": h.point.u if h.ok else None,
               "harris_v": h.point.v if h.ok else None,
               "harris_error_px": float(np.hypot(h.point.u - lu, h.point.v - lv)) if h.ok else None}
        rows.append(row)
    _write_csv(out / "per_image.csv", rows)
    per_robot = {}
    for robot in sorted({r["robot"] for r in rows}) + ["all"]:
        rr = [r for r in rows if robot == "all" or r["robot"] == robot]
        hf = [r for r in rr if r["harris_status"] == "found"]
        per_robot[robot] = {
            "grasp_error_px": _stats([r["error_px"] for r in rr]),
            "grasp_error_vs_truth_px": _stats([r["error_vs_truth_px"] for r in rr
                                               if r["error_vs_truth_px"] is not None]),
            "harris_no_corner": f"{len(rr) - len(hf)}/{len(rr)}",
            "harris_failure_rate": (len(rr) - len(hf)) / max(len(rr), 1),
            "harris_error_px": _stats([r["harris_error_px"] for r in hf]),
        }
    report["grasp"] = per_robot
    report["grasp_parts"] = _parts(grasp, [images[s.id] for s in labelled], [s.label for s in labelled])
    report["forward_ms_per_image_with_preprocessing"] = _stats(1000 * np.array(t_net[1:] or t_net))
    g = per_robot["all"]["grasp_error_px"]
    log.info(f"grasp network: {g['mean']:.1f} ± {g['std']:.1f} px on {g['n']} {what} frames; Harris: "
                 f"{per_robot['all']['harris_no_corner']} without a corner, "
                 f"{per_robot['all']['harris_error_px']['mean'] or float('nan'):.1f} px otherwise")

    # -- success network ---------------------------------------------------------------------------------
    scored_ok = truth_mask(test)
    if success is not None and not scored_ok.any():
        log.info("success network: not scored (the frames have no coverage truth)")
    if success is not None and scored_ok.any():
        cov = [s for s, ok in zip(test, scored_ok, strict=True) if ok]
        probs = success.predict_covered([depths[s.id] for s in cov])
        truth = np.array([s.covered for s in cov])
        pred = probs >= 0.5
        res = {}
        for robot in sorted({s.robot for s in cov}) + ["all"]:
            m = np.array([robot == "all" or s.robot == robot for s in cov])
            t, p = truth[m], pred[m]
            res[robot] = {"frames": int(m.sum()), "covered_frames": int(t.sum()),
                          "accuracy": float((t == p).mean()),
                          "false_covered_rate": float((p & ~t).sum() / max((~t).sum(), 1)),
                          "missed_covered_rate": float((~p & t).sum() / max(t.sum(), 1))}
        report["success"] = res
        source_of_cov = np.array([s.source for s in cov])
        a = res["all"]
        log.info(f"success network: accuracy {a['accuracy']:.3f}, false 'covered' {a['false_covered_rate']:.3f} "
                 f"on {a['frames']} {what} frames ({a['covered_frames']} covered)")
    if ds.sources:
        report["per_dataset"] = _per_dataset(ds, test, rows, report.get("success") and (source_of_cov, truth, pred))

    # -- plots ------------------------------------------------------------------------------------------------
    rep = _representative(test)
    if what == "unseen":  # the checkpoint's training frames are in another dataset
        _plot_scatter(out / "scatter.png", rep, [s.label for s in labelled], "unseen")
    else:
        _plot_scatter(out / "scatter.png", rep, [s.label for s in train if s.label is not None])
    _plot_heatmap(out / "heatmap.png", rep, rows, what)
    _plot_harris(out / "harris_examples.png", test, rows)
    if grasp.net.head_type == "heatmap" and rows:
        _plot_scores(out / "scores.png", test, rows, grasp)

    # -- ablations ---------------------------------------------------------------------------------------------
    tcfg = TrainConfig.from_dict(grasp.record["config"])
    tcfg.grasp_head = dict(grasp.net.head_kwargs)  # the ablations retrain one member of the network's own head
    best = grasp.record["metrics"]["best"]
    if cfg.ablate_size or cfg.ablate_frozen:
        from .extractor import load_extractor

        extractor = load_extractor(tcfg.extractor)
        # `bedtask train`'s feature cache beside its networks is reused; networks without one (the shipped ones,
        # inside the package) get theirs in the output folder, so nothing is written beside the checkpoints
        cache = model_dir / "cache" if (model_dir / "cache").is_dir() else out / "cache"
        bank = compute_features(train, extractor, grasp.prep, tcfg.augment, tcfg.seed, cache_dir=cache)
        tbank = compute_features(test, extractor, grasp.prep, False, tcfg.seed, cache_dir=cache)
        val_rows = tbank.rows(labelled=True)
        if cfg.ablate_size:
            report["ablation_size"] = _ablate_size(train, bank, tbank, val_rows, extractor, tcfg, best,
                                                   cfg.size_steps or tcfg.steps, out)
        if cfg.ablate_frozen:
            report["ablation_frozen"] = _ablate_frozen(train, test, bank, tbank, val_rows, extractor, grasp.prep,
                                                       tcfg, best, cfg, out)
    (out / "evaluation.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    (out / "report.md").write_text(format_report(report), encoding="utf-8")
    return report


def _per_dataset(ds: Dataset, test: Dataset, rows: list[dict], success) -> dict:
    """Each dataset's frames apart: the grasp network's error, and the success network's rates where the
    dataset has coverage truth (``success``: ``(source per scored frame, truth, prediction)`` or None)."""
    out = {}
    for src in ds.sources:
        rr = [r for r in rows if r["rollout"].split("/", 1)[0] == src.name]
        d = {"data": str(src.root), "frames": sum(s.source == src.name for s in test),
             "grasp_error_px": _stats([r["error_px"] for r in rr]), "truth": src.truth}
        if success and src.truth:
            sources, t_all, p_all = success
            m = sources == src.name
            t, p = t_all[m], p_all[m]
            d["success"] = {"frames": int(m.sum()), "covered_frames": int(t.sum()),
                            "accuracy": float((t == p).mean()) if m.any() else float("nan"),
                            "false_covered_rate": float((p & ~t).sum() / max((~t).sum(), 1)),
                            "missed_covered_rate": float((~p & t).sum() / max(t.sum(), 1))}
        out[src.name] = d
        g = d["grasp_error_px"]
        log.info(f"{src.name}: grasp network {g['mean'] or float('nan'):.1f} px on {g['n']} frames"
                 + (f"; success accuracy {d['success']['accuracy']:.3f}" if "success" in d else ""))
    return out


def _refuse_seen(rollouts: list[str], records: list[tuple[Path, dict]], data) -> None:
    """ConfigError unless none of ``rollouts`` is a training or validation rollout of the checkpoints."""
    for path, rec in records:
        split = rec.get("split") or {}
        seen = set(split.get("train") or []) | set(rec.get("validation") or [])
        both = sorted(seen & set(rollouts))
        if both:
            raise ConfigError(f"{data}: {len(both)} of its {len(rollouts)} rollouts ({', '.join(both[:3])}"
                              f"{', ...' if len(both) > 3 else ''}) are rollouts {path} was trained or validated "
                              f"on, so its frames are not unseen (collect the test set from other seeds, "
                              f"`bedtask collect --seed`; or use --frames held-out)")


def _parts(grasp, depths: list, labels: list, batch: int = 16) -> list[dict]:
    """Held-out error of the deployed grasp network and, for an ensemble head, of one member alone (``depths``:
    the images it takes, RGB for an RGB network)."""
    import torch

    from .nets import from_target

    net = grasp.inference_net()  # what the per-image figures and the task run
    if not depths:
        return []
    y = np.asarray(labels, float)
    outs = []
    with torch.no_grad():
        for i in range(0, len(depths), batch):
            outs.append(net.outputs(grasp.inputs(depths[i:i + batch])))
    out = torch.cat(outs)
    variants = [(f"deployed ({net.members} member{'s' if net.members > 1 else ''})", out)]
    if net.members > 1:
        variants.append(("one member", out[:, 0]))
    res = []
    w, h = grasp.image_size
    for name, o in variants:
        u, v = from_target(net.decode(o).numpy(), w, h)
        e = np.hypot(np.atleast_1d(u) - y[:, 0], np.atleast_1d(v) - y[:, 1])
        res.append({"variant": name, **_stats(e), "within_20px": float(np.mean(e <= 20)),
                    "over_50px": float(np.mean(e > 50))})
    return res


# ----------------------------------------------------------------------------- ablations


def _ablate_size(train: Dataset, bank, tbank, val_rows, extractor, tcfg, best, steps, out) -> list[dict]:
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
    with _error_plot(out / "ablation_size.png", "training frames (before 10x augmentation)",
                     "grasp network: error vs training-set size") as ax:
        ax.errorbar([r["frames"] for r in res], [r["error_px_mean"] for r in res],
                    yerr=[r["error_px_std"] / np.sqrt(max(len(val_rows), 1)) for r in res], marker="o", capsize=3)
    return res


def _ablate_frozen(train, test, bank, tbank, val_rows, extractor, prep, tcfg, best, cfg: EvalConfig, out) -> dict:
    """Frozen extractor vs training everything: same frames, setting, steps and batch size."""
    from .extractor import load_extractor

    steps, batch = cfg.frozen_steps, cfg.frozen_batch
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
    with _error_plot(out / "ablation_frozen.png", f"Adam step (batch {batch})",
                     "frozen pre-trained extractor vs training everything") as ax:
        ax.plot([p["step"] for p in curve_f], [p["val"] for p in curve_f], marker="o", label="extractor frozen")
        ax.plot([p["step"] for p in curve_u], [p["val"] for p in curve_u], marker="s", label="everything trained")
        ax.legend()
    return res


# ----------------------------------------------------------------------------- plots


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _representative(test: Dataset):
    """A typical held-out frame: the HSR frame (if any) taken right after a toss, of median coverage."""
    cands = [s for s in test if s.pull == 0 and s.robot == "hsr" and s.side.value == "bottom"] or \
        [s for s in test if s.pull == 0] or list(test)
    cands.sort(key=lambda s: (s.side_coverage is None, s.side_coverage or 0.0))  # measured ones first
    return cands[len(cands) // 2]


@contextlib.contextmanager
def _error_plot(path: Path, xlabel: str, title: str):
    """Axes for a held-out-error plot; saved to ``path`` when the block ends."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=100)
    try:
        yield ax
        ax.set_xlabel(xlabel)
        ax.set_ylabel("held-out L2 error (px, 640x480)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def _over_image(rep):
    """A figure showing ``rep``'s depth image, ready for overlays: ``(plt, fig, ax)``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    ax.imshow(colorize_depth(rep.depth()))
    return plt, fig, ax


def _finish(plt, fig, ax, path: Path, title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlim(0, 639)
    ax.set_ylim(479, 0)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _plot_scatter(path: Path, rep, labels, what: str = "training") -> None:
    plt, fig, ax = _over_image(rep)
    lab = np.array(labels) if labels else np.zeros((0, 2))
    ax.scatter(lab[:, 0], lab[:, 1], s=6, c="red", alpha=0.5, linewidths=0)
    _finish(plt, fig, ax, path, f"{len(lab)} {what} labels over a representative image ({rep.id})")


def _plot_heatmap(path: Path, rep, rows: list[dict], what: str = "held-out", bandwidth: float = 25.0) -> None:
    """The errors on the ``what`` frames as a kernel-weighted average over the image, where labels are (Fig. 6,
    right)."""
    plt, fig, ax = _over_image(rep)
    if rows:
        pts = np.array([[r["label_u"], r["label_v"]] for r in rows])
        err = np.array([r["error_px"] for r in rows])
        gu, gv = np.meshgrid(np.arange(0, 640, 8), np.arange(0, 480, 8))
        d2 = (gu[..., None] - pts[:, 0]) ** 2 + (gv[..., None] - pts[:, 1]) ** 2
        wgt = np.exp(-d2 / (2 * bandwidth ** 2))
        tot = wgt.sum(-1)
        grid = np.where(tot > 0.05, (wgt * err).sum(-1) / np.maximum(tot, 1e-9), np.nan)
        im = ax.imshow(grid, extent=(0, 640, 480, 0), cmap="magma_r", alpha=0.7, vmin=0,
                       vmax=max(40.0, float(np.nanpercentile(grid, 95))))
        fig.colorbar(im, ax=ax, fraction=0.035, label="L2 error (px)")
    _finish(plt, fig, ax, path, f"{what} grasp-network error by label position ({len(rows)} frames)")


def _plot_harris(path: Path, test: Dataset, rows: list[dict], n: int = 3) -> None:
    """Three held-out frames: the label (green x), the network (red o), Harris' choice (blue x) — Fig. 8."""
    plt = _plt()
    by_id = {s.id: s for s in test}
    pick = rows[:: max(1, len(rows) // n)][:n]
    fig, axes = plt.subplots(1, max(len(pick), 1), figsize=(4.2 * max(len(pick), 1), 3.4), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, pick, strict=False):
        ax.imshow(colorize_depth(by_id[r["sample"]].depth()))
        ax.plot(r["label_u"], r["label_v"], "x", color="lime", ms=10, mew=2, label="label")
        ax.plot(r["pred_u"], r["pred_v"], "o", mfc="none", color="red", ms=12, mew=2, label="network")
        if r["harris_u"] is not None:
            ax.plot(r["harris_u"], r["harris_v"], "x", color="blue", ms=10, mew=2, label="Harris")
        ax.set_title(f"{r['sample']}: net {r['error_px']:.0f} px, Harris "
                     + (f"{r['harris_error_px']:.0f} px" if r["harris_error_px"] is not None else "none"), fontsize=8)
        ax.axis("off")
    axes[0].legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _plot_scores(path: Path, test: Dataset, rows: list[dict], grasp, n: int = 4) -> None:
    """A heatmap grasp network's score map over held-out frames: two of its best and two of its worst."""
    import cv2

    plt = _plt()
    by_id = {s.id: s for s in test}
    ranked = sorted(rows, key=lambda r: r["error_px"])
    pick = ranked[: n // 2] + ranked[len(ranked) - (n - n // 2):] if len(ranked) > n else ranked
    fig, axes = plt.subplots(1, len(pick), figsize=(4.2 * len(pick), 3.4), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, pick, strict=False):
        depth = by_id[r["sample"]].depth()
        p = grasp.predict_scores([by_id[r["sample"]].rgb() if grasp.input == "rgb" else depth])[0]
        big = cv2.resize((p / max(p.max(), 1e-12)).astype(np.float32), depth.shape[::-1],
                         interpolation=cv2.INTER_NEAREST)
        ax.imshow(colorize_depth(depth))
        ax.imshow(big, cmap="magma", alpha=0.55 * (big > 0.02), vmin=0, vmax=1)
        ax.plot(r["label_u"], r["label_v"], "x", color="lime", ms=10, mew=2, label="label")
        ax.plot(r["pred_u"], r["pred_v"], "o", mfc="none", color="cyan", ms=12, mew=2, label="network")
        ax.set_title(f"{r['sample']}: {r['error_px']:.0f} px (best cell p = {p.max():.2f})", fontsize=8)
        ax.axis("off")
    axes[0].legend(loc="lower left", fontsize=7)
    fig.suptitle("heatmap head: probability of each feature cell (brighter = likelier)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _write_csv(path: Path, rows: list[dict]) -> None:
    import csv

    with open(path, "w", newline="", encoding="utf-8") as f:
        if not rows:
            f.write("sample\n")
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.3f}" if isinstance(v, float) else ("" if v is None else v)) for k, v in r.items()})


def format_report(rep: dict) -> str:
    """The evaluation as Markdown."""
    def ms(d):
        return "—" if not d or d.get("mean") is None else f"{d['mean']:.1f} ± {d['std']:.1f}"

    what = rep.get("frames", "held-out")
    lines = [f"# Evaluation on {rep['test_frames']} {what} frames ({rep['test_rollouts']} rollouts)", "",
             f"Command: `{rep.get('command', '')}`", ""]
    if rep.get("grasp_input", "depth") != "depth":
        lines += [f"Grasp network input: the {rep['grasp_input'].upper()} images (Harris and the success network: "
                  "depth).", ""]
    head = rep.get("grasp_head")
    if head:
        tuned = rep.get("grasp_finetune_steps")
        lines += [f"Grasp network head: {head.get('type', 'regression')} "
                  f"({', '.join(f'{k} {v}' for k, v in head.items() if k != 'type') or 'defaults'}); "
                  + (f"then fine-tuned whole, extractor included, for {tuned} steps." if tuned
                     else "extractor frozen."), ""]
    lines += ["| robot | frames | grasp net L2 (px) vs RGB label | median | vs simulator corner | Harris: no corner | "
              "Harris L2 (px) when found |", "|---|---|---|---|---|---|---|"]
    for robot, g in rep["grasp"].items():
        med = g["grasp_error_px"].get("median")
        lines.append(f"| {robot} | {g['grasp_error_px']['n']} | {ms(g['grasp_error_px'])} | "
                     f"{'—' if med is None else f'{med:.1f}'} | "
                     f"{ms(g['grasp_error_vs_truth_px'])} | {g['harris_no_corner']} | {ms(g['harris_error_px'])} |")
    if rep.get("grasp_parts"):
        lines += ["", f"| grasp network (all {what} frames) | L2 (px) | median | within 20 px | over 50 px |",
                  "|---|---|---|---|---|"]
        for p in rep["grasp_parts"]:
            lines.append(f"| {p['variant']} | {ms(p)} | {p['median']:.1f} | {100 * p['within_20px']:.0f} % | "
                         f"{100 * p['over_50px']:.0f} % |")
    if "success" in rep:
        lines += ["", "| robot | frames | covered | success-net accuracy | false 'covered' | missed 'covered' |",
                  "|---|---|---|---|---|---|"]
        for robot, s in rep["success"].items():
            lines.append(f"| {robot} | {s['frames']} | {s['covered_frames']} | {s['accuracy']:.3f} | "
                         f"{s['false_covered_rate']:.3f} | {s['missed_covered_rate']:.3f} |")
    if rep.get("per_dataset"):
        lines += ["", "| dataset | frames | grasp net L2 (px) | median | success-net accuracy | false 'covered' | "
                      "missed 'covered' |", "|---|---|---|---|---|---|---|"]
        for name, d in rep["per_dataset"].items():
            g, s = d["grasp_error_px"], d.get("success")
            med = "—" if g.get("median") is None else f"{g['median']:.1f}"
            succ = (f"{s['accuracy']:.3f} | {s['false_covered_rate']:.3f} | {s['missed_covered_rate']:.3f}" if s
                    else "— (no coverage truth) | — | —")
            lines.append(f"| {name} | {d['frames']} | {ms(g)} | {med} | {succ} |")
    if "ablation_size" in rep:
        lines += ["", "| training fraction | rollouts | frames | held-out L2 (px) |", "|---|---|---|---|"]
        for r in rep["ablation_size"]:
            lines.append(f"| {r['fraction']} | {r['rollouts']} | {r['frames']} | "
                         f"{r['error_px_mean']:.1f} ± {r['error_px_std']:.1f} |")
    if "ablation_frozen" in rep:
        a = rep["ablation_frozen"]
        lines += ["", f"Frozen extractor vs everything trained ({a['steps']} steps of batch {a['batch']}, lr "
                      f"{a['lr']:g}, reg {a['reg']:g}, the same {a['images']} augmented images):", "",
                  "| | held-out L2 (px) | wall time (s) |", "|---|---|---|",
                  f"| extractor frozen | {a['frozen']['error_px_mean']:.1f} | {a['frozen']['wall_s']:.0f} |",
                  f"| everything trained | {a['full']['error_px_mean']:.1f} | {a['full']['wall_s']:.0f} |"]
    return "\n".join(lines) + "\n"
