"""The lookahead supervisor against the oracle and the analytic baseline on both simulated robots, on the same
unseen seeds (issue #36 item 4).

    nice -n 19 .venv/bin/python experiments/lookahead.py runs/lookahead --rollouts 12 --k 4
    .venv/bin/python experiments/lookahead.py runs/lookahead --rollouts 12 --k 4 --analyse-only

Runs ``trees/bed_making.yaml`` with ``bedtask run`` (one process, ``--workers 1``) for each robot (``sim-hsr``,
``sim-fetch``) and strategy (``lookahead`` with ``k`` candidates, ``oracle``, ``analytic``) on seeds ``--seed`` ..
``--seed + rollouts - 1`` (default 10000: no dataset's), in rounds of ``--chunk`` rollouts (one folder per
robot, strategy and round: ``DIR/<robot>-<strategy>/seed<first>``), every cell a round at a time, so a
measurement stopped early leaves every cell with about as many rollouts; a round already there is resumed.
Then per robot and strategy: the mean end coverage (top-down image) and grasps per rollout, each with its 95 %
bootstrap interval over rollouts (``scipy.stats.bootstrap``, percentile), the mean wall time per rollout
(``timing.jsonl``); lookahead against the oracle and against analytic on the seeds all three finished, a
two-sided Mann-Whitney U test of end coverage and of grasps; the paper's human supervisor beside them
(``docs/reference/figures/reproduction.json``).  Writes the figures as JSON (``--out``, default
``experiments/results/lookahead.json``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
from scipy import stats

from bedtask.reproduce.figures import write_figures

REPO = Path(__file__).resolve().parents[1]
TASK = REPO / "trees" / "bed_making.yaml"
ROBOTS = ("hsr", "fetch")
STRATEGIES = ("lookahead", "oracle", "analytic")
PAPER = REPO / "docs" / "reference" / "figures" / "reproduction.json"


def task_file(root: Path, k: int) -> Path:
    """The paper's task file with the lookahead's ``k`` (its other parameters at their defaults)."""
    text = TASK.read_text().replace("  strategy: oracle\n", f"  strategy: oracle\n  strategies:\n    lookahead: "
                                    f"{{k: {k}}}\n", 1)
    path = root / f"bed_making_k{k}.yaml"
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
    return path


def run_cell(task: Path, folder: Path, robot: str, strategy: str, seed: int, rollouts: int) -> None:
    """One round: ``bedtask run`` of ``rollouts`` rollouts from ``seed`` into ``folder`` (resumed if begun)."""
    from bedtask.cli import main

    args = ["run", str(task), "--driver", f"sim-{robot}", "--strategy", strategy, "--rollouts", str(rollouts),
            "--seed", str(seed), "--out", str(folder), "--quiet", "--workers", "1"]
    if (folder / "run.json").is_file():
        args.append("--resume")
    t0 = time.perf_counter()
    code = main(args)
    print(f"{robot:5s} {strategy:9s} seeds {seed}..{seed + rollouts - 1}: exit {code}, "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    if code != 0:
        raise SystemExit(f"bedtask {' '.join(args)} failed with exit status {code}")


def measure(root: Path, task: Path, seed: int, rollouts: int, chunk: int, deadline: float | None) -> None:
    for first in range(seed, seed + rollouts, chunk):
        n = min(chunk, seed + rollouts - first)
        for robot in ROBOTS:
            for strategy in STRATEGIES:
                if deadline is not None and time.time() > deadline:
                    print("deadline reached: stopping before the next round", flush=True)
                    return
                run_cell(task, root / f"{robot}-{strategy}" / f"seed{first}", robot, strategy, first, n)


def rows(cell: Path) -> dict[int, dict]:
    """Every finished rollout of a cell's rounds, by seed, with its wall time from ``timing.jsonl``."""
    out: dict[int, dict] = {}
    for folder in sorted(cell.glob("seed*")):
        res, tim = folder / "results.jsonl", folder / "timing.jsonl"
        walls = {}
        if tim.is_file():
            walls = {t["seed"]: t.get("wall_time") for t in map(json.loads, tim.read_text().splitlines()) if t}
        if res.is_file():
            for rec in map(json.loads, res.read_text().splitlines()):
                out[int(rec["seed"])] = {**rec, "wall_time": walls.get(rec["seed"])}
    return out


