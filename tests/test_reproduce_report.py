"""The reproduction report (bedtask.reproduce.report) on a fabricated ``bedtask reproduce`` output folder:
run folders in the real formats (results.jsonl, timing.jsonl, ticks.jsonl; and the old format with wall
times inside results.jsonl), an evaluate folder, and a plan.json naming them."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from bedtask.reproduce import paper
from bedtask.reproduce.report import NOT_RUN, record_phases, tick_phases, write_report
from bedtask.reproduce.stats import (
    bootstrap_ci,
    counts_estimate,
    estimate,
    mann_whitney,
    paired_test,
    verdict,
    wilcoxon_p,
)

ROOT = Path(__file__).resolve().parents[1]

# -------------------------------------------------------------------------- fabricating run folders

#: the node table of the paper's tree, cut to what the report reads (types and pre-order)
NODES = [("Make the bed", "Sequence", None), ("Coverage at start", "MeasureCoverage", 0),
         ("Make the bottom side", "Sequence", 0), ("Move to the bottom side", "MoveToSide", 2),
         ("Attempt", "RecordAttempt", 2), ("Perceive", "Perceive", 4), ("SelectPickPoint", "SelectPickPoint", 4),
         ("GraspPull", "GraspPull", 4), ("CheckCoverage", "CheckCoverage", 4),
         ("Make the top side", "Sequence", 0), ("Move to the top side", "MoveToSide", 9),
         ("Attempt", "RecordAttempt", 9), ("Perceive", "Perceive", 11), ("SelectPickPoint", "SelectPickPoint", 11),
         ("GraspPull", "GraspPull", 11), ("CheckCoverage", "CheckCoverage", 11),
         ("Coverage at end", "MeasureCoverage", 0)]
SIDE_NODES = {"bottom": (3, 5, 6, 7, 8), "top": (10, 12, 13, 14, 15)}  # move, perceive, select, grasp, check


def fabricate_rollout(r: int, seed: int, robot: str, strategy: str, blanket: str, cov_start, cov_end,
                      grasps: dict[str, list[float]], move: float, grasp_wall: float = 1.25, move_wall: float = 0.1,
                      ms: float | None = None, old: bool = False, wall_ticks: bool = True):
    """One rollout as ``(results row, timing row, tick lines)``: ``grasps`` is each side's grasp-pull robot
    times, ``move`` the robot time between the sides; every grasp-pull takes ``grasp_wall`` and the move
    ``move_wall`` seconds of wall time, as the tick log tells them."""
    t, w, tick = 0.0, 0.0, 0
    lines = [{"event": "rollout", "rollout": r, "seed": seed,
              "nodes": [{"i": i, "name": n, "type": ty, "parent": p} for i, (n, ty, p) in enumerate(NODES)]}]
    status = ["INVALID"] * len(NODES)

    def log(changes, robot_time, wall):
        nonlocal tick
        tick += 1
        ch = []
        for i, new in changes:
            ch.append([i, status[i], new, ""])
            status[i] = new
        line = {"tick": tick, "robot_time": round(robot_time, 3), "changes": ch}
        if wall_ticks:
            line["wall"] = round(wall, 6)
        lines.append(line)

    attempts, timing = [], []
    first, gp_prev, ck_prev = True, None, None
    for side, times in grasps.items():
        mv, pc, sel, gp, ck = SIDE_NODES[side]
        d = 0.5 if first else move
        pre = [(1, "SUCCESS")] if first else [(gp_prev, "SUCCESS"), (ck_prev, "FAILURE")]
        log(pre + [(mv, "RUNNING")], t + d / 8, w)      # the move starts after the previous node ended
        t += d
        w += move_wall if not first else 0.05
        for k, g in enumerate(times):
            start_t = t
            log(([(mv, "SUCCESS")] if k == 0 else []) + [(pc, "SUCCESS"), (sel, "SUCCESS"), (gp, "RUNNING")],
                t + 0.25 * g, w)
            t += g
            w += grasp_wall
            last = k == len(times) - 1
            if not last:
                log([(gp, "SUCCESS"), (ck, "FAILURE")], t, w)
            a = {"side": side, "attempt": k + 1, "robot_time_start": round(start_t, 6), "status": "failure",
                 "outcome": "success", "failure_reason": None, "grasp_started": True, "pick_px": [300.0, 240.0],
                 "strategy": strategy, "strategy_info": {"model": "grasp.pt"} if strategy == "learned" else None,
                 "check": {"checker": "learned", "passed": False, "value": 0.1, "threshold": 0.5,
                           "info": {"model": "success.pt"}},
                 "robot_time": round(g, 6), "robot_time_end": round(t, 6), "covered": False}
            if old:
                a["wall_time"] = grasp_wall
                if ms is not None:
                    a["strategy_info"] = {"model": "grasp.pt", "ms": ms}
                a["check"]["info"]["ms"] = 12.0
            attempts.append(a)
            timing.append({"wall_time": grasp_wall, "strategy_ms": ms, "check_ms": 12.0})
        gp_prev, ck_prev = gp, ck
        first = False
    log([(gp_prev, "SUCCESS"), (ck_prev, "SUCCESS"), (16, "SUCCESS"), (0, "SUCCESS")], t, w)
    lines.append({"event": "end", "rollout": r, "status": "success", "ticks": tick})
    rec = {"rollout": r, "seed": seed, "robot": robot, "driver": f"sim-{robot}", "strategy": strategy,
           "blanket": blanket, "status": "success", "coverage_start": cov_start, "coverage_end": cov_end,
           "coverage_gain": None if cov_start is None or cov_end is None else cov_end - cov_start,
           "grasps": len(attempts), "attempts_total": len(attempts),
           "sides": {s: {"attempts": len(v), "grasps": len(v), "covered": False} for s, v in grasps.items()},
           "attempts": attempts, "robot_time": round(t, 6), "ticks": tick}
    if old:
        rec["wall_time"] = w
    return rec, {"rollout": r, "seed": seed, "wall_time": w, "attempts": timing}, lines


def write_run(folder: Path, robot: str, strategy: str, ends: list, blanket: str = "white", start: float = 0.4,
              grasps: dict | None = None, move: float = 30.0, ms: float | None = None, old: bool = False,
              wall_ticks: bool = True, seed0: int = 0) -> None:
    folder.mkdir(parents=True)
    grasps = grasps or {"bottom": [18.0, 20.0], "top": [16.0]}
    rows, timing, ticks = [], [], []
    for r, end in enumerate(ends):
        rec, tim, lines = fabricate_rollout(r, seed0 + r, robot, strategy, blanket, start, end, grasps, move,
                                            ms=ms, old=old, wall_ticks=wall_ticks)
        rows.append(rec)
        timing.append(tim)
        ticks += lines
    (folder / "results.jsonl").write_text("".join(json.dumps(x) + "\n" for x in rows))
    (folder / "ticks.jsonl").write_text("".join(json.dumps(x) + "\n" for x in ticks))
    if not old:
        (folder / "timing.jsonl").write_text("".join(json.dumps(x) + "\n" for x in timing))


def write_evaluation(folder: Path, errors: list[float], harris: list[float | None]) -> None:
    folder.mkdir(parents=True)
    e = np.array(errors)
    found = [h for h in harris if h is not None]

    def st(x):
        x = np.asarray(x, float)
        return {"n": int(x.size), "mean": float(x.mean()), "std": float(x.std()), "median": float(np.median(x))}

    part = {"grasp_error_px": st(e), "grasp_error_vs_truth_px": st(e + 1),
            "harris_no_corner": f"{len(harris) - len(found)}/{len(harris)}",
            "harris_failure_rate": (len(harris) - len(found)) / len(harris), "harris_error_px": st(found)}
    ev = {"command": "bedtask evaluate --data d --models m --out e", "frames": "held-out", "test_rollouts": 4,
          "test_frames": len(errors), "grasp": {"hsr": part, "all": part},
          "success": {"all": {"frames": 40, "covered_frames": 10, "accuracy": 0.9, "false_covered_rate": 0.05,
                              "missed_covered_rate": 0.2}},
          "ablation_size": [{"fraction": f, "rollouts": 2 * (i + 1), "frames": 20 * (i + 1), "images": 200 * (i + 1),
                             "steps": 50, "error_px_mean": 60.0 - 8 * i, "error_px_std": 10.0, "wall_s": 1.0}
                            for i, f in enumerate(("1/9", "2/9", "4/9", "6/9", "9/9"))],
          "ablation_frozen": {"steps": 40, "batch": 16, "lr": 1e-3, "reg": 1e-4, "images": 100,
                              "frozen": {"error_px_mean": 25.0, "error_px_std": 9.0, "wall_s": 3.0, "curve": []},
                              "full": {"error_px_mean": 20.0, "wall_s": 9.0, "curve": []}}}
    (folder / "evaluation.json").write_text(json.dumps(ev))
    lines = ["sample,robot,rollout,pull,side,label_u,label_v,pred_u,pred_v,error_px,true_u,true_v,"
             "error_vs_truth_px,harris_status,harris_u,harris_v,harris_error_px"]
    for i, (er, h) in enumerate(zip(errors, harris, strict=True)):
        hs = "found" if h is not None else "none"
        lines.append(f"hsr-{i:05d}_p00,hsr,hsr-{i:05d},0,bottom,300,240,300,240,{er:.3f},300,240,{er + 1:.3f},{hs},"
                     + ("300,240," + f"{h:.3f}" if h is not None else ",,"))
    (folder / "per_image.csv").write_text("\n".join(lines) + "\n")


def spec(d: str, robot: str, strategy: str, check: str = "net", blanket: str = "white", n: int = 6) -> dict:
    return {"dir": d, "robot": robot, "strategy": strategy, "check": check, "blanket": blanket, "rollouts": n,
            "seed": 0, "model": None}


# HSR, net check: learned is the paper's 93 % on average (within), analytic 70 % (15 pp below the paper's 85 ± 8)
LEARNED = [0.90, 0.92, 0.93, 0.94, 0.95, 0.94]
ANALYTIC = [0.66, 0.72, 0.70, 0.65, 0.75, 0.72]
ORACLE = [0.95, 0.97, 0.96, 0.94, 0.99, None]       # one rollout's coverage unmeasured
YB = [0.90, 0.93, 0.91, 0.95, 0.88, 0.92]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    write_run(out / "runs/hsr-learned", "hsr", "learned", LEARNED, ms=20.0)
    write_run(out / "runs/hsr-analytic", "hsr", "analytic", ANALYTIC)
    write_run(out / "runs/hsr-oracle", "hsr", "oracle", ORACLE)
    write_run(out / "runs/yb", "hsr", "learned", YB, blanket="yb", ms=20.0)
    write_run(out / "runs/fetch-oracle-old", "fetch", "oracle", [0.9, 0.8, 0.85], old=True, wall_ticks=False,
              grasps={"bottom": [80.0], "top": [90.0, 100.0]}, move=25.0)
    write_evaluation(out / "evaluate", [10.0, 20.0, 30.0, 40.0, 15.0, 25.0], [150.0, None, 180.0, 170.0, 160.0, 175.0])
    plan = {"command": "bedtask reproduce --out OUT --rollouts 6", "size": "custom", "seed": 0,
            "runs": {"main/hsr/learned/net": spec("runs/hsr-learned", "hsr", "learned"),
                     "main/hsr/analytic/net": spec("runs/hsr-analytic", "hsr", "analytic"),
                     "main/hsr/oracle/net": spec("runs/hsr-oracle", "hsr", "oracle"),
                     "main/fetch/oracle/image": spec("runs/fetch-oracle-old", "fetch", "oracle", "image", n=3),
                     "transfer/hsr/yb": spec("runs/yb", "hsr", "learned", blanket="yb"),
                     "transfer/hsr/teal": spec("runs/never-written", "hsr", "learned", blanket="teal")},
            "learning": {"data": "data/sim", "frames": 4000, "evaluate": "evaluate", "rgb_model": None,
                         "rgb_train": None},
            "wall_s": {"main": 600.0, "evaluate": 120.0}}
    (out / "plan.json").write_text(json.dumps(plan))
    doc = out / "docs/reproduction.md"
    images = out / "docs/images/reproduction"
    md = write_report(out, doc, images)
    return out, doc, images, md


def _row(md: str, *cells: str) -> str:
    """The first table row holding every one of ``cells``."""
    for line in md.splitlines():
        if line.startswith("|") and all(c in line for c in cells):
            return line
    raise AssertionError(f"no table row with {cells}")


def test_every_section_is_there_and_written_to_the_doc(made):
    out, doc, images, md = made
    assert doc.read_text(encoding="utf-8") == md
    for heading in ("# Reproducing the paper in simulation", "## How it was made", "## Main result",
                    "## Other blankets", "## The networks", "### Training-set size", "## Timing",
                    "## Where ours differs from the paper"):
        assert heading in md
    assert "bedtask reproduce --out OUT --rollouts 6" in md
    for flag in ("--rollouts", "--quick", "--workers", "--ray-address"):
        assert flag in md
    assert "oracle stands in for the paper's human supervisor" in md
    assert _row(md, "main", "10.0 min")


def test_missing_experiments_say_not_run(made):
    md = made[3]
    assert NOT_RUN in _row(md, "| Fetch | learned | image |")     # absent from the plan
    assert "The `net` variant" not in md                           # the net variant ran (on the HSR)
    blankets = md.split("## Other blankets")[1]
    assert "planned, but no results" in _row(blankets, "| teal |")  # planned, folder never written
    assert f"The RGB-trained grasp network (the paper's 86 ± 8 % on Y&B and teal) was {NOT_RUN}" in md
    assert NOT_RUN in _row(md, "| Fetch | all three | net |")


def test_means_tests_and_verdicts(made):
    md = made[3]
    learned = _row(md, "| HSR | learned | net |")
    assert "**93.0 ± 1.8 %**" in learned
    assert "within the paper's error (0.0 pp; its std 7.0 pp)" in learned
    analytic = _row(md, "| HSR | analytic | net |")
    assert "**70.0 ± 3.8 %**" in analytic
    assert "differs by −15.0 pp (1.9 × the paper's std); the paper's value is outside our 95 % CI" in analytic
    oracle = _row(md, "| HSR | oracle (paper: human) | net |")
    assert "5 (1 unmeasured)" in oracle and "**96.2 ± 1.9 %**" in oracle
    # the paper's Mann-Whitney test, on the same data through scipy
    p = sps.mannwhitneyu(ANALYTIC, LEARNED, alternative="two-sided").pvalue
    row = _row(md, "| HSR | net | learned − analytic")
    assert f"| {p:.2g} (6, 6) |" in row and "3.4e-04" in row
    # the paired test on the same seeds: the project's Wilcoxon (experiments/paired_differences.py)
    d = [round(100 * (a - b), 9) for a, b in zip(LEARNED, ANALYTIC, strict=True)]
    assert f"{wilcoxon_p(d):.2g}" in row and f"+{np.mean(d):.1f} ± {np.std(d, ddof=1) / np.sqrt(6):.1f} pp" in row
    # the differences section names the measured cause where there is one, else "cause unknown"
    diff = md.split("## Where ours differs from the paper")[1]
    assert "HSR analytic, net check: end coverage" in diff
    assert "**Cause unknown.**" in diff
    blanket = _row(md, "| Y&B | 6 |")
    assert "**91.5 ± 2.4 %**" in blanket and "within the paper's error" in blanket


def test_learning_and_timing_numbers(made):
    md = made[3]
    px = _row(md, "grasp network, held-out error")
    assert "23.3 ± 9.9 px (median 22.5)" in px and "| 6 |" in px
    lo, hi = bootstrap_ci(np.array([10.0, 20.0, 30.0, 40.0, 15.0, 25.0]))
    assert f"[{lo:.1f}, {hi:.1f}]" in px
    assert "1/6" in _row(md, "no corner found")
    assert "0.80 ×" in _row(md, "training everything")
    assert "90.0 %" in _row(md, "success network accuracy")
    # robot time from the attempt records: grasps 18, 20, 16 s and the move 30 s on the HSR; wall from the ticks
    move = _row(md, "| HSR | moving to a side")
    assert "30.0 ± 0.0 s" in move and "| 24 |" in move and "0.10 ± 0.00 s (n 24)" in move
    grasp = _row(md, "| HSR | grasp execution")
    assert "18.0 ± 1.6 s" in grasp and "| 72 |" in grasp and "1.25 ± 0.00 s (n 72)" in grasp
    assert "0.020" in _row(md, "| HSR | grasp network pass")


def test_pngs_are_images_linked_from_the_doc(made):
    import matplotlib.image as mpimg

    out, doc, images, md = made
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {Path(x).name for x in links} == {"main_coverage.png", "blankets.png", "data_size.png"}
    for link in links:
        p = doc.parent / link
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100


def test_old_format_runs_still_report_times(made):
    md = made[3]
    fetch = _row(md, "| Fetch | oracle (paper: human) | image |")
    assert "**85.0 ± 5.0 %**" in fetch
    grasp = _row(md, "| Fetch | grasp execution")
    assert "90.0 ± 8.7 s" in grasp and "| 9 |" in grasp
    assert "25.0 ± 0.0 s" in _row(md, "| Fetch | moving to a side")
    assert "no wall times" in md


def test_old_format_forward_pass_and_wall(tmp_path):
    write_run(tmp_path / "r", "hsr", "learned", [0.9, 0.95], ms=30.0, old=True, wall_ticks=False)
    (tmp_path / "plan.json").write_text(json.dumps({"command": "c", "size": "quick", "seed": 0, "runs": {
        "main/hsr/learned/image": spec("r", "hsr", "learned", "image", n=2)}, "learning": {"evaluate": None}}))
    md = write_report(tmp_path, tmp_path / "doc.md", tmp_path / "img")
    assert "0.030 ± 0.000 s (wall, CPU)" in _row(md, "| HSR | grasp network pass")
    assert "Wall time per rollout, all runs: 3.9 ± 0.0 s over 2 rollouts" in md
    assert f"The network evaluation was {NOT_RUN}" in md and f"The blanket experiments were {NOT_RUN}" in md
    assert "The `net` variant (success network check) was not run in this reproduction" in md


def test_no_rollouts_and_an_evaluation_without_its_per_image_csv(tmp_path):
    write_evaluation(tmp_path / "ev", [10.0, 30.0], [None, 100.0])
    (tmp_path / "ev/per_image.csv").unlink()
    (tmp_path / "plan.json").write_text(json.dumps({"command": "c", "runs": {}, "learning": {"evaluate": "ev"}}))
    md = write_report(tmp_path, tmp_path / "doc.md", tmp_path / "img")
    assert f"The main result was {NOT_RUN}" in md and f"Timing: no rollouts, {NOT_RUN}" in md
    row = _row(md, "grasp network, held-out error")
    assert "20.0 ± 10.0 px" in row and "not available (no per_image.csv)" in row


def test_tick_phases_skip_the_first_move_and_start_after_what_ended():
    _, _, lines = fabricate_rollout(0, 0, "hsr", "oracle", "white", 0.4, 0.9,
                                    {"bottom": [18.0, 20.0], "top": [16.0]}, 31.0, grasp_wall=1.5, move_wall=0.2)
    ph = tick_phases(lines)
    assert ph["wall"]["grasp"] == pytest.approx([1.5, 1.5, 1.5]) and ph["wall"]["move"] == pytest.approx([0.2])
    rec, _, _ = fabricate_rollout(0, 0, "hsr", "oracle", "white", 0.4, 0.9, {"bottom": [18.0, 20.0], "top": [16.0]},
                                  31.0)
    assert record_phases([rec]) == {"move": [31.0], "grasp": [18.0, 20.0, 16.0]}


# -------------------------------------------------------------------------- the statistics alone


def test_estimate_handles_none_small_and_equal_samples():
    e = estimate([0.5, None, 0.7, float("nan")])
    assert (e.n, e.missing, e.mean) == (2, 2, pytest.approx(0.6)) and e.has_ci
    one = estimate([0.8])
    assert one.n == 1 and one.std is None and not one.has_ci
    same = estimate([0.9, 0.9, 0.9])
    assert (same.low, same.high, same.std) == (0.9, 0.9, 0.0)
    assert estimate([None, None]).mean is None and estimate([]).n == 0
    assert estimate([1, 2, 3, 4]).low == estimate([1, 2, 3, 4]).low          # seeded: the same interval
    assert counts_estimate(2, 10).mean == pytest.approx(0.2)


def test_mann_whitney_and_paired_edge_cases():
    assert mann_whitney([0.9, 0.9], [0.9]).p == 1.0
    assert mann_whitney([], [0.5]).p is None
    a, b = [0.1, 0.4, 0.35, 0.8], [0.9, 0.7, 0.95, 0.85, 0.6]
    assert mann_whitney(a, b).p == pytest.approx(sps.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    pr = paired_test({0: 0.9, 1: 0.8, 2: None, 3: 0.5}, {0: 0.8, 1: 0.8, 2: 0.7, 4: 0.1})
    assert (pr.n, pr.wins) == (2, 1) and pr.mean == pytest.approx(5.0)
    assert paired_test({0: 1.0}, {1: 1.0}).p is None


def test_wilcoxon_matches_the_projects_script():
    spec_ = importlib.util.spec_from_file_location("paired_differences", ROOT / "experiments/paired_differences.py")
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    for d in ([3.0, -1.0, 2.5, 4.0, 0.0, 7.0], [1.0, 1.0, -2.0, 3.0, 3.0], list(np.linspace(-3, 9, 60))):
        assert wilcoxon_p(d) == pytest.approx(mod.wilcoxon_p(d))


def test_verdict_texts():
    assert verdict(estimate([0.9, 0.92, 0.94]), 0.93, 0.07, scale=100, unit=" pp").text.startswith(
        "within the paper's error (−1.0 pp; its std 7.0 pp); the paper's value is inside our 95 % CI")
    v = verdict(0.70, 0.85, 0.08, scale=100, unit=" pp")
    assert v.text == "differs by −15.0 pp (1.9 × the paper's std)" and v.differs and v.k == pytest.approx(1.875)
    nospread = verdict(estimate([5.0, 6.0, 7.0]), 2.8)
    assert nospread.text.startswith("the paper gives no spread: ours − paper = +3.2") and nospread.differs
    assert verdict(None, 0.9, 0.1).text == "not measured"
    assert "no CI (n = 1)" in verdict(estimate([0.9]), 0.9, 0.1).text


def test_every_cause_names_a_source_that_exists():
    for c in paper.CAUSES:
        assert c.kind in ("measured", "by construction", "context")
        if "/" in c.source:
            assert (ROOT / c.source).is_file(), c.source
    assert paper.causes_for("coverage:oracle") and paper.causes_for("timing:grasp")[0].kind == "by construction"


def test_the_report_writes_its_figures_and_opens_with_the_headline(made):
    """Every figure the pages include comes from the figures file the report writes beside itself; the report's
    first screen is the headline table made from the same figures."""
    from bedtask.reproduce.figures import headline_table

    out, doc, _, md = made
    saved = json.loads((doc.parent / "figures" / "reproduction.json").read_text(encoding="utf-8"))
    assert saved["meta"]["made_by"] == "the report of `bedtask reproduce --out OUT --rollouts 6`"
    figs = saved["figures"]
    learned = figs["coverage.hsr.learned.net"]
    assert f"**{learned['text']}** {learned['ci']}" in _row(md, "| HSR | learned | net |")
    assert f"Wall time per rollout, all runs: {figs['wall_per_rollout']['text']} over" in md
    head = md[:md.index("## How it was made")]
    table = headline_table(figs)
    assert "\n".join(table) in head and len(head.splitlines()) <= 30
    assert any(line.startswith("| HSR, learned | 93 ± 7 % (n 24) |") for line in table)


# -------------------------------------------------------------------------- the pick-point error on unseen seeds

HELD_OUT_HEAD = "| grasp network, pixel error on held-out rollouts of its own collection |"
UNSEEN_HEAD = "| grasp network, pixel error on unseen seeds |"


def test_a_folder_without_the_unseen_evaluation_says_so_and_the_headline_leaves_its_row_out(made):
    """A reproduction made before the learning stage evaluated on unseen seeds (no ``unseen`` in its plan): the
    networks' section says that evaluation was not run, and the headline keeps the held-out row alone."""
    out, doc, _, md = made
    assert ("The evaluation on a test set from seeds no dataset of the networks used (`bedtask evaluate --frames "
            f"unseen`, the headline's pick-point error) was {NOT_RUN}:") in md.split("## The networks")[1]
    figs = json.loads((doc.parent / "figures" / "reproduction.json").read_text(encoding="utf-8"))["figures"]
    assert "pixel_error_unseen" not in figs and "pixel_error" in figs
    head = md[:md.index("## How it was made")]
    assert UNSEEN_HEAD not in head and "unseen" not in head
    assert any(line.startswith(HELD_OUT_HEAD) for line in head.splitlines())
    assert "error on unseen seeds" not in md


