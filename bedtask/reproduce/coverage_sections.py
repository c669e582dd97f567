"""The report's sections on how it was made and on coverage: the main result (with its significance tests),
the other blankets and the RGB-trained network."""

from __future__ import annotations

from pathlib import Path

from . import paper
from .document import NOT_RUN, ROOT, Difference, Report
from .formatting import (
    CHECK_NAME,
    CHECKS,
    ROBOT_NAME,
    duration,
    interval,
    is_number,
    mean_std,
    method_name,
    p_value,
    paper_value,
    sample_size,
    table,
)
from .plots import plot_main, plot_transfer
from .runs import relative_name
from .stats import CI_METHOD, N_RESAMPLES, estimate, mann_whitney, paired_test, significant, verdict


def section_method(rep: Report) -> None:
    """How the reproduction was made: the command, the runs, the learning stages, the wall times, the method."""
    plan = rep.plan
    rep.add("## How it was made", "",
            f"Command: `{plan.get('command') or 'bedtask reproduce'}`; size `{plan.get('size', '?')}`, "
            f"seed {plan.get('seed', '?')}.", "")
    rows = []
    for key, spec in sorted(plan.get("runs", {}).items()):
        run = rep.runs[key]
        done = len(run.records)
        rows.append([f"`{key}`", str(spec.get("robot", "—")), str(spec.get("strategy", "—")),
                     str(spec.get("check", "—")), paper.BLANKET_NAME.get(spec.get("blanket"), str(spec.get("blanket"))),
                     f"{done}/{spec.get('rollouts', '?')}", run.seeds(),
                     (f"`{spec.get('model')}`" if spec.get("model") else "shipped" if spec.get("strategy") == "learned"
                      else "—")])
    if rows:
        rep.add(*table(["experiment", "robot", "strategy", "check", "blanket", "rollouts done", "seeds",
                         "grasp network"], rows), "")
    else:
        rep.add("No rollouts were planned.", "")
    _learning_line(rep, plan.get("learning") or {})
    wall = plan.get("wall_s") or {}
    if wall:
        for k, v in wall.items():
            rep.figure(f"wall.{k}", duration(v))
        rep.figure("wall.total", duration(sum(v for v in wall.values() if is_number(v))))
        rep.add(*table(["stage", "wall time"], [[str(k), duration(v)] for k, v in wall.items()]
                        + [["total", duration(sum(v for v in wall.values() if is_number(v)))]]), "")
    bad = sum(r.bad_lines for r in rep.runs.values())
    rep.add("- **The oracle stands in for the paper's human supervisor**: it picks the simulator's true nearest "
            f"free corner ({rep.link('docs/reference/strategies.md')}); the paper's human clicked on the depth image.",
            "- `net` runs decide whether a side is covered with the success network, as the paper did for every "
            "method; `image` runs with the top-down image check (a side passes at 90 %).",
            "- The same seed tosses the same blanket for every strategy and both robots, so runs on the same "
            "seeds are compared pair by pair as well.",
            "- Coverage is the paper's top-down image metric; it agrees with the simulator's cloth mesh to within "
            f"2 percentage points ({rep.link('docs/reference/simulation.md')}).",
            "- What the rollouts did (`results.jsonl`) is the same on any machine and with any number of workers, "
            "except that learned runs vary slightly with the CPU (about ±1–2 pp). Robot time is simulated; wall "
            "times (`timing.jsonl`, the tick log) are this machine's.",
            f"- Intervals: 95 % {CI_METHOD} bootstrap of the mean over rollouts or frames ({N_RESAMPLES} "
            "resamples, seeded). A verdict is *within the paper's error* when our mean is within one of the "
            "paper's standard deviations of its mean; where the paper gives no spread, we say whether its value "
            "lies in our interval.")
    if bad:
        rep.add(f"- {bad} line(s) of the run files were not JSON (a torn last line?) and were skipped.")
    rep.add("", "To rerun it: the command above. To scale it: `--rollouts N` (rollouts per experiment), "
            "`--quick` (a small, fast version), `--workers N` (rollouts in parallel on this machine), "
            "`--ray-address ADDRESS` (spread over a Ray cluster).", "")


