"""Paired differences of end coverage between strategies run on the same seeds.

    .venv/bin/python experiments/paired_differences.py runs/compare            # every robot, every pair
    .venv/bin/python experiments/paired_differences.py runs/compare --pairs oracle:analytic learned:oracle

Reads ``DIR/<robot>-<strategy>/results.jsonl`` (as written by ``benchmarks/compare_strategies.sh``),
matches rollouts by seed, and prints, per robot and pair ``A:B``, the mean ± standard error of
``coverage_end(A) - coverage_end(B)`` in percentage points, on how many seeds A was better, and the
two-sided exact p-value of the Wilcoxon signed-rank test (seeds with no difference dropped).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

from bedtask.reproduce.stats import ENUMERATE_MAX, EXACT_MAX, wilcoxon_p  # noqa: F401 - used by the scripts beside it

DEFAULT_PAIRS = ("oracle:analytic", "oracle:harris", "oracle:random", "analytic:random",
                 "learned:analytic", "learned:oracle", "learned:random")


def load(root: Path) -> dict[tuple[str, str], dict[int, float]]:
    """``{(robot, strategy): {seed: coverage_end}}`` for every ``robot-strategy`` folder under ``root``."""
    runs: dict[tuple[str, str], dict[int, float]] = {}
    for d in sorted(p for p in root.iterdir() if p.is_dir() and "-" in p.name):
        f = d / "results.jsonl"
        if not f.is_file():
            continue
        robot, strategy = d.name.split("-", 1)
        rows = [json.loads(line) for line in f.read_text(encoding="utf-8").splitlines() if line.strip()]
        runs[(robot, strategy)] = {int(r["seed"]): float(r["coverage_end"]) for r in rows
                                   if r.get("coverage_end") is not None}
    return runs


def paired(a: dict[int, float], b: dict[int, float]) -> tuple[int, float, float, int, float]:
    """``(n, mean, standard error, seeds where a > b, Wilcoxon p)`` of ``a - b`` in percentage points,
    on the seeds both have."""
    seeds = sorted(set(a) & set(b))
    d = [round(100.0 * (a[s] - b[s]), 9) for s in seeds]  # rounded: equal differences tie exactly
    n = len(d)
    if n == 0:
        return 0, math.nan, math.nan, 0, math.nan
    se = statistics.stdev(d) / math.sqrt(n) if n > 1 else math.nan
    return n, statistics.fmean(d), se, sum(x > 0 for x in d), wilcoxon_p(d)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--pairs", nargs="+", default=list(DEFAULT_PAIRS),
                    help="A:B strategy pairs (strategy names may contain '-')")
    args = ap.parse_args(argv)
    if not args.root.is_dir():
        print(f"{args.root}: no such folder", file=sys.stderr)
        return 2
    runs = load(args.root)
    robots = sorted({r for r, _ in runs})
    print("| robot | pair | seeds | mean ± s.e. (pp) | A better on | Wilcoxon p |")
    print("|---|---|---|---|---|---|")
    for robot in robots:
        for pair in args.pairs:
            a, sep, b = pair.partition(":")
            if not sep:
                print(f"pair {pair!r}: write it as A:B", file=sys.stderr)
                return 2
            if (robot, a) not in runs or (robot, b) not in runs:
                continue
            n, mean, se, wins, p = paired(runs[(robot, a)], runs[(robot, b)])
            print(f"| {robot} | {a} − {b} | {n} | {mean:+.1f} ± {se:.1f} | {wins}/{n} | {p:.3g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
