"""The strategy comparison as a picture: end coverage per strategy and robot, with 95 % bootstrap confidence
intervals over rollouts, the start coverage and the paper's figures beside it.

    python experiments/plot_comparison.py runs/compare docs/images/comparison.png

Reads the run folders ``ROBOT-STRATEGY`` that ``benchmarks/compare_strategies.sh`` writes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

STRATEGIES = ("oracle", "learned", "analytic", "harris", "random")
ROBOTS = ("hsr", "fetch")
#: The paper's end coverage on the white blanket (human supervisor, learned network, analytic baseline).
PAPER = {"hsr": {"oracle": 0.96, "learned": 0.93, "analytic": 0.85},
         "fetch": {"oracle": 0.93, "learned": 0.90, "analytic": 0.81}}


def bootstrap_ci(x: np.ndarray, n: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile bootstrap interval of the mean of ``x``."""
    rng = np.random.default_rng(seed)
    means = rng.choice(x, size=(n, len(x)), replace=True).mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def coverages(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    recs = [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines() if line.strip()]
    return (np.array([r["coverage_start"] for r in recs], float), np.array([r["coverage_end"] for r in recs], float))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, help="the folder of ROBOT-STRATEGY run folders")
    p.add_argument("out", type=Path, help="the PNG to write")
    args = p.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ROBOTS), figsize=(10, 4), sharey=True)
    for ax, robot in zip(axes, ROBOTS, strict=True):
        names, means, lo, hi, starts = [], [], [], [], []
        for s in STRATEGIES:
            folder = args.runs / f"{robot}-{s}"
            if not (folder / "results.jsonl").is_file():
                continue
            start, end = coverages(folder)
            a, b = bootstrap_ci(end)
            names.append(s)
            means.append(end.mean())
            lo.append(end.mean() - a)
            hi.append(b - end.mean())
            starts.append(start.mean())
            print(f"{robot:6s} {s:9s} n={len(end):3d} end {100 * end.mean():5.1f} % "
                  f"(95 % CI {100 * a:5.1f}-{100 * b:5.1f}), start {100 * start.mean():5.1f} %")
        x = np.arange(len(names))
        ax.bar(x, 100 * np.array(means), yerr=100 * np.array([lo, hi]), capsize=4, color="#4c72b0",
               label="simulation, end (95 % CI)")
        ax.axhline(100 * np.mean(starts), color="grey", ls="--", lw=1, label="simulation, start")
        for i, s in enumerate(names):
            if s in PAPER[robot]:
                label = "paper (its human supervisor at oracle)" if i == 0 else None
                ax.plot(i, 100 * PAPER[robot][s], "r_", ms=18, mew=2, label=label)
        ax.set_xticks(x, names)
        ax.set_title(f"{robot.upper()}, white blanket")
        ax.set_ylim(0, 100)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("coverage of the bed top (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[-1].legend(handles, labels, loc="lower right", fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