def _learning_line(rep: Report, learn: dict) -> None:
    """The learning stages' line of how the reproduction was made: the dataset, the evaluations, the RGB
    network."""
    if any(learn.get(k) for k in ("data", "evaluate", "rgb_model", "rgb_train")):
        bits = []
        if learn.get("data"):
            bits.append(f"dataset `{learn['data']}`" + (f" ({learn['frames']} frames)" if learn.get("frames") else ""))
        if learn.get("evaluate"):
            bits.append(f"evaluation in `{learn['evaluate']}`")
        unseen = learn.get("unseen") if isinstance(learn.get("unseen"), dict) else {}
        if unseen.get("evaluate"):
            bits.append(f"test set from unseen seeds `{unseen.get('data')}` ({unseen.get('frames')} frames per robot, "
                        f"seeds from {unseen.get('seed')}), its evaluation in `{unseen['evaluate']}`")
        if learn.get("rgb_model"):
            bits.append(f"RGB grasp network `{learn['rgb_model']}`"
                        + (f" (trained in `{learn['rgb_train']}`)" if learn.get("rgb_train") else ""))
        rep.add("Learning: " + "; ".join(bits) + ".", "")


def section_main(rep: Report) -> dict:
    """The main result (end coverage and grasps per method, robot and check) with its significance tests."""
    rep.add("## Main result: coverage on the white blanket (paper Sec. 5.3, Fig. 9)", "")
    keys = [f"main/{r}/{m}/{c}" for c in CHECKS for r in paper.ROBOTS for m in paper.METHODS]
    if not any(k in rep.runs for k in keys):
        rep.add(f"The main result was {NOT_RUN}.", "")
        return {}
    rep.add("End coverage of the bed top after both sides (at most 4 attempts per side). The paper's *human "
            "supervisor* row is compared with our `oracle`.", "")
    rows, grows, plotted, absent = [], [], {}, []
    for c in CHECKS:
        if not any(f"main/{r}/{m}/{c}" in rep.runs for r in paper.ROBOTS for m in paper.METHODS):
            absent.append(f"The `{c}` variant ({CHECK_NAME[c]} check) was {NOT_RUN}.")
            continue
        for r in paper.ROBOTS:
            if not any(f"main/{r}/{m}/{c}" in rep.runs for m in paper.METHODS):
                rows.append([ROBOT_NAME[r], "all three", c, NOT_RUN, "", "", "", ""])
                continue
            for m in paper.METHODS:
                key = f"main/{r}/{m}/{c}"
                run = rep.run(key)
                pv, gv = paper.COVERAGE[(r, m)], paper.GRASPS[(r, m)]
                label = f"{ROBOT_NAME[r]} {method_name(m)}, {c} check"
                if run is None:
                    rows.append([ROBOT_NAME[r], method_name(m), c, rep.missing(key), "", "", paper_value(pv), ""])
                    continue
                start, end = estimate(run.values("coverage_start")), estimate(run.values("coverage_end"))
                plotted[(r, m, c)] = (start, end)
                v = verdict(end, pv.mean, pv.std, scale=100, unit=" pp")
                text = rep.judge(v, f"coverage:{m}", f"{label}: end coverage", paper_value(pv), mean_std(end))
                rep.figure(f"coverage.{r}.{m}.{c}", mean_std(end), ci=interval(end), n=end.n, start=mean_std(start),
                           paper=paper_value(pv), verdict=text)
                rows.append([ROBOT_NAME[r], method_name(m), c, sample_size(end), mean_std(start),
                             f"**{mean_std(end)}** {interval(end)}", paper_value(pv), text])
                g = estimate(run.values("grasps"))
                gvd = verdict(g, gv.mean, gv.std, digits=1)
                gtext = rep.judge(gvd, f"grasps:{m}", f"{label}: grasps per rollout", paper_value(gv, 1, "", 1),
                                  mean_std(g, 1, "", 1))
                rep.figure(f"grasps.{r}.{m}.{c}", mean_std(g, 1, "", 1), ci=interval(g, 1, 1), n=g.n,
                           paper=paper_value(gv, 1, "", 1), verdict=gtext)
                grows.append([ROBOT_NAME[r], method_name(m), c, str(g.n),
                              f"{mean_std(g, 1, '', 1)} {interval(g, 1, 1)}", paper_value(gv, 1, "", 1), gtext])
    start_note = f"The start coverage has no paper figure: {paper.COVERAGE_START_NOTE}."
    rep.add(*table(["robot", "method", "check", "rollouts", "start", "end (95 % CI)", "paper, end", "verdict"],
                    rows), "", " ".join(absent + [start_note]), "")
    if plotted:
        plot_main(rep.images / "main_coverage.png", plotted)
        rep.add(rep.image("main_coverage.png", "End coverage per method with 95 % bootstrap intervals, and the "
                          "paper's mean ± std"), "")
    if grows:
        rep.add("Grasps per rollout (Sec. 5.3.6; the paper gives means only):", "",
                *table(["robot", "method", "check", "rollouts", "grasps (95 % CI)", "paper", "verdict"], grows), "")
    _significance(rep)
    return plotted


