"""How the fine-tuned grasp network's validation error depends on how many rollouts it fine-tunes on.

    .venv/bin/python experiments/finetune_data_size.py --fit-head runs/select-v9/fit-head.pt \\
        --data data/sim-v3 --fraction 0.5 --out runs/ft-size-0.5

Starts from the refitted head of a fine-tuning selection (``OUT/fit-head.pt`` of ``bedtask finetune
--select-lr``: the head on the selection's fit rollouts, the pre-trained extractor) and fine-tunes it, as
a selection candidate is (its checkpoint's configuration, ``--steps`` from ``--lr`` along a cosine), on a
random ``--fraction`` of each robot's fit rollouts only; then scores it on the selection's validation
rollouts, which no fraction ever trains on.  The head itself saw all the fit rollouts: this measures what
the *fine-tuning* gains from more data, the question before collecting more.  Writes ``OUT/result.json``
(the figures and the rollouts used) and ``OUT/grasp.pt``, and prints one table row.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from bedtask.learning.dataset import Dataset
from bedtask.learning.log import log_to_terminal  # noqa: E402
from bedtask.learning.model import load_model, save_model
from bedtask.learning.train import ImageBank, TrainConfig, evaluate_images, finetune, split_rollouts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit-head", required=True, type=Path, help="OUT/fit-head.pt of a fine-tuning selection")
    ap.add_argument("--data", required=True, type=Path, help="the dataset it was fitted on")
    ap.add_argument("--fraction", required=True, type=float, help="fraction of each robot's fit rollouts, (0, 1]")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0, help="which rollouts make the fraction")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    if not 0.0 < args.fraction <= 1.0:
        print(f"--fraction must be in (0, 1], got {args.fraction}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    head = load_model(args.fit_head, kind="grasp")
    rec = head.record
    if "fit_head_of" not in rec:
        print(f"{args.fit_head}: not the fit head of a fine-tuning selection", file=sys.stderr)
        return 2
    cfg = replace(TrainConfig.from_dict(rec["config"]), finetune_steps=args.steps, finetune_lr=args.lr,
                  threads=args.threads)
    cfg.validate()
    log_to_terminal()
    fit_r, val_r = rec["split"]["train"], rec["validation"]
    ds = Dataset.open(args.data)
    fit_ds = ds.filter(rollouts=fit_r, labelled=True)
    used = fit_r if args.fraction == 1.0 else split_rollouts(fit_ds, 1.0 - args.fraction, args.seed)[0]
    t0 = time.perf_counter()
    used_ds = fit_ds.filter(rollouts=used)
    bank = ImageBank.build(used_ds, head.prep, cfg.augment, cfg.seed)
    val_bank = ImageBank.build(ds.filter(rollouts=val_r, labelled=True), head.prep, False, cfg.seed)
    reg = float(rec.get("metrics", {}).get("best", {}).get("reg", 0.0))
    net = head.net
    curve = finetune(net, bank, val_bank, cfg, reg, val_name="validation")
    m = evaluate_images(net, val_bank, val_bank.rows(labelled=True))
    errors = m.pop("errors")
    result = {"fit_head": str(args.fit_head), "data": str(args.data), "fraction": args.fraction, "seed": args.seed,
              "rollouts": len(used), "of_fit_rollouts": len(fit_r), "frames": len(used_ds),
              "steps": args.steps, "lr": args.lr, "validation": m, "validation_median": float(np.median(errors)),
              "within_20px": float(np.mean(errors <= 20)), "s": time.perf_counter() - t0, "curve": curve,
              "used_rollouts": sorted(used)}
    args.out.mkdir(parents=True, exist_ok=True)
    save_model(net, args.out / "grasp.pt", head.prep, image_size=head.image_size, config=cfg.to_dict(),
               split={"train": sorted(used), "test": rec["split"]["test"]}, validation=val_r, data=str(args.data),
               metrics={"validation": result["validation"]}, command="experiments/finetune_data_size.py "
               + " ".join(sys.argv[1:]), finetuned_from=str(args.fit_head))
    (args.out / "result.json").write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
    print("| fit rollouts | frames | validation L2 | median | within 20 px |")
    print("|---|---|---|---|---|")
    print(f"| {len(used)} of {len(fit_r)} | {result['frames']} | {m['error_px_mean']:.1f} ± {m['error_px_std']:.1f} px "
          f"| {result['validation_median']:.1f} px | {100 * result['within_20px']:.0f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