def interval(x: list[float]) -> list[float] | None:
    """The 95 % percentile-bootstrap interval of the mean of ``x``."""
    x = np.asarray(x, float)
    if len(x) < 2 or np.all(x == x[0]):
        return None if len(x) < 2 else [float(x[0]), float(x[0])]
    res = stats.bootstrap((x,), np.mean, confidence_level=0.95, n_resamples=10_000, method="percentile",
                          random_state=np.random.default_rng(0))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def paper_human() -> dict:
    """The paper's human supervisor (the reproduction's ``oracle`` cells give the paper's figure)."""
    try:
        figures = json.loads(PAPER.read_text())["figures"]
    except (OSError, KeyError, ValueError):
        return {}
    return {robot: {"coverage": figures.get(f"coverage.{robot}.oracle.image", {}).get("paper"),
                    "grasps": figures.get(f"grasps.{robot}.oracle.image", {}).get("paper")} for robot in ROBOTS}


def rank_test(a: list[float], b: list[float]) -> dict | None:
    if len(a) < 2 or len(b) < 2:
        return None
    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    return {"U": float(res.statistic), "p": float(res.pvalue)}


def chosen_sources(recs: list[dict]) -> dict[str, int]:
    """How often the lookahead took each source's candidate (oracle, analytic, sample), over its attempts."""
    out: dict[str, int] = {}
    for rec in recs:
        for a in rec["attempts"]:
            source = (a.get("strategy_info") or {}).get("source")
            if source:
                out[source] = out.get(source, 0) + 1
    return out


def analyse(root: Path, k: int) -> dict:
    figures: dict = {}
    for robot in ROBOTS:
        cells = {s: rows(root / f"{robot}-{s}") for s in STRATEGIES}
        seeds = sorted(set.intersection(*(set(c) for c in cells.values())))
        fig = {"seeds": [seeds[0], seeds[-1]] if seeds else None, "n": len(seeds)}
        for s in STRATEGIES:
            recs = [cells[s][x] for x in seeds]
            cov = [float(r["coverage_end"]) for r in recs]
            grasps = [float(r["grasps"]) for r in recs]
            walls = [float(r["wall_time"]) for r in recs if r.get("wall_time") is not None]
            fig[s] = {"coverage_end": statistics.fmean(cov) if cov else None, "coverage_ci": interval(cov),
                      "coverage_start": statistics.fmean(float(r["coverage_start"]) for r in recs) if recs else None,
                      "grasps": statistics.fmean(grasps) if grasps else None, "grasps_ci": interval(grasps),
                      "wall_s_per_rollout": statistics.fmean(walls) if walls else None,
                      "values": {"coverage_end": cov, "grasps": grasps}}
        fig["lookahead"]["chosen_source"] = chosen_sources([cells["lookahead"][x] for x in seeds])
        for other in ("oracle", "analytic"):
            fig[f"lookahead_vs_{other}"] = {
                "coverage_mann_whitney": rank_test(fig["lookahead"]["values"]["coverage_end"],
                                                   fig[other]["values"]["coverage_end"]),
                "grasps_mann_whitney": rank_test(fig["lookahead"]["values"]["grasps"], fig[other]["values"]["grasps"])}
        figures[robot] = fig
    return {"figures": figures, "paper_human": paper_human(),
            "meta": {"k": k, "candidates": "oracle, analytic, then random blanket pixels (the defaults)",
                     "dice": "off", "task": "trees/bed_making.yaml", "coverage": "end coverage, top-down image",
                     "interval": "95 % percentile bootstrap of the mean over rollouts (10 000 resamples)",
                     "test": "two-sided Mann-Whitney U, lookahead against each baseline on the same seeds"}}


def pct(x, ci) -> str:
    if x is None:
        return "-"
    return f"{100 * x:.1f} %" + (f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]" if ci else "")


