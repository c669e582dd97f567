"""The grasp network's pick-point error on held-out rollouts against rollouts of unseen seeds, and the gap
between them broken down by what differs between the frames.

Two steps, each reproducible from nothing but the repository::

    # 1. the frames
    bedtask collect --out data/pix-unseen --per-robot 120 --seed 5000 --workers 1      # seeds no dataset used
    python experiments/pixel_gap.py remake --models bedtask/models --out data/pix-held-out --below 200
    python experiments/pixel_gap.py remake --models bedtask/models --out data/pix-held-out-twins --from 200 \\
        --untrained-twins
    bedtask evaluate --data data/pix-unseen --models bedtask/models --out runs/pix/unseen --frames unseen
    bedtask evaluate --data data/pix-held-out --models bedtask/models --out runs/pix/held-out --no-ablations
    bedtask evaluate --data data/pix-held-out-twins --models bedtask/models --out runs/pix/held-out-twins \\
        --no-ablations
    # 2. the breakdown (a figures file as docs/reference/figures/ holds them)
    python experiments/pixel_gap.py breakdown --held-out runs/pix/held-out --unseen runs/pix/unseen \\
        --more-held-out runs/pix/held-out-twins --models bedtask/models --out docs/reference/figures/pixel_gap.json

``remake`` runs the checkpoint's held-out rollouts (its ``split``'s ``test``; those of seed below ``--below``)
again with ``bedtask collect``'s protocol and default settings (a rollout depends on its robot and seed
only), into a dataset folder of their frames alone: the held-out frames without collecting the whole
training dataset again.

``breakdown`` joins each evaluation's ``per_image.csv`` to its dataset's manifest and reports, for both sets,
the mean ± sd, median and 95 % bootstrap interval of the error (over frames, as the docs give it; over
rollouts, whose frames a few pulls of one toss apart are not independent; and over seeds, since the two
robots' rollouts of one seed toss and pull the blanket the same way and see it from nearby); the tail
(over 50 px: the share, what it adds to the mean, the frames); the Mann-Whitney test of the two
distributions; and the error by each factor that can differ between the sets -- the robot, the corner's
visibility, whether the label is the true corner (labeller error over 20 px), the pull, the side, the side's
coverage, the label's distance from the image centre, and for a held-out rollout whether the other robot's
rollout of the same seed (the same tosses) was a training rollout.  For each factor the gap is split into
the part its different mix of frames explains (the held-out strata's errors at the unseen set's mix) and
the part within its strata.  ``--more-held-out`` adds held-out frames to the comparison of twins alone.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from bedtask.reproduce import paper
from bedtask.reproduce.figures import write_figures
from bedtask.reproduce.stats import counts_estimate, estimate, mann_whitney, verdict

#: a frame's error counts as the tail beyond this many pixels (as ``bedtask evaluate``'s "over 50 px")
TAIL_PX = 50.0
#: a label further than this from the simulator's true corner is not that corner (the labeller's error)
WRONG_LABEL_PX = 20.0
#: the image's centre at 640 x 480
CENTRE = (320.0, 240.0)
#: the bootstrap over rollouts: resamples and seed
N_RESAMPLES = 10_000

#: each factor: (name, what it is, the stratum of a frame)
FACTORS = (
    ("robot", "robot", lambda f: f["robot"]),
    ("visible", "the true nearest corner visible in the frame", lambda f: "visible" if f["visible"] else "hidden"),
    ("label", "the label within 20 px of the true corner", lambda f: "none" if f["label_error"] is None else
     ("true corner" if f["label_error"] <= WRONG_LABEL_PX else "off the corner")),
    ("pull", "pull (0: right after the toss)", lambda f: str(min(f["pull"], 3)) if f["pull"] < 3 else "3+"),
    ("side", "side", lambda f: f["side"]),
    ("coverage", "the side's coverage at the frame", lambda f: _bin(f["coverage"], (0.5, 0.8), "{:.0%}")),
    ("centre", "label distance from the image centre (px)", lambda f: _bin(f["centre_px"], (150, 250), "{:.0f}")),
    ("twin", "the other robot's rollout of the same seed (the same tosses)",
     lambda f: "trained on" if f["twin"] == "train" else "not trained on"),
)


def _bin(x: float | None, edges: tuple[float, float], fmt: str) -> str:
    """The stratum of ``x`` among ``< a``, ``a–b``, ``>= b`` (``edges = (a, b)``)."""
    if x is None:
        return "unknown"
    a, b = (fmt.format(e) for e in edges)
    return f"< {a}" if x < edges[0] else (f"{a}–{b}" if x < edges[1] else f">= {b}")


# -- step 1: the held-out frames again -------------------------------------------------------------------------

def held_out_rollouts(record: dict, below: int | None, start: int = 0,
                      untrained_twins: bool = False) -> list[tuple[str, int]]:
    """``(robot, seed)`` of the checkpoint ``record``'s held-out rollouts (its split's ``test``), those of seed
    from ``start`` and below ``below`` (no bound with ``None``), with ``untrained_twins`` only those whose
    other robot's rollout of the same seed is no training rollout; robot by robot and in seed order."""
    test = (record.get("split") or {}).get("test") or []
    if not test:
        raise SystemExit("the checkpoint records no held-out rollouts (its split has no 'test')")
    status = twin_status(record)
    pairs = [(r.rsplit("-", 1)[0], int(r.rsplit("-", 1)[1])) for r in test]
    return sorted(p for p in pairs if start <= p[1] and (below is None or p[1] < below)
                  and not (untrained_twins and status.get(_twin(*p)) == "train"))


