"""Two trainings' cross-validation winners compared fold by fold (paired), from their CV tables alone.

    .venv/bin/python experiments/paired_cv.py runs/train-v11s bedtask/models/success.pt --kind success   # A then B

Each of A and B is the OUT folder of ``bedtask train`` (its ``train.json``) or a checkpoint it wrote (whose
record keeps the same table).  For ``--kind`` (``success``: accuracy, higher is better; ``grasp``: px, lower
is better) it prints every cross-validated setting of both (mean ± std over the folds), each one's winner
(the setting ``bedtask train`` itself picks), and the winners' per-fold difference ``A - B``: its mean ±
standard error over the folds, in standard errors, and on how many folds A was better.  The folds are the
same only if both trainings split the same training rollouts with the same fold count and seed; anything
else is refused, since the pairing would then be meaningless.  No held-out figure is read, so a decision
can rest on this while the held-out rollouts stay untouched.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

#: whether a larger CV score is better, per network kind
HIGHER_IS_BETTER = {"success": True, "grasp": False}


def load(path: Path, kind: str) -> dict:
    """``{"cv": [...], "train": [rollouts], "folds": k, "seed": s}`` of a ``bedtask train`` folder or
    checkpoint."""
    if path.is_dir():
        file = path / "train.json"
        if not file.is_file():
            raise SystemExit(f"{file}: no such file (give the OUT folder of `bedtask train` or a checkpoint)")
        rec = json.loads(file.read_text(encoding="utf-8"))
        if kind not in rec:
            raise SystemExit(f"{file}: no {kind} network was trained there")
        cv = rec[kind]["cv"]
    elif path.is_file():
        from bedtask.learning.model import load_model

        rec = load_model(path).record
        if rec.get("kind") != kind:
            raise SystemExit(f"{path}: a {rec.get('kind')} checkpoint, not {kind}")
        cv = [c for c in rec["metrics"]["cv"] if c.get("kind", kind) == kind]
    else:
        raise SystemExit(f"{path}: no such file or folder")
    if not cv:
        raise SystemExit(f"{path}: no cross-validation table for {kind}")
    return {"cv": cv, "train": list(rec["split"]["train"]), "folds": int(rec["config"]["folds"]),
            "seed": int(rec["config"]["seed"])}


def compare(a: dict, b: dict, kind: str) -> dict:
    """The winners' per-fold ``A - B``: mean, standard error, in s.e., folds where A is better."""
    if (a["train"], a["folds"], a["seed"]) != (b["train"], b["folds"], b["seed"]):
        raise SystemExit("the two trainings' folds differ (training rollouts, fold count or seed): not paired")
    from bedtask.learning.train import best_setting  # the setting `bedtask train` itself picks

    wa, wb = best_setting(a["cv"], kind), best_setting(b["cv"], kind)
    d = [x - y for x, y in zip(wa["per_fold"], wb["per_fold"], strict=True)]
    mean, se = statistics.fmean(d), statistics.stdev(d) / math.sqrt(len(d))
    sign = 1 if HIGHER_IS_BETTER[kind] else -1
    return {"a": wa, "b": wb, "diff": mean, "se": se, "z": mean / se if se > 0 else math.nan,
            "a_better": sum(sign * x > 0 for x in d), "folds": len(d)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="training A: `bedtask train` OUT folder or checkpoint")
    ap.add_argument("b", type=Path, help="training B, the reference")
    ap.add_argument("--kind", choices=sorted(HIGHER_IS_BETTER), default="success")
    args = ap.parse_args(argv)
    a, b = load(args.a, args.kind), load(args.b, args.kind)
    unit = "accuracy" if args.kind == "success" else "px"
    for name, t in (("A", a), ("B", b)):
        for c in t["cv"]:
            print(f"{name} lr {c['lr']:g}, L2 {c['reg']:g}: {c['mean']:.4f} ± {c['std']:.4f} {unit}")
    r = compare(a, b, args.kind)
    better = "higher" if HIGHER_IS_BETTER[args.kind] else "lower"
    print(f"winners: A lr {r['a']['lr']:g}, L2 {r['a']['reg']:g} ({r['a']['mean']:.4f}); "
          f"B lr {r['b']['lr']:g}, L2 {r['b']['reg']:g} ({r['b']['mean']:.4f})")
    print(f"A - B over the {r['folds']} folds: {r['diff']:+.4f} ± {r['se']:.4f} ({r['z']:+.1f} s.e.; {better} is "
          f"better); A better on {r['a_better']} of {r['folds']} folds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