def _significance(rep: Report) -> None:
    rows = []
    for c in CHECKS:
        for r in paper.ROBOTS:
            for a, b in (("analytic", "learned"), ("learned", "oracle")):
                ra, rb = rep.run(f"main/{r}/{a}/{c}"), rep.run(f"main/{r}/{b}/{c}")
                if ra is None or rb is None:
                    continue
                pv = paper.MANN_WHITNEY.get((r, a, b))
                mw = mann_whitney(ra.values("coverage_end"), rb.values("coverage_end"))
                same = "—"
                if pv is not None and mw.p is not None:
                    agree = significant(pv.mean) == significant(mw.p)
                    same = "yes" if agree else "**no**"
                    if not agree:
                        rep.diffs.append(Difference(
                            f"mann_whitney:{a}-{b}",
                            f"{ROBOT_NAME[r]} {a} vs {method_name(b)}, {c} check: Mann-Whitney p",
                            p_value(pv.mean), p_value(mw.p), "the paper's conclusion at p < 0.05 does not hold here"
                            if significant(pv.mean) else "significant here, not in the paper"))
                # paired: learned minus the other, on the same seeds
                hi, lo = (rb, ra) if a == "analytic" else (ra, rb)
                pr = paired_test(hi.by_seed("coverage_end"), lo.by_seed("coverage_end"))
                diff = "—" if pr.mean is None else (f"{pr.mean:+.1f}" + (f" ± {pr.se:.1f}" if pr.se is not None
                                                                       else "")).replace("-", "−")
                rows.append([ROBOT_NAME[r], c, f"learned − {method_name(lo.strategy or '')}",
                             p_value(pv.mean) if pv else "—", f"{p_value(mw.p)} ({mw.n_a}, {mw.n_b})", same,
                             f"{diff} pp", f"{pr.wins}/{pr.n}", p_value(pr.p)])
    if not rows:
        return
    rep.add("Significance (end coverage). The paper used the two-sided Mann-Whitney U test (HSR only); beside it, "
            "the paired test on the same seeds: mean ± standard error of the per-seed difference, the seeds on "
            "which learned was higher, and the two-sided Wilcoxon signed-rank p.", "",
            *table(["robot", "check", "comparison", "paper p", "ours p (n, n)", "same conclusion at 0.05",
                   "paired difference", "learned higher on", "Wilcoxon p"], rows), "")


def section_transfer(rep: Report) -> dict:
    """The other blankets: the depth network, the tests between blankets, and the RGB network."""
    rep.add("## Other blankets (paper Sec. 5.3.7–5.3.8, Fig. 11)", "")
    tkeys = [f"transfer/hsr/{b}" for b in ("yb", "teal")]
    rkeys = [f"rgb/hsr/{b}" for b in paper.BLANKETS]
    if not any(k in rep.runs for k in tkeys + rkeys):
        rep.add(f"The blanket experiments were {NOT_RUN}.", "")
        return {}
    check = next((rep.runs[k].spec.get("check") for k in tkeys if k in rep.runs), None) or "net"
    depth_keys = {"white": f"main/hsr/learned/{check}", "yb": tkeys[0], "teal": tkeys[1]}
    plotted: dict = {}
    rep.add(f"The shipped depth grasp network (trained on the white blanket) on the HSR, `{check}` check; the "
            f"white row is the main result's `{depth_keys['white']}`.", "")
    rows, depth_runs = [], {}
    for b in paper.BLANKETS:
        pv = paper.TRANSFER[b]
        run = rep.run(depth_keys[b]) if depth_keys[b] in rep.runs else None
        if run is None:
            rows.append([paper.BLANKET_NAME[b], rep.missing(depth_keys[b]), "", paper_value(pv), ""])
            continue
        depth_runs[b] = run
        e = estimate(run.values("coverage_end"))
        plotted[("depth", b)] = e
        v = verdict(e, pv.mean, pv.std, scale=100, unit=" pp")
        text = rep.judge(v, f"transfer:{b}", f"depth network on the {paper.BLANKET_NAME[b]} blanket",
                         paper_value(pv), mean_std(e))
        rep.figure(f"transfer.{b}", mean_std(e), ci=interval(e), n=e.n, paper=paper_value(pv), verdict=text)
        rows.append([paper.BLANKET_NAME[b], sample_size(e), f"**{mean_std(e)}** {interval(e)}", paper_value(pv),
                     text])
    rep.add(*table(["blanket", "rollouts", "end coverage (95 % CI)", "paper", "verdict"], rows), "")
    mrows = []
    for (a, b), pv in paper.TRANSFER_MANN_WHITNEY.items():
        if a in depth_runs and b in depth_runs:
            mw = mann_whitney(depth_runs[a].values("coverage_end"), depth_runs[b].values("coverage_end"))
            agree = significant(pv.mean) == significant(mw.p) if mw.p is not None else None
            if agree is False:
                rep.diffs.append(Difference(
                    "transfer_mw", f"{paper.BLANKET_NAME[a]} vs {paper.BLANKET_NAME[b]}: Mann-Whitney p",
                    p_value(pv.mean), p_value(mw.p), "significant here, not in the paper"))
            mrows.append([f"{paper.BLANKET_NAME[a]} vs {paper.BLANKET_NAME[b]}", p_value(pv.mean),
                          f"{p_value(mw.p)} ({mw.n_a}, {mw.n_b})",
                          "—" if agree is None else "yes" if agree else "**no**"])
    if mrows:
        rep.add("Mann-Whitney U between blankets (the paper found no significant difference):", "",
                *table(["blankets", "paper p", "ours p (n, n)", "same conclusion at 0.05"], mrows), "")
    if not any(k in rep.runs for k in rkeys):
        rep.add(f"The RGB-trained grasp network (the paper's 86 ± 8 % on Y&B and teal) was {NOT_RUN}.", "")
    else:
        rep.add("The RGB-trained grasp network on the HSR (the paper reports it on Y&B and teal only). "
                + _rgb_training(rep), "")
        _rgb_table(rep, depth_runs, plotted)
    if plotted:
        plot_transfer(rep.images / "blankets.png", plotted)
        rep.add(rep.image("blankets.png", "End coverage per blanket, depth and RGB networks, with the paper's "
                          "mean ± std"), "")
    return plotted


