"""Paired differences of end coverage between strategies run on the same seeds.

    .venv/bin/python benchmarks/paired_differences.py runs/compare            # every robot, every pair
    .venv/bin/python benchmarks/paired_differences.py runs/compare --pairs oracle:analytic learned:oracle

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


#: up to this many non-zero differences :func:`wilcoxon_p` is exact; above, the normal approximation
EXACT_MAX = 50


def wilcoxon_p(d: list[float]) -> float:
    """Two-sided p-value of the Wilcoxon signed-rank test of the differences ``d`` (zeros dropped, tied
    magnitudes given their mean rank): exact, by counting every sign assignment's rank sum, for at most
    :data:`EXACT_MAX` differences; above, the normal approximation with the tie and continuity corrections
    (the 345 frames of a pick-point evaluation)."""
    d = [x for x in d if x != 0]
    n = len(d)
    if n == 0:
        return 1.0
    order = sorted(range(n), key=lambda i: abs(d[i]))
    ranks2 = [0] * n  # twice the (mean) rank, an integer
    i = 0
    while i < n:
        j = i
        while j + 1 < n and abs(d[order[j + 1]]) == abs(d[order[i]]):
            j += 1
        for k in range(i, j + 1):
            ranks2[order[k]] = i + j + 2
        i = j + 1
    w = sum(r for r, x in zip(ranks2, d, strict=True) if x > 0)
    if n > EXACT_MAX:
        mean = n * (n + 1) / 4
        tie_counts = {}
        for r in ranks2:
            tie_counts[r] = tie_counts.get(r, 0) + 1
        var = n * (n + 1) * (2 * n + 1) / 24 - sum(t ** 3 - t for t in tie_counts.values()) / 48
        z = max(0.0, abs(w / 2 - mean) - 0.5) / math.sqrt(var)
        return min(1.0, math.erfc(z / math.sqrt(2)))
    total = sum(ranks2)
    counts = [0] * (total + 1)  # counts[s]: sign assignments whose positive ranks sum to s (doubled)
    counts[0] = 1
    for r in ranks2:
        for s_ in range(total, r - 1, -1):
            counts[s_] += counts[s_ - r]
    lo = min(w, total - w)
    tail = sum(counts[: lo + 1])
    return min(1.0, 2.0 * tail / 2 ** n)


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
