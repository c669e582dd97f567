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
The plots are drawn by :mod:`bedtask.learning.evalplots`, the ablations run by
:mod:`bedtask.learning.ablations`.

A grasp network trained on RGB images (its checkpoint's preprocessing records ``"input": "rgb"``) is fed
the frames' RGB images, and everything else is the same (Harris and the success network keep the depth
images; the ablations retrain on the RGB images).

``EvalConfig(frames="unseen")`` (``bedtask evaluate --frames unseen``) scores every rollout of a dataset
collected apart instead (a test set from new seeds), without the ablations.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .ablations import ablate_frozen, ablate_size
from .banks import compute_features
from .config import TrainConfig
from .dataset import Dataset, open_datasets
from .evalplots import plot_harris, plot_heatmap, plot_scatter, plot_scores, representative

log = logging.getLogger(__name__)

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
    scored = ds.rollouts() if cfg.frames == "unseen" else _held_out(split, model_dir)
    what = cfg.frames
    if what != "held-out" and (cfg.ablate_size or cfg.ablate_frozen):
        log.info(f"{what} frames: no ablations (they retrain on the checkpoint's own dataset)")
        cfg = replace(cfg, ablate_size=False, ablate_frozen=False)
    torch.set_num_threads(cfg.threads)
    success = None
    if (model_dir / "success.pt").is_file():
        success = load_model(model_dir / "success.pt", kind="success")
    if what == "unseen":  # every rollout of the dataset, checked against both networks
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
    if grasp.input == "rgb":  # recorded only for RGB, so that a depth network's report is what it was
        report["grasp_input"] = grasp.input
    depths = {s.id: s.depth() for s in test}  # each held-out image is read once
    labelled = [s for s in test if s.label is not None]
    rows = _score_grasp(report, grasp, labelled, depths, out, what)
    scored_success = _score_success(report, success, test, truth_mask(test), depths, what)
    if ds.sources:
        report["per_dataset"] = _per_dataset(ds, test, rows, scored_success)
    _plot(out, test, train, labelled, rows, grasp, what)
    _ablate(report, cfg, grasp, model_dir, out, train, test)
    (out / "evaluation.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    (out / "report.md").write_text(format_report(report), encoding="utf-8")
    return report


def _held_out(split: dict, model_dir: Path) -> list[str]:
    """The checkpoint's held-out rollouts (its ``split``); one line when it records none."""
    scored = list(split.get("test") or [])
    if not scored:
        raise ConfigError(f"{model_dir / 'grasp.pt'} records no held-out rollouts to evaluate on")
    return scored


def _score_grasp(report: dict, grasp, labelled: list, depths: dict, out: Path, what: str) -> list[dict]:
    """The grasp network and Harris on each ``labelled`` frame: ``per_image.csv`` (its rows returned), and the
    report's ``grasp`` (per robot), ``grasp_parts`` and forward time."""
    images = {s.id: s.rgb() for s in labelled} if grasp.input == "rgb" else depths  # what the grasp network takes
    rows, t_net = _per_image(grasp, labelled, images, depths)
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
    return rows


def _per_image(grasp, labelled: list, images: dict, depths: dict) -> tuple[list[dict], list[float]]:
    """One row per ``labelled`` frame: the label, the grasp network's point (from ``images``) and Harris' (from
    ``depths``), their errors against the label and the simulator's corner; and the network's times (s)."""
    from ..pickpoints.harris import HarrisStrategy

    harris = HarrisStrategy()
    rows, t_net = [], []
    for s in labelled:
        obs = s.observation(rgb=False, depth=depths[s.id])
        t0 = time.perf_counter()
        (pu, pv), = grasp.predict_points([images[s.id]])
        t_net.append(time.perf_counter() - t0)
        lu, lv = s.label
        tr = s.truth
        h = harris.select(obs, s.side)
        rows.append({"sample": s.id, "robot": s.robot, "rollout": s.rollout, "pull": s.pull, "side": s.side.value,
                     "label_u": lu, "label_v": lv, "pred_u": float(pu), "pred_v": float(pv),
                     "error_px": float(np.hypot(pu - lu, pv - lv)),
                     "true_u": tr[0] if tr else None, "true_v": tr[1] if tr else None,
                     "error_vs_truth_px": float(np.hypot(pu - tr[0], pv - tr[1])) if tr else None,
                     "harris_status": h.status, "harris_u": h.point.u if h.ok else None,
                     "harris_v": h.point.v if h.ok else None,
                     "harris_error_px": float(np.hypot(h.point.u - lu, h.point.v - lv)) if h.ok else None})
    return rows, t_net


def _score_success(report: dict, success, test: Dataset, scored_ok: np.ndarray, depths: dict, what: str):
    """The success network on the frames with coverage truth (``scored_ok``): the report's ``success``, per
    robot; returns ``(source per scored frame, truth, prediction)`` for :func:`_per_dataset`, or ``None`` when
    there is no success network or no frame to score it on."""
    if success is None:
        return None
    if not scored_ok.any():
        log.info("success network: not scored (the frames have no coverage truth)")
        return None
    cov = [s for s, ok in zip(test, scored_ok, strict=True) if ok]
    probs = success.predict_covered([depths[s.id] for s in cov])
    truth = np.array([s.covered for s in cov])
    pred = probs >= 0.5
    res = {}
    for robot in sorted({s.robot for s in cov}) + ["all"]:
        m = np.array([robot == "all" or s.robot == robot for s in cov])
        res[robot] = _rates(truth[m], pred[m])
    report["success"] = res
    a = res["all"]
    log.info(f"success network: accuracy {a['accuracy']:.3f}, false 'covered' {a['false_covered_rate']:.3f} "
             f"on {a['frames']} {what} frames ({a['covered_frames']} covered)")
    return np.array([s.source for s in cov]), truth, pred


def _rates(t: np.ndarray, p: np.ndarray) -> dict:
    """The success network's figures on frames of truth ``t`` and prediction ``p`` (bool arrays): accuracy, and
    the rates of false and missed 'covered'."""
    return {"frames": int(t.size), "covered_frames": int(t.sum()),
            "accuracy": float((t == p).mean()) if t.size else float("nan"),
            "false_covered_rate": float((p & ~t).sum() / max((~t).sum(), 1)),
            "missed_covered_rate": float((~p & t).sum() / max(t.sum(), 1))}


def _plot(out: Path, test: Dataset, train: Dataset, labelled: list, rows: list[dict], grasp, what: str) -> None:
    """The evaluation's plots (:mod:`~bedtask.learning.evalplots`) in ``out``."""
    rep = representative(test)
    if what == "unseen":  # the checkpoint's training frames are in another dataset
        plot_scatter(out / "scatter.png", rep, [s.label for s in labelled], "unseen")
    else:
        plot_scatter(out / "scatter.png", rep, [s.label for s in train if s.label is not None])
    plot_heatmap(out / "heatmap.png", rep, rows, what)
    plot_harris(out / "harris_examples.png", test, rows)
    if grasp.net.head_type == "heatmap" and rows:
        plot_scores(out / "scores.png", test, rows, grasp)


def _ablate(report: dict, cfg: EvalConfig, grasp, model_dir: Path, out: Path, train: Dataset,
            test: Dataset) -> None:
    """The ablations ``cfg`` asks for (:mod:`~bedtask.learning.ablations`), into the report and ``out``, on
    features of the checkpoint's own training setting."""
    tcfg = TrainConfig.from_dict(grasp.record["config"])
    tcfg.grasp_head = dict(grasp.net.head_kwargs)  # the ablations retrain one member of the network's own head
    best = grasp.record["metrics"]["best"]
    if not (cfg.ablate_size or cfg.ablate_frozen):
        return
    from .extractor import load_extractor

    extractor = load_extractor(tcfg.extractor)
    # `bedtask train`'s feature cache beside its networks is reused; networks without one (the shipped ones,
    # inside the package) get theirs in the output folder, so nothing is written beside the checkpoints
    cache = model_dir / "cache" if (model_dir / "cache").is_dir() else out / "cache"
    bank = compute_features(train, extractor, grasp.prep, tcfg.augment, tcfg.seed, cache_dir=cache)
    tbank = compute_features(test, extractor, grasp.prep, False, tcfg.seed, cache_dir=cache)
    val_rows = tbank.rows(labelled=True)
    if cfg.ablate_size:
        report["ablation_size"] = ablate_size(train, bank, tbank, val_rows, extractor, tcfg, best,
                                              cfg.size_steps or tcfg.steps, out)
    if cfg.ablate_frozen:
        report["ablation_frozen"] = ablate_frozen(train, test, bank, tbank, val_rows, extractor, grasp.prep, tcfg,
                                                  best, cfg.frozen_steps, cfg.frozen_batch, out)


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
            d["success"] = _rates(t_all[m], p_all[m])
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