#: settings that do not make two grasp networks trained differently (the input is the point of the comparison)
_SAME_RECIPE_IGNORES = ("threads", "input")


def _checkpoint(path: Path) -> dict | None:
    """A grasp checkpoint's record (no weights needed), or None where it cannot be read."""
    try:
        import torch

        rec = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - a missing torch or an unreadable file: the report says less, not fails
        return None
    return rec if isinstance(rec, dict) else None


def _rgb_training(rep: Report) -> str:
    """One sentence: how the RGB network was trained, next to the depth network it is compared with."""
    learn = rep.plan.get("learning") or {}
    rel = learn.get("rgb_model")
    if not rel:
        return ""
    rgb_path = next((p for p in (Path(rel), rep.out / rel, rep.out / "rgb-train" / "grasp.pt") if p.is_file()),
                    Path(rel))
    depth_path = (rep.out / "depth-train" / "grasp.pt" if learn.get("evaluated") == "trained"
                  else ROOT / "bedtask" / "models" / "grasp.pt")
    rgb, depth = _checkpoint(rgb_path), _checkpoint(depth_path)
    if rgb is None or depth is None:
        return f"Its training could not be compared with the depth network's (`{relative_name(rgb_path, rep.out)}`)."

    def rollouts(rec: dict) -> int:
        split = rec.get("split") or {}
        return len(split.get("train") or []) + len(split.get("test") or [])

    a, b = dict(rgb.get("config") or {}), dict(depth.get("config") or {})
    differ = sorted(k for k in set(a) | set(b) if k not in _SAME_RECIPE_IGNORES and a.get(k) != b.get(k))
    recipe = ("with the same training settings as the depth network" if not differ
              else "with training settings that differ from the depth network's in " + ", ".join(differ))
    return (f"It was trained {recipe}, on a dataset of {rollouts(rgb)} rollouts (the depth network: "
            f"{rollouts(depth)}).")


def _rgb_table(rep: Report, depth_runs: dict, plotted: dict) -> None:
    rows = []
    for b in paper.BLANKETS:
        pv = paper.RGB.get(b)
        key = f"rgb/hsr/{b}"
        run = rep.run(key)
        if run is None:
            rows.append([paper.BLANKET_NAME[b], rep.missing(key), "", paper_value(pv), "", ""])
            continue
        e = estimate(run.values("coverage_end"))
        plotted[("rgb", b)] = e
        text = "no paper figure"
        if pv is not None:
            text = rep.judge(verdict(e, pv.mean, pv.std, scale=100, unit=" pp"), f"rgb:{b}",
                             f"RGB network on the {paper.BLANKET_NAME[b]} blanket", paper_value(pv), mean_std(e))
        rep.figure(f"rgb.{b}", mean_std(e), ci=interval(e), n=e.n, paper=paper_value(pv), verdict=text)
        vs = "—"
        if b in depth_runs:
            mw = mann_whitney(depth_runs[b].values("coverage_end"), run.values("coverage_end"))
            vs = p_value(mw.p)
        rows.append([paper.BLANKET_NAME[b], sample_size(e), f"**{mean_std(e)}** {interval(e)}", paper_value(pv), text,
                     vs])
    rep.add(*table(["blanket", "rollouts", "end coverage (95 % CI)", "paper", "verdict",
                     "depth vs RGB, Mann-Whitney p"], rows), "")

