"""Pick-point errors of one grasp network pooled over several evaluations, frame by frame.

    .venv/bin/python experiments/pooled_errors.py runs/evaluate-v11 runs/evaluate-test

For a network evaluated on more than one set of frames it never trained on, was validated on or was chosen
on, for instance its held-out rollouts (``bedtask evaluate``) and a test set collected apart
(``bedtask evaluate --frames unseen``): every frame weighs the same, wherever it comes from.

Reads each ``FOLDER/per_image.csv`` and prints, for each folder and for all of them pooled, the frames, the
mean L2 error ± its standard error, the standard error by rollout, the standard deviation, the median, and
the fractions within 20 px and more than 50 px off; then the pooled frames by robot and by pull (0, 1, 2,
3 or later).  The frames of one rollout are not independent (the same toss, a few pulls apart), so the
standard error by rollout (cluster-robust: the rollouts' summed deviations from the mean, with the
``R / (R - 1)`` correction) is the honest one; the plain one treats every frame as independent.  A frame (sample id)
in two folders is an error: it would be counted twice.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import sys
from pathlib import Path

_spec = importlib.util.spec_from_file_location("paired_errors", Path(__file__).with_name("paired_errors.py"))
_pe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_pe)


def summary(errors: list[float], rollouts: list[str] | None = None) -> dict:
    """n, mean, standard error, standard error by rollout (``se_rollout``, when ``rollouts`` gives each
    error's), std, median, within 20 px, over 50 px of ``errors``."""
    n = len(errors)
    mean = statistics.fmean(errors)
    out = {"frames": n, "mean": mean, "se": statistics.stdev(errors) / math.sqrt(n) if n > 1 else math.nan,
           "se_rollout": math.nan, "std": statistics.pstdev(errors), "median": statistics.median(errors),
           "within_20px": sum(e <= 20 for e in errors) / n, "over_50px": sum(e > 50 for e in errors) / n}
    if rollouts is not None:
        out["se_rollout"] = _pe.se_by_rollout(errors, rollouts)
    return out


def pool(folders: list[Path]) -> tuple[dict[str, dict], list[tuple[str, dict[str, dict]]]]:
    """All frames of ``folders`` (``{sample id: row}``) and each folder's; SystemExit on a frame in two."""
    pooled: dict[str, dict] = {}
    parts = []
    for folder in folders:
        rows = _pe.load(folder)
        twice = sorted(set(rows) & set(pooled))
        if twice:
            raise SystemExit(f"{folder}: {len(twice)} of its frames ({', '.join(twice[:3])}) are in an earlier "
                             "folder too; pooling would count them twice")
        pooled.update(rows)
        parts.append((str(folder), rows))
    return pooled, parts


def _line(name: str, s: dict) -> str:
    return (f"| {name} | {s['frames']} | {s['mean']:.1f} ± {s['se']:.1f} | {s['se_rollout']:.1f} | {s['std']:.1f} "
            f"| {s['median']:.1f} "
            f"| {100 * s['within_20px']:.0f} % | {100 * s['over_50px']:.0f} % |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", type=Path, nargs="+", help="evaluation folders of the same network")
    args = ap.parse_args(argv)
    pooled, parts = pool(args.folders)
    if not pooled:
        print("no frame with an error in these folders", file=sys.stderr)
        return 2
    print("L2 pick-point error at 640 × 480, px")
    print("| frames | n | mean ± s.e. | s.e. by rollout | std | median | within 20 px | over 50 px |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rows in parts:
        if rows:
            print(_line(name, summary([r["error"] for r in rows.values()], [r["rollout"] for r in rows.values()])))
    for name, ids in _pe.groups(pooled):
        print(_line(f"pooled, {name}", summary([pooled[s]["error"] for s in ids],
                                               [pooled[s]["rollout"] for s in ids])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
