"""The report's section on the networks: ``bedtask evaluate``'s pixel errors (on the test set from unseen
seeds, the headline's, and on held-out rollouts of the networks' own collection), Harris corners, the
ablations and the success network, beside the paper's."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from . import paper
from .document import NOT_RUN, Difference, Report
from .formatting import ROBOT_NAME, interval, is_number, pct, pixels, sample_size, table
from .plots import plot_size
from .runs import relative_name
from .stats import Estimate, counts_estimate, estimate, verdict


def _read_per_image(path: Path) -> list[dict] | None:
    if not path.is_file():
        return None
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    except (OSError, csv.Error, UnicodeDecodeError):
        return None


def _float(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _read_evaluation(rep: Report) -> tuple[Path, dict] | None:
    """The evaluate folder and its ``evaluation.json``; None (said in the report) where there is none."""
    rel = (rep.plan.get("learning") or {}).get("evaluate")
    ev_dir = rep.out / rel if rel else None
    ev_file = ev_dir / "evaluation.json" if ev_dir else None
    if ev_file is None or not ev_file.is_file():
        rep.add(f"The network evaluation was {NOT_RUN}"
                + (f" (no `{relative_name(ev_file, rep.out)}`)" if ev_file is not None else "") + ".", "")
        return None
    try:
        return ev_dir, json.loads(ev_file.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        rep.add(f"The network evaluation could not be read ({relative_name(ev_file, rep.out)}: {exc}).", "")
        return None


def section_learning(rep: Report) -> None:
    """The networks' section: what was evaluated, the table of figures beside the paper's, the data-size
    ablation."""
    rep.add("## The networks (paper Sec. 3.2, 5.1, 5.2; Fig. 6, 7)", "")
    found = _read_evaluation(rep)
    if found is None:
        return
    ev_dir, ev = found
    per = _read_per_image(ev_dir / "per_image.csv")
    if (rep.plan.get("learning") or {}).get("evaluated") == "trained":
        rep.add("The dataset of this reproduction is smaller than the shipped networks' and holds none of their "
                "held-out rollouts, so the networks evaluated are a depth pair trained on it here, with the RGB "
                "network's settings (`depth-train/`), on their own held-out rollouts.", "")
    what = ev.get("frames", "held-out")
    if ev.get("grasp_input", "depth") != "depth":
        what += f" ({str(ev['grasp_input']).upper()} input)"
    g = (ev.get("grasp") or {}).get("all") or {}
    labelled = (g.get("grasp_error_px") or {}).get("n")
    rep.add(f"`bedtask evaluate` on {ev.get('test_frames', '?')} {what} frames of {ev.get('test_rollouts', '?')} "
            f"rollouts" + (f" (`{ev['command']}`)" if ev.get("command") else "") + ". Pixel errors are L2 at "
                         "640 × 480, against the labels (the red mark seen in RGB), as the paper measures"
            + (f": the grasp network's and Harris's figures are on the {labelled} frames with a label, the success "
               "network's on all of them" if labelled and labelled != ev.get("test_frames") else "") + ".", "")
    rep.figure("test_frames", str(ev.get("test_frames", "?")))
    rows = (_unseen_rows(rep) + _grasp_rows(rep, ev, g, per) + _harris_rows(rep, g, per) + _frozen_rows(rep, ev)
            + _success_rows(rep, ev))
    rep.add(*table(["figure", "paper", "ours", "frames", "95 % CI", "verdict"], rows), "")
    if per is not None:
        rep.add(f"Intervals: bootstrap over the frames of `{relative_name(ev_dir / 'per_image.csv', rep.out)}`; "
                "rates from their counts.", "")
    _data_size(rep, ev.get("ablation_size"))


def _pixel_error(ge: dict, per: list[dict] | None) -> tuple[Estimate, str, str, str]:
    """The grasp network's pixel error (``ge``: an evaluation's ``grasp_error_px``), its interval over the frames
    of ``per`` (its per_image.csv rows) and its sample size: ``(estimate, interval, n, text)``."""
    if per is not None:
        err = estimate([_float(r.get("error_px")) for r in per])
        ci, n = interval(err, 1), sample_size(err)
    else:
        err = Estimate(int(ge.get("n") or 0), 0, ge.get("mean"), ge.get("std"), median=ge.get("median"))
        ci, n = "not available (no per_image.csv)", str(ge.get("n", "—"))
    return err, ci, n, pixels(ge.get("mean"), ge.get("std"), ge.get("median"))


def _read_unseen(rep: Report) -> tuple[Path, dict] | None:
    """The folder and ``evaluation.json`` of the evaluation on unseen seeds; None (said in the report) where
    there is none (a reproduction made before it was part of the learning stage)."""
    u = (rep.plan.get("learning") or {}).get("unseen")
    rel = u.get("evaluate") if isinstance(u, dict) else None
    ev_file = rep.out / rel / "evaluation.json" if rel else None
    what = ("The evaluation on a test set from seeds no dataset of the networks used (`bedtask evaluate --frames "
            "unseen`, the headline's pick-point error)")
    if ev_file is None or not ev_file.is_file():
        rep.add(f"{what} was {NOT_RUN}" + (f" (no `{relative_name(ev_file, rep.out)}`)" if ev_file else "")
                + ": the pick-point error below is on held-out rollouts of the networks' own collection only.", "")
        return None
    try:
        return ev_file.parent, json.loads(ev_file.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        rep.add(f"{what} could not be read ({relative_name(ev_file, rep.out)}: {exc}).", "")
        return None


def _unseen_rows(rep: Report) -> list[list[str]]:
    """The grasp network's pixel error on the test set from unseen seeds, against the paper's held-out figure
    (figure ``pixel_error_unseen``); no row (and the report says why) where that evaluation is missing."""
    found = _read_unseen(rep)
    if found is None:
        return []
    ev_dir, ev = found
    seed = ((rep.plan.get("learning") or {}).get("unseen") or {}).get("seed")
    per = _read_per_image(ev_dir / "per_image.csv")
    err, ci, n, ours = _pixel_error(((ev.get("grasp") or {}).get("all") or {}).get("grasp_error_px") or {}, per)
    rep.add(f"The headline's pick-point error: `bedtask evaluate --frames unseen` on {ev.get('test_frames', '?')} "
            f"frames of {ev.get('test_rollouts', '?')} rollouts collected from seed {seed if seed is not None else '?'}"
            " on, which no dataset of these networks used"
            + (f" (`{ev['command']}`)" if ev.get("command") else "") + "; its interval is over the frames of `"
            f"{relative_name(ev_dir / 'per_image.csv', rep.out)}`. The held-out error beside it is on rollouts of "
            "the networks' own collection.", "")
    pv, label = paper.PIXEL_HELD_OUT, "grasp network, error on unseen seeds"
    text = rep.judge(verdict(err, pv.mean, pv.std, unit=" px"), "pixel_error", label, f"{pv.mean:.0f} px", ours)
    rep.figure("pixel_error_unseen", ours, n=n, ci=ci, paper=f"{pv.mean:.0f} px", verdict=text)
    return [[label, f"{pv.mean:.0f} px ({pv.where}; {pv.note})", ours, n, ci, text]]


def _grasp_rows(rep: Report, ev: dict, g: dict, per: list[dict] | None) -> list[list[str]]:
    """The grasp network's pixel error against the paper's two figures, per robot, and against the truth."""
    rows = []
    err, ci, n, ours = _pixel_error(g.get("grasp_error_px") or {}, per)
    rep.figure("grasp_frames", n)
    for pv, label in ((paper.PIXEL_HELD_OUT, "grasp network, held-out error"),
                      (paper.PIXEL_CONVERGED, "grasp network vs the converged validation error")):
        v = verdict(err, pv.mean, pv.std, unit=" px")
        text = rep.judge(v, "pixel_error", label, f"{pv.mean:.0f} px", ours)
        rows.append([label, f"{pv.mean:.0f} px ({pv.where}; {pv.note})", ours, n, ci, text])
        name = "pixel_error" if pv is paper.PIXEL_HELD_OUT else "pixel_error_converged"
        rep.figure(name, ours, n=n, ci=ci, paper=f"{pv.mean:.0f} px", verdict=text)
    for robot in paper.ROBOTS:
        gr = ((ev.get("grasp") or {}).get(robot) or {}).get("grasp_error_px")
        if gr and gr.get("n"):
            rr = [_float(r.get("error_px")) for r in per if r.get("robot") == robot] if per is not None else None
            e = estimate(rr) if rr is not None else None
            rows.append([f"… {ROBOT_NAME[robot]} frames", "—", pixels(gr.get("mean"), gr.get("std"),
                                                                        gr.get("median")),
                         str(gr.get("n")), interval(e, 1) if e is not None else "not available", "no paper figure"])
    gt = g.get("grasp_error_vs_truth_px") or {}
    if gt.get("n"):
        rows.append(["… against the simulator's true corner", "—", pixels(gt.get("mean"), gt.get("std"),
                                                                          gt.get("median")),
                     str(gt.get("n")), "—", "no paper counterpart"])
    return rows


def _harris_rows(rep: Report, g: dict, per: list[dict] | None) -> list[list[str]]:
    """Harris corners on the same frames: how often none is found, and the error when one is."""
    rows = []
    nc = g.get("harris_no_corner")
    if isinstance(nc, str) and "/" in nc:
        k, n_all = (int(x) for x in nc.split("/"))
        e = counts_estimate(k, n_all)
        pv = paper.HARRIS_NO_CORNER
        v = verdict(e, pv.mean, pv.std, scale=100, unit=" pp")
        text = rep.judge(v, "harris_no_corner", "Harris: images without a corner", "10 %", pct(e.mean))
        rep.figure("harris_no_corner", f"{pct(e.mean)} ({nc})", n=n_all, ci=interval(e), paper="10 %", verdict=text)
        rows.append(["Harris corners: no corner found", f"10 % ({pv.note}; {pv.where})", f"{pct(e.mean)} ({nc})",
                     str(n_all), interval(e), text])
    he = g.get("harris_error_px") or {}
    if he.get("n"):
        pv = paper.HARRIS_ERROR
        if per is not None:
            e = estimate([_float(r.get("harris_error_px")) for r in per if r.get("harris_status") == "found"])
            ci = interval(e, 1)
        else:
            e = Estimate(int(he["n"]), 0, he.get("mean"), he.get("std"))
            ci = "not available (no per_image.csv)"
        ours_h = pixels(he.get("mean"), he.get("std"), he.get("median"))
        text = rep.judge(verdict(e, pv.mean, pv.std, unit=" px"), "harris_error", "Harris: error when found",
                         "175 px", ours_h)
        rep.figure("harris_error", ours_h, n=he["n"], ci=ci, paper="175 px", verdict=text)
        rows.append(["Harris corners: error when found", f"175 px ({pv.where})", ours_h, str(he["n"]), ci, text])
    return rows


def _frozen_rows(rep: Report, ev: dict) -> list[list[str]]:
    """The ablation of the frozen extractor against training everything, as the paper's error ratio."""
    fz = ev.get("ablation_frozen")
    if not (isinstance(fz, dict) and is_number((fz.get("frozen") or {}).get("error_px_mean"))
            and is_number((fz.get("full") or {}).get("error_px_mean"))):
        return []
    f_err, u_err = fz["frozen"]["error_px_mean"], fz["full"]["error_px_mean"]
    ratio = u_err / f_err if f_err > 0 else None
    pv = paper.FULL_OVER_FROZEN
    ours_f = f"{ratio:.2f} × ({u_err:.1f} / {f_err:.1f} px)" if ratio is not None else "—"
    v = verdict(ratio, pv.mean, pv.std, digits=2, unit=" ×")
    text = v.text
    if ratio is not None and ratio < 1:  # the paper's direction reversed: training everything did better
        text += "; training everything did better here, worse in the paper"
        rep.diffs.append(Difference("frozen_full", "training everything over the frozen extractor, pixel error",
                                    "about 2 × (worse)", ours_f, "the opposite direction", v.difference))
    return [["training everything / extractor frozen (error ratio)", f"about 2 × ({pv.where})", ours_f,
             f"{fz.get('steps', '?')} steps each", "not available (one training run each)", text]]


