"""Paired pick-point errors of two grasp networks evaluated on the same held-out frames.

    .venv/bin/python experiments/paired_errors.py runs/evaluate-v10 runs/evaluate-v6   # A then B

Two candidates of ``bedtask finetune --select-lr`` with the same validation rollouts are paired the same way
on those, after ``bedtask evaluate --frames validation`` of each (the held-out rollouts stay untouched).

Reads ``A/per_image.csv`` and ``B/per_image.csv`` (as written by ``bedtask evaluate``), matches the frames
by sample id and prints, for all of them, each robot and the frames after pull 0, 1, 2 and 3 or later,
both means, the mean ± standard error of ``error(A) - error(B)`` in pixels (negative: A is better), that
standard error again clustered by rollout (:func:`se_by_rollout`: a rollout's frames, a few pulls of one toss
apart, are not independent), on how many frames A was more than 20 px better and more than 20 px worse, and
the two-sided Wilcoxon signed-rank p (``paired_differences.wilcoxon_p``, which also treats frames as
independent).  Frames that only one evaluation has are counted and
left out; two evaluations with no frame in common are an error.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import statistics
import sys
from pathlib import Path

_spec = importlib.util.spec_from_file_location("paired_differences", Path(__file__).with_name("paired_differences.py"))
_pd = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_pd)

#: a frame's difference counts as a win or a loss beyond this many pixels
MARGIN_PX = 20.0


def load(folder: Path) -> dict[str, dict]:
    """``{sample id: {"robot", "pull", "error", "rollout"}}`` of ``folder/per_image.csv`` (frames with an
    error)."""
    path = folder / "per_image.csv"
    if not path.is_file():
        raise SystemExit(f"{path}: no such file (give the OUT folder of `bedtask evaluate`)")
    rows = {}
    with path.open(newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            if r.get("error_px") not in (None, ""):
                rows[r["sample"]] = {"robot": r["robot"], "pull": int(r["pull"]), "error": float(r["error_px"]),
                                     "rollout": r.get("rollout") or r["sample"]}
    return rows


def se_by_rollout(values: list[float], rollouts: list[str]) -> float:
    """The cluster-robust standard error of ``mean(values)``, clustered by rollout: the rollouts' summed
    deviations from the mean, with the ``R / (R - 1)`` correction (NaN with fewer than two rollouts)."""
    n = len(values)
    mean = statistics.fmean(values)
    sums: dict[str, float] = {}
    for v, r in zip(values, rollouts, strict=True):
        sums[r] = sums.get(r, 0.0) + v - mean
    k = len(sums)
    return math.sqrt(k / (k - 1) * sum(x * x for x in sums.values())) / n if k > 1 else math.nan


def groups(frames: dict[str, dict]) -> list[tuple[str, list[str]]]:
    """The rows of the table: all frames, each robot, then by pull (0, 1, 2, 3 or later)."""
    ids = sorted(frames)
    out = [("all", ids)]
    out += [(robot, [s for s in ids if frames[s]["robot"] == robot])
            for robot in sorted({frames[s]["robot"] for s in ids})]
    for name, keep in (("pull 0", lambda p: p == 0), ("pull 1", lambda p: p == 1), ("pull 2", lambda p: p == 2),
                       ("pulls 3+", lambda p: p >= 3)):
        out.append((name, [s for s in ids if keep(frames[s]["pull"])]))
    return [(name, g) for name, g in out if g]


def compare(a: dict[str, dict], b: dict[str, dict], ids: list[str]) -> dict:
    """Paired figures of ``a`` against ``b`` on the frames ``ids``."""
    d = [a[s]["error"] - b[s]["error"] for s in ids]
    n = len(d)
    return {"frames": n, "mean_a": statistics.fmean(a[s]["error"] for s in ids),
            "mean_b": statistics.fmean(b[s]["error"] for s in ids), "diff": statistics.fmean(d),
            "se": statistics.stdev(d) / math.sqrt(n) if n > 1 else math.nan,
            "se_rollout": se_by_rollout(d, [a[s]["rollout"] for s in ids]),
            "better": sum(x < -MARGIN_PX for x in d), "worse": sum(x > MARGIN_PX for x in d),
            "p": _pd.wilcoxon_p([round(x, 6) for x in d])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="evaluation folder of network A")
    ap.add_argument("b", type=Path, help="evaluation folder of network B, the reference")
    args = ap.parse_args(argv)
    a, b = load(args.a), load(args.b)
    common = {s: a[s] for s in a if s in b}
    if not common:
        print(f"{args.a} and {args.b} have no frame in common: they were not evaluated on the same held-out "
              "rollouts", file=sys.stderr)
        return 2
    only = len(a) - len(common), len(b) - len(common)
    if any(only):
        print(f"left out: {only[0]} frames only in {args.a}, {only[1]} only in {args.b}", file=sys.stderr)
    print(f"A = {args.a}, B = {args.b}; L2 pick-point error at 640 × 480, px")
    print(f"| frames | n | A | B | A − B (mean ± s.e.) | s.e. by rollout | A > {MARGIN_PX:g} px better "
          f"| A > {MARGIN_PX:g} px worse | Wilcoxon p |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, ids in groups(common):
        r = compare(a, b, ids)
        print(f"| {name} | {r['frames']} | {r['mean_a']:.1f} | {r['mean_b']:.1f} | {r['diff']:+.1f} ± {r['se']:.1f} "
              f"| {r['se_rollout']:.1f} | {r['better']} | {r['worse']} | {r['p']:.3g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