def _twin(robot: str, seed: int) -> str:
    """The id of the other robot's rollout of ``seed``."""
    return f"{'fetch' if robot == 'hsr' else 'hsr'}-{seed:05d}"


def remake(models: Path, out: Path, below: int | None, command: str, start: int = 0,
           untrained_twins: bool = False) -> dict:
    """Run the held-out rollouts of ``models/grasp.pt`` again into the dataset folder ``out`` (a new one)."""
    import torch

    from bedtask.fileio import write_json
    from bedtask.learning.collect import ROBOT_DRIVERS, CollectConfig, label_report, run_rollout
    from bedtask.learning.dataset import META, Dataset
    from bedtask.learning.dataset_writer import ManifestWriter
    from bedtask.learning.labels import LABELLER
    from bedtask.registry import DRIVERS

    if (out / "manifest.csv").exists():
        raise SystemExit(f"{out} holds a dataset already: give a new folder")
    record = torch.load(models / "grasp.pt", map_location="cpu", weights_only=False)
    todo = held_out_rollouts(record, below, start, untrained_twins)
    cfg = CollectConfig(robots=tuple(sorted({r for r, _ in todo})))
    out.mkdir(parents=True)
    write_json(out / META, {"config": cfg.to_dict(), "command": command, "format": "bedtask-dataset/1",
                            "labeller": dict(LABELLER)})
    t0, drivers = time.perf_counter(), {}
    with ManifestWriter(out) as writer:
        for robot, seed in todo:
            if robot not in drivers:
                drivers[robot] = DRIVERS.create(ROBOT_DRIVERS[robot], blanket=cfg.blanket)
            run_rollout(drivers[robot], robot, seed, cfg, set(), out, writer.append)
    for d in drivers.values():
        d.close()
    ds = Dataset.open(out)
    write_json(out / "labels.json", label_report(ds))
    return {"rollouts": len(todo), "frames": len(ds), "labelled": len(ds.filter(labelled=True)),
            "wall_s": round(time.perf_counter() - t0, 1)}


# -- step 2: the breakdown ------------------------------------------------------------------------------------

def _read_csv(path: Path) -> list[dict]:
    if not path.is_file():
        raise SystemExit(f"{path}: no such file")
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _num(s: str | None) -> float | None:
    return None if s in (None, "") else float(s)