def test_the_unseen_evaluation_heads_the_pixel_errors(tmp_path):
    """With the evaluation on unseen seeds: its figure (judged against the paper's held-out 30 px), its row in
    the networks' table, and the headline's pick-point row, with the held-out one right after it; a plan whose
    unseen evaluation folder is missing says which file it lacks."""
    write_evaluation(tmp_path / "evaluate", [10.0, 20.0, 30.0, 40.0], [150.0, None, 180.0, 170.0])
    errors = [8.0, 12.0, 30.0, 90.0, 10.0]
    write_evaluation(tmp_path / "evaluate-unseen", errors, [None, None, None, None, 100.0])
    ev = json.loads((tmp_path / "evaluate-unseen/evaluation.json").read_text())
    ev.update(frames="unseen", command="bedtask evaluate --data du --models m --out eu --frames unseen",
              test_rollouts=2, test_frames=7)
    (tmp_path / "evaluate-unseen/evaluation.json").write_text(json.dumps(ev))
    unseen = {"data": "du", "frames": 6, "seed": 5000, "evaluate": "evaluate-unseen"}
    (tmp_path / "plan.json").write_text(json.dumps({"command": "c", "runs": {}, "learning": {
        "evaluate": "evaluate", "unseen": unseen}}))
    md = write_report(tmp_path, tmp_path / "doc.md", tmp_path / "img")
    figs = json.loads((tmp_path / "figures/doc.json").read_text(encoding="utf-8"))["figures"]
    fig = figs["pixel_error_unseen"]
    lo, hi = bootstrap_ci(np.array(errors))
    assert fig["text"] == "30.0 ± 31.0 px (median 12.0)" and fig["n"] == "5" and fig["paper"] == "30 px"
    assert fig["ci"] == f"[{lo:.1f}, {hi:.1f}]" and fig["verdict"].startswith("the paper gives no spread: ours − "
                                                                              "paper = 0.0 px")
    row = _row(md, "| grasp network, error on unseen seeds |")
    assert "30 px (Sec. 5.1, Fig. 7;" in row and "**" not in row and fig["text"] in row and fig["ci"] in row
    assert "7 frames of 2 rollouts collected from seed 5000 on" in md
    assert "`bedtask evaluate --data du --models m --out eu --frames unseen`" in md
    assert "test set from unseen seeds `du` (6 frames per robot, seeds from 5000)" in md
    head = [line for line in md[:md.index("## How it was made")].splitlines() if "grasp network, pixel error" in line]
    assert len(head) == 2 and head[0].startswith(UNSEEN_HEAD) and head[1].startswith(HELD_OUT_HEAD)
    assert f"**{fig['text']} {fig['ci']}**" in head[0]
    # the plan names the unseen evaluation but its folder is gone: the report says which file it lacks
    (tmp_path / "evaluate-unseen/evaluation.json").unlink()
    md = write_report(tmp_path, tmp_path / "doc.md", tmp_path / "img")
    assert f"unseen`, the headline's pick-point error) was {NOT_RUN} (no `evaluate-unseen/evaluation.json`)" in md
    assert UNSEEN_HEAD not in md