def num(x, ci) -> str:
    if x is None:
        return "-"
    return f"{x:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")


def table(result: dict) -> str:
    lines = ["| robot | strategy | rollouts | end coverage [95 % CI] | grasps [95 % CI] | wall s / rollout "
             "| Mann-Whitney p vs lookahead (coverage / grasps) |", "|---|---|---|---|---|---|---|"]
    for robot, fig in result["figures"].items():
        for s in STRATEGIES:
            c = fig[s]
            test = fig.get(f"lookahead_vs_{s}")
            p = "-" if not test or not test["coverage_mann_whitney"] else (
                f"{test['coverage_mann_whitney']['p']:.3g} / {test['grasps_mann_whitney']['p']:.3g}")
            wall = "-" if c["wall_s_per_rollout"] is None else f"{c['wall_s_per_rollout']:.0f}"
            lines.append(f"| {robot} | {s} | {fig['n']} | {pct(c['coverage_end'], c['coverage_ci'])} "
                         f"| {num(c['grasps'], c['grasps_ci'])} | {wall} | {p} |")
        human = result["paper_human"].get(robot) or {}
        lines.append(f"| {robot} | paper's human | | {human.get('coverage', '-')} | {human.get('grasps', '-')} | | |")
    return "\n".join(lines) + "\n"


def page_figures(result: dict) -> dict[str, dict]:
    """The figures docs/reference/ includes (``docs/reference/figures/lookahead.json``): the table, and per robot
    and strategy its end coverage and grasps."""
    out = {"table": {"text": "\n" + table(result)}}
    for robot, fig in result["figures"].items():
        for s in STRATEGIES:
            c = fig[s]
            out[f"{robot}.{s}"] = {"text": f"{pct(c['coverage_end'], c['coverage_ci'])} with "
                                           f"{num(c['grasps'], c['grasps_ci'])} grasps", "n": str(fig["n"])}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", type=Path, help="folder of the runs")
    ap.add_argument("--rollouts", type=int, default=12, help="rollouts per robot and strategy")
    ap.add_argument("--seed", type=int, default=10000, help="the first seed (default: 10000, no dataset's)")
    ap.add_argument("--k", type=int, default=4, help="the lookahead's candidates per attempt")
    ap.add_argument("--chunk", type=int, default=4, help="rollouts per round")
    ap.add_argument("--stop-at", type=float, default=None, help="start no round after this Unix time")
    ap.add_argument("--analyse-only", action="store_true", help="only read the runs there and write the figures")
    ap.add_argument("--out", type=Path, default=REPO / "experiments" / "results" / "lookahead.json")
    ap.add_argument("--figures", type=Path, default=REPO / "docs" / "reference" / "figures" / "lookahead.json",
                    help="the figures file the docs include (written beside --out)")
    ap.add_argument("--from-results", action="store_true",
                    help="only rewrite --figures from the results file --out (no runs needed)")
    args = ap.parse_args(argv)
    if args.from_results:
        result = json.loads(args.out.read_text())
        write_figures(args.figures, page_figures(result), {"made_by": result["meta"]["made_by"],
                                                            "results": str(args.out.relative_to(REPO))})
        print(table(result), end="")
        print(f"figures: {args.figures}")
        return 0
    args.root.mkdir(parents=True, exist_ok=True)
    task = task_file(args.root, args.k)
    if not args.analyse_only:
        measure(args.root, task, args.seed, args.rollouts, args.chunk, args.stop_at)
    result = analyse(args.root, args.k)
    result["meta"]["made_by"] = (f"nice -n 19 python experiments/lookahead.py {args.root} --rollouts {args.rollouts} "
                                 f"--seed {args.seed} --k {args.k} --chunk {args.chunk}"
                                 + (" --stop-at T (no round started after T)" if args.stop_at else "")
                                 + "; each robot's n: the seeds all three strategies finished")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    write_figures(args.figures, page_figures(result), {"made_by": result["meta"]["made_by"],
                                                        "results": str(args.out.relative_to(REPO))})
    print(table(result), end="")
    print(f"figures: {args.out}, {args.figures}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