def load_frames(eval_dir: Path, twins: dict[str, str]) -> list[dict]:
    """The labelled frames ``bedtask evaluate`` scored in ``eval_dir`` (its ``per_image.csv``), each joined to
    its dataset's manifest row (the dataset named in ``evaluation.json``): error, robot, rollout, seed, pull,
    side, corner visibility, labeller error, coverage, the label's distance from the centre and the twin's
    status (``twins``: rollout id -> where the checkpoint used it; ``"unseen"`` when not there)."""
    report = json.loads((eval_dir / "evaluation.json").read_text(encoding="utf-8"))
    data = Path(report["data"])
    manifest = {r["sample"]: r for r in _read_csv(data / "manifest.csv")}
    frames = []
    for r in _read_csv(eval_dir / "per_image.csv"):
        m = manifest.get(r["sample"])
        if m is None:
            raise SystemExit(f"{eval_dir / 'per_image.csv'}: sample {r['sample']} is not in {data / 'manifest.csv'}")
        lu, lv = float(r["label_u"]), float(r["label_v"])
        robot, seed = m["robot"], int(m["seed"])
        frames.append({"sample": r["sample"], "error": float(r["error_px"]), "robot": robot,
                       "rollout": m["rollout"], "seed": seed, "pull": int(m["pull"]), "side": m["side"],
                       "visible": m["true_visible"] == "1", "label_error": _num(m["label_error_px"]),
                       "coverage": _num(m["side_coverage"]), "centre_px": math.hypot(lu - CENTRE[0], lv - CENTRE[1]),
                       "twin": twins.get(_twin(robot, seed), "unseen")})
    return frames


def twin_status(record: dict) -> dict[str, str]:
    """Rollout id -> ``"train"``, ``"validation"`` or ``"held-out"``: how the checkpoint ``record`` used it."""
    split = record.get("split") or {}
    out = {r: "held-out" for r in split.get("test") or []}
    out.update({r: "validation" for r in record.get("validation") or []})
    out.update({r: "train" for r in split.get("train") or []})
    return out


