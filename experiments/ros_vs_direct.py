"""The bed-making tree through ROS against the same seeds run directly: the table in docs/reference/robots.md.

    .venv/bin/python experiments/ros_vs_direct.py runs/ros-vs-direct [--write docs/reference/robots.md]

Reads ``DIR/<driver>-<strategy>/results.jsonl`` as ``benchmarks/ros_vs_direct.sh`` writes them (drivers
``hsr``/``sim-hsr``, ``fetch``/``sim-fetch``), matches rollouts by seed, and prints per robot and strategy the
mean end coverage of each path with its 95 % bootstrap interval (over rollouts, ``scipy.stats.bootstrap``),
the paired difference ROS - direct (mean ± standard error, two-sided Wilcoxon p), grasps, slips and wall time
per rollout; then per robot the difference over both strategies.  ``--write`` puts the table into the file
between its ``<!-- ros-vs-direct -->`` markers.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

import numpy as np
from paired_differences import paired
from scipy import stats

MARK = "<!-- ros-vs-direct -->"


def rows(folder: Path) -> dict[int, dict]:
    f = folder / "results.jsonl"
    if not f.is_file():
        return {}
    return {int(r["seed"]): r for r in (json.loads(x) for x in f.read_text().splitlines() if x.strip())}


def ci(x: list[float]) -> str:
    x = np.asarray(x, float)
    if len(x) < 2:
        return f"{100 * x.mean():.1f} %" if len(x) else "-"
    res = stats.bootstrap((x,), np.mean, confidence_level=0.95, n_resamples=10_000, method="percentile",
                          random_state=np.random.default_rng(0))
    lo, hi = res.confidence_interval
    return f"{100 * x.mean():.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def slips(recs: dict[int, dict]) -> float:
    n = [sum(a.get("failure_reason") == "grasp_slipped" for a in r["attempts"]) for r in recs.values()]
    return statistics.fmean(n) if n else float("nan")


def table(root: Path) -> str:
    out = ["| robot | strategy | rollouts | end coverage through ROS | end coverage direct | ROS − direct (paired) "
           "| grasps ROS / direct | slips ROS / direct | wall s / rollout ROS / direct |",
           "|---|---|---|---|---|---|---|---|---|"]
    summary = []
    for robot in ("hsr", "fetch"):
        pooled: list[float] = []
        for strategy in ("analytic", "learned"):
            ros, direct = rows(root / f"{robot}-{strategy}"), rows(root / f"sim-{robot}-{strategy}")
            seeds = sorted(set(ros) & set(direct))
            if not seeds:
                continue
            a = {s: ros[s]["coverage_end"] for s in seeds if ros[s]["coverage_end"] is not None}
            b = {s: direct[s]["coverage_end"] for s in seeds if direct[s]["coverage_end"] is not None}
            n, mean, se, _, p = paired(a, b)
            pooled += [100 * (a[s] - b[s]) for s in sorted(set(a) & set(b))]
            grasps = [statistics.fmean(r["grasps"] for r in d.values()) for d in (ros, direct)]
            wall = [statistics.fmean(r["wall_time"] for r in d.values()) for d in (ros, direct)]
            out.append(f"| {robot} | {strategy} | {n} | {ci(list(a.values()))} | {ci(list(b.values()))} "
                       f"| {mean:+.1f} ± {se:.1f} pp (p {p:.2f}) | {grasps[0]:.1f} / {grasps[1]:.1f} "
                       f"| {slips(ros):.1f} / {slips(direct):.1f} | {wall[0]:.0f} / {wall[1]:.0f} |")
        if pooled:
            se = statistics.stdev(pooled) / len(pooled) ** 0.5 if len(pooled) > 1 else float("nan")
            summary.append(f"- {robot}, both strategies: ROS − direct {statistics.fmean(pooled):+.1f} ± {se:.1f} pp "
                           f"over {len(pooled)} paired rollouts.")
    return "\n".join(out + [""] + summary)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--write", type=Path, help="a Markdown file to put the table in, between its markers")
    args = ap.parse_args(argv)
    text = table(args.root)
    print(text)
    if args.write:
        page = args.write.read_text()
        if page.count(MARK) != 2:
            print(f"error: {args.write} needs two {MARK} lines around the table", file=sys.stderr)
            return 2
        page = re.sub(f"{MARK}.*?{MARK}", lambda _: f"{MARK}\n{text}\n{MARK}", page, flags=re.S)
        args.write.write_text(page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