def _success_rows(rep: Report, ev: dict) -> list[list[str]]:
    """The success network's accuracy and error rates (the paper gives none)."""
    s = (ev.get("success") or {}).get("all")
    if not (isinstance(s, dict) and s.get("frames")):
        return []
    k = round(s["accuracy"] * s["frames"])
    e = counts_estimate(k, s["frames"])
    rep.figure("success_accuracy", pct(s["accuracy"]), n=s["frames"], ci=interval(e),
               false_covered=pct(s.get("false_covered_rate")), missed=pct(s.get("missed_covered_rate")))
    return [["success network accuracy", "not given", f"{pct(s['accuracy'])} (false 'covered' "
             f"{pct(s.get('false_covered_rate'))}, missed {pct(s.get('missed_covered_rate'))})",
             str(s["frames"]), interval(e), paper.SUCCESS_NOTE]]


def _data_size(rep: Report, size) -> None:
    """The data-size ablation (the paper's Fig. 7): a table and its plot."""
    rep.add("### Training-set size (Fig. 7)", "")
    if isinstance(size, list) and size:
        srows = [[str(r.get("fraction")), str(r.get("rollouts")), str(r.get("frames")),
                  pixels(r.get("error_px_mean"), r.get("error_px_std"))] for r in size]
        rep.add(*table(["fraction of the training rollouts", "rollouts", "frames", "held-out error"], srows), "",
                f"The paper: {paper.DATA_SIZE_NOTE}. Ours can be compared by its shape only.", "")
        plot_size(rep.images / "data_size.png", size)
        rep.add(rep.image("data_size.png", "Held-out pixel error against the fraction of the training set"), "")
    else:
        rep.add(f"The data-size ablation was {NOT_RUN} (`bedtask evaluate` ran without it).", "")