def cluster_ci(errors: list[float], rollouts: list, seed: int = 0) -> tuple[float, float] | None:
    """The 95 % percentile bootstrap interval of the mean error over frames, the clusters (``rollouts``: each
    frame's rollout, or its seed) resampled, each with all its frames; ``None`` with fewer than two."""
    by: dict[str, list[float]] = {}
    for e, r in zip(errors, rollouts, strict=True):
        by.setdefault(r, []).append(e)
    if len(by) < 2:
        return None
    sums = np.array([sum(v) for v in by.values()])
    counts = np.array([len(v) for v in by.values()])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(by), size=(N_RESAMPLES, len(by)))
    means = sums[idx].sum(1) / counts[idx].sum(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def _seed_means(frames: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Per seed: the sum of the frames' errors and their count."""
    by: dict[int, list[float]] = {}
    for f in frames:
        by.setdefault(f["seed"], []).append(f["error"])
    return np.array([sum(v) for v in by.values()]), np.array([len(v) for v in by.values()])


def gap_by_seed(held: list[dict], unseen: list[dict], seed: int = 0) -> dict:
    """The gap ``mean(unseen) - mean(held)`` with its 95 % percentile bootstrap interval, each set's seeds
    resampled (a seed with all its frames, both robots'); and the two-sided Mann-Whitney p of the seeds' mean
    errors (one value per seed: the frames of a seed are not independent)."""
    (sh, nh), (su, nu) = _seed_means(held), _seed_means(unseen)
    rng = np.random.default_rng(seed)
    ih = rng.integers(0, len(sh), size=(N_RESAMPLES, len(sh)))
    iu = rng.integers(0, len(su), size=(N_RESAMPLES, len(su)))
    d = su[iu].sum(1) / nu[iu].sum(1) - sh[ih].sum(1) / nh[ih].sum(1)
    gap = su.sum() / nu.sum() - sh.sum() / nh.sum()
    return {"gap": float(gap), "ci": [float(np.percentile(d, 2.5)), float(np.percentile(d, 97.5))],
            "mann_whitney_seeds_p": mann_whitney(su / nu, sh / nh).p, "seeds": [len(sh), len(su)]}


def robots_agree(frames: list[dict]) -> dict:
    """How alike the two robots' errors on one seed are: over the seeds both robots have frames of, the
    Spearman correlation of their per-seed mean errors, and the seeds where both or one robot has a frame
    over 50 px."""
    from scipy import stats

    per: dict[int, dict[str, list[float]]] = {}
    for f in frames:
        per.setdefault(f["seed"], {}).setdefault(f["robot"], []).append(f["error"])
    both = [v for v in per.values() if len(v) == 2]
    if len(both) < 3:
        return {"seeds": len(both), "spearman": None}
    h, g = (np.array([np.mean(v[r]) for v in both]) for r in ("hsr", "fetch"))
    tails = [(max(v["hsr"]) > TAIL_PX, max(v["fetch"]) > TAIL_PX) for v in both]
    return {"seeds": len(both), "spearman": float(stats.spearmanr(h, g).statistic),
            "both_tail": sum(a and b for a, b in tails), "one_tail": sum(a != b for a, b in tails)}


def tail_seeds(frames: list[dict]) -> dict:
    """How the frames over 50 px gather in seeds: the seeds with any, of all, and the frames of the worst 5."""
    per: dict[int, int] = {}
    for f in frames:
        per[f["seed"]] = per.get(f["seed"], 0) + (f["error"] > TAIL_PX)
    counts = sorted(per.values(), reverse=True)
    return {"seeds_with_tail": sum(c > 0 for c in counts), "seeds": len(counts), "tail_frames": sum(counts),
            "worst_5_seeds_frames": sum(counts[:5])}


def summary(frames: list[dict]) -> dict:
    """The error of ``frames``: n, rollouts, mean, sd, median, the intervals over frames and over rollouts;
    the tail (share over 50 px with its interval, what the tail adds to the mean, the mean without it)."""
    e = [f["error"] for f in frames]
    est = estimate(e)
    tail = [x for x in e if x > TAIL_PX]
    share = counts_estimate(len(tail), len(e))
    rci = cluster_ci(e, [f["rollout"] for f in frames])
    sci = cluster_ci(e, [f["seed"] for f in frames])
    return {"n": est.n, "rollouts": len({f["rollout"] for f in frames}), "mean": est.mean, "sd": est.std,
            "median": est.median, "ci_frames": [est.low, est.high], "ci_rollouts": list(rci) if rci else None,
            "seeds": len({f["seed"] for f in frames}), "ci_seeds": list(sci) if sci else None,
            "over_50px": len(tail), "over_50px_share": share.mean, "over_50px_ci": [share.low, share.high],
            "tail_adds_px": sum(tail) / len(e) if e else None,
            "mean_without_tail": float(np.mean([x for x in e if x <= TAIL_PX])) if len(tail) < len(e) else None}


def decompose(held: list[dict], unseen: list[dict], stratum) -> dict:
    """Per stratum of ``stratum(frame)``: each set's share of frames, mean error and tail count; and the gap
    ``mean(unseen) - mean(held)`` split into ``mix`` (sum over strata of the difference in shares times the
    held-out stratum's mean: what the different mix of frames alone explains) and ``within`` (the rest:
    the unseen set's shares times the difference in the strata's means).  A stratum the held-out set lacks
    has no held-out mean: its frames go to ``within`` (at the held-out set's overall mean)."""
    keys = sorted({stratum(f) for f in held} | {stratum(f) for f in unseen})
    mh = float(np.mean([f["error"] for f in held]))
    rows, mix, within = {}, 0.0, 0.0
    for k in keys:
        h = [f["error"] for f in held if stratum(f) == k]
        u = [f["error"] for f in unseen if stratum(f) == k]
        ph, pu = len(h) / len(held), len(u) / len(unseen)
        hm = float(np.mean(h)) if h else None
        um = float(np.mean(u)) if u else None
        rows[k] = {"held_out": {"n": len(h), "share": ph, "mean": hm, "over_50px": sum(x > TAIL_PX for x in h)},
                   "unseen": {"n": len(u), "share": pu, "mean": um, "over_50px": sum(x > TAIL_PX for x in u)}}
        base = hm if hm is not None else mh
        mix += (pu - ph) * (base - mh)  # the shares sum to 1 on both sides, so centring changes nothing
        within += pu * ((um if um is not None else base) - base)
    return {"strata": rows, "gap": float(np.mean([f["error"] for f in unseen])) - mh, "mix": mix, "within": within}


def twin_agreement(manifest: list[dict]) -> dict:
    """How alike the two robots' rollouts of one seed are, from a dataset's manifest rows holding both: per
    pull, the seeds both robots have a frame of, and of those, how many have the same side coverage (within
    0.01: the same toss and pulls), with the median absolute difference."""
    cov: dict[tuple[int, int], dict[str, float]] = {}
    for m in manifest:
        if m["side_coverage"] not in ("", None):
            cov.setdefault((int(m["seed"]), int(m["pull"])), {})[m["robot"]] = float(m["side_coverage"])
    out = {}
    for pull in sorted({p for _, p in cov}):
        d = [abs(c["hsr"] - c["fetch"]) for (_, p), c in cov.items() if p == pull and len(c) == 2]
        if d:
            out[str(pull)] = {"seeds": len(d), "same_coverage": sum(x <= 0.01 for x in d),
                              "median_abs_diff": float(np.median(d))}
    return out


def _pixels(s: dict) -> str:
    return f"{s['mean']:.1f} ± {s['sd']:.1f} px (median {s['median']:.1f})"


def _ci(pair) -> str:
    return "—" if not pair or pair[0] is None else f"[{pair[0]:.1f}, {pair[1]:.1f}]"


def _tail_frames(frames: list[dict]) -> list[dict]:
    """The frames over 50 px, worst first, with what may explain each."""
    keep = ("sample", "error", "pull", "visible", "label_error", "coverage", "centre_px", "twin")
    tail = sorted((f for f in frames if f["error"] > TAIL_PX), key=lambda f: -f["error"])
    return [{k: (round(f[k], 1) if isinstance(f[k], float) else f[k]) for k in keep} for f in tail]


def factor_table(held: list[dict], unseen: list[dict]) -> tuple[str, dict]:
    """The breakdown as a Markdown table (one row per factor's stratum), and each factor's decomposition."""
    lines = ["| factor | stratum | held-out frames (share) | held-out mean px (> 50 px) | unseen frames (share) | "
             "unseen mean px (> 50 px) |", "|---|---|---|---|---|---|"]
    out = {}
    for name, what, stratum in FACTORS:
        d = decompose(held, unseen, stratum)
        out[name] = {"what": what, **d}
        for k, r in d["strata"].items():
            h, u = r["held_out"], r["unseen"]
            cell = [f"{x['n']} ({100 * x['share']:.0f} %)" for x in (h, u)]
            mean = ["—" if x["mean"] is None else f"{x['mean']:.1f} ({x['over_50px']})" for x in (h, u)]
            lines.append(f"| {what} | {k} | {cell[0]} | {mean[0]} | {cell[1]} | {mean[1]} |")
        lines.append(f"| {what} | *gap split* | mix of frames {d['mix']:+.1f} px | | within strata "
                     f"{d['within']:+.1f} px | |")
    return "\n" + "\n".join(lines) + "\n", out


def twin_comparison(held: list[dict], unseen: list[dict]) -> dict:
    """The held-out frames whose rollout's twin (the other robot's rollout of the same seed: the same tosses
    and pulls) was a training rollout against those whose twin was not, and the unseen frames beside: each
    one's summary, and the Mann-Whitney p of each pair."""
    groups = {"twin trained on": [f for f in held if f["twin"] == "train"],
              "twin not trained on": [f for f in held if f["twin"] != "train"], "unseen": unseen}
    out = {k: summary(v) for k, v in groups.items() if v}
    names = [k for k in groups if groups[k]]
    out["mann_whitney"] = {f"{a} vs {b}": mann_whitney([f["error"] for f in groups[a]],
                                                       [f["error"] for f in groups[b]]).p
                           for i, a in enumerate(names) for b in names[i + 1:]}
    return out


def breakdown(held_dir: Path, unseen_dir: Path, models: Path, more: list[Path] = ()) -> dict:
    """The figures of both evaluations and the gap's breakdown (a figures file's ``figures``); ``more``: other
    evaluations of held-out rollouts, added to the held-out frames in the twin comparison only."""
    import torch

    record = torch.load(models / "grasp.pt", map_location="cpu", weights_only=False)
    twins = twin_status(record)
    held, unseen = load_frames(held_dir, twins), load_frames(unseen_dir, twins)
    if not held or not unseen:
        raise SystemExit("an evaluation has no labelled frame")
    sh, su = summary(held), summary(unseen)
    mw = mann_whitney([f["error"] for f in unseen], [f["error"] for f in held])
    table, factors = factor_table(held, unseen)
    figs = {}
    for key, s in (("unseen", su), ("held_out", sh)):
        figs[key] = {"text": _pixels(s), "ci": _ci(s["ci_frames"]), "ci_rollouts": _ci(s["ci_rollouts"]),
                     "ci_seeds": _ci(s["ci_seeds"]), "n": str(s["n"]), "rollouts": str(s["rollouts"]),
                     "seeds": str(s["seeds"]),
                     "over_50px": f"{100 * s['over_50px_share']:.1f} % ({s['over_50px']}/{s['n']}) "
                                  f"{_ci(tuple(100 * x for x in s['over_50px_ci']))}",
                     "without_tail": f"{s['mean_without_tail']:.1f} px", "tail_adds": f"{s['tail_adds_px']:.1f} px",
                     "paper": f"{paper.PIXEL_HELD_OUT.mean:.0f} px",
                     "verdict": verdict(estimate([f["error"] for f in (unseen if key == "unseen" else held)]),
                                        paper.PIXEL_HELD_OUT.mean, paper.PIXEL_HELD_OUT.std, unit=" px").text,
                     "summary": s}
        for robot in ("hsr", "fetch"):
            rs = summary([f for f in (unseen if key == "unseen" else held) if f["robot"] == robot])
            figs[f"{key}.{robot}"] = {"text": _pixels(rs), "ci": _ci(rs["ci_frames"]), "n": str(rs["n"])}
    g = gap_by_seed(held, unseen)
    figs["gap"] = {"text": f"{su['mean'] - sh['mean']:+.1f} px (unseen − held-out means)",
                   "ci_seeds": _ci(g["ci"]), "mann_whitney_seeds_p": g["mann_whitney_seeds_p"],
                   "seeds": g["seeds"],
                   "without_tail": f"{su['mean_without_tail'] - sh['mean_without_tail']:+.1f} px",
                   "tail_adds": f"{su['tail_adds_px'] - sh['tail_adds_px']:+.1f} px"}
    figs["mann_whitney"] = {"text": f"p = {mw.p:.3g}", "p": mw.p, "u": mw.statistic, "n_unseen": mw.n_a,
                            "n_held_out": mw.n_b}
    figs["table"] = {"text": table}
    figs["factors"] = {"text": "; ".join(f"{n}: mix {d['mix']:+.1f} px, within {d['within']:+.1f} px"
                                         for n, d in factors.items()), "detail": factors}
    report = json.loads((unseen_dir / "evaluation.json").read_text(encoding="utf-8"))
    agree = twin_agreement(_read_csv(Path(report["data"]) / "manifest.csv"))
    if agree:
        a = agree["0"] if "0" in agree else next(iter(agree.values()))
        figs["twins_same_toss"] = {"text": f"{a['same_coverage']} of {a['seeds']} seeds: the same side coverage "
                                           f"(within 0.01) on both robots after the toss", "per_pull": agree}
    extra = [f for d in more for f in load_frames(d, twins)]
    tw = twin_comparison(held + extra, unseen)
    groups = [f"{k}: {_pixels(v)} {_ci(v['ci_seeds'])} over seeds, n {v['n']} ({v['rollouts']} rollouts, "
              f"{v['seeds']} seeds)" for k, v in tw.items() if k != "mann_whitney"]
    figs["twins"] = {"text": "; ".join(groups)
                     + "; Mann-Whitney " + ", ".join(f"{k} p = {p:.3g}" for k, p in tw["mann_whitney"].items()
                                                     if p is not None),
                     "detail": tw, "held_out_evaluations": [str(held_dir), *map(str, more)]}
    ts = {k: tail_seeds(v) for k, v in (("held_out", held), ("unseen", unseen))}
    figs["tail_seeds"] = {"text": "; ".join(f"{k}: {t['tail_frames']} frames over 50 px in {t['seeds_with_tail']} of "
                                            f"{t['seeds']} seeds ({t['worst_5_seeds_frames']} in the worst 5)"
                                            for k, t in ts.items()), **ts}
    ra = robots_agree(unseen)
    if ra["spearman"] is not None:
        figs["robots_agree"] = {"text": f"Spearman {ra['spearman']:.2f} between the robots' per-seed mean errors on "
                                        f"{ra['seeds']} unseen seeds; a frame over 50 px on both robots on "
                                        f"{ra['both_tail']} seeds, on one on {ra['one_tail']}", **ra}
    figs["tail_frames"] = {"text": f"{len(_tail_frames(held))} held-out, {len(_tail_frames(unseen))} unseen",
                           "held_out": _tail_frames(held), "unseen": _tail_frames(unseen)}
    return figs


def provenance(eval_dir: Path) -> dict:
    """The commands that made the evaluation in ``eval_dir``: ``bedtask evaluate``'s and its dataset's (from
    the dataset's ``meta.json``)."""
    from bedtask.learning.dataset import read_meta

    report = json.loads((eval_dir / "evaluation.json").read_text(encoding="utf-8"))
    return {"evaluation": str(eval_dir), "evaluate": report.get("command", ""), "data": report["data"],
            "collect": read_meta(report["data"]).get("command", "")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="step", required=True)
    r = sub.add_parser("remake", help="run the checkpoint's held-out rollouts again into a dataset folder")
    r.add_argument("--models", type=Path, default=Path("bedtask/models"))
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--below", type=int, default=None, help="only the rollouts of seed below this (default: all)")
    r.add_argument("--from", dest="start", type=int, default=0, help="only the rollouts of seed from this on")
    r.add_argument("--untrained-twins", action="store_true",
                   help="only the rollouts whose other robot's rollout of the same seed is no training rollout")
    b = sub.add_parser("breakdown", help="the two evaluations' figures and the gap's breakdown, as a figures file")
    b.add_argument("--held-out", type=Path, required=True, help="OUT folder of `bedtask evaluate` (held-out)")
    b.add_argument("--unseen", type=Path, required=True, help="OUT folder of `bedtask evaluate --frames unseen`")
    b.add_argument("--models", type=Path, default=Path("bedtask/models"))
    b.add_argument("--more-held-out", type=Path, nargs="*", default=[],
                   help="OUT folders of other held-out evaluations, for the twin comparison only")
    b.add_argument("--out", type=Path, required=True, help="the figures file to write (JSON)")
    args = ap.parse_args(argv)
    command = "python experiments/pixel_gap.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if args.step == "remake":
        print(json.dumps(remake(args.models, args.out, args.below, command, args.start, args.untrained_twins)))
        return 0
    figs = breakdown(args.held_out, args.unseen, args.models, args.more_held_out)
    write_figures(args.out, figs, {"made_by": f"`{command}`",
                                   "evaluations": [provenance(d) for d in (args.held_out, args.unseen,
                                                                           *args.more_held_out)]})
    print(figs["table"]["text"])
    for k in ("unseen", "held_out", "gap", "mann_whitney", "factors", "twins", "twins_same_toss", "robots_agree",
              "tail_seeds", "tail_frames"):
        f = figs.get(k, {"text": "—"})
        if k == "gap":
            print(f"gap over seeds: {f['ci_seeds']}, Mann-Whitney of the seeds' means p = "
                  f"{f['mann_whitney_seeds_p']:.3g} ({f['seeds']} seeds)")
        print(f"{k}: {f['text']}" + (f" {f['ci']} (rollouts {f['ci_rollouts']}, seeds {f['ci_seeds']}), n {f['n']}, "
                                     f"{f['rollouts']} rollouts, {f['seeds']} seeds, over 50 px "
                                     f"{f['over_50px']}, without the tail {f['without_tail']}"
                                     if "ci" in f else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
