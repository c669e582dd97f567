"""``bedtask reproduce``: the paper's experiments in simulation, and the report beside the paper's numbers."""

from __future__ import annotations

import argparse
import contextlib
import shlex
import sys
from pathlib import Path

from ..errors import ConfigError

HELP = "rerun the paper's experiments in simulation and write the report beside the paper's numbers"
DESCRIPTION = ("Run the paper's experiments (main result on the HSR and the Fetch, transfer to other blankets, "
               "the RGB-trained network, the pick-point error and its ablations, the timing table) into OUT, "
               "then write the report (docs/reproduction.md by default) with the paper's number beside each of "
               "ours, 95 % bootstrap intervals and a verdict.  Seeded and resumable: run the same command again "
               "and it goes on where it stopped, rerunning nothing already done.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .plan import EXPERIMENTS

    p.add_argument("--out", default="runs/reproduce", metavar="DIR",
                   help="where the experiments' runs, dataset and networks go (default: runs/reproduce)")
    p.add_argument("--report", default="docs/reproduction.md", metavar="FILE",
                   help="the report to write (default: docs/reproduction.md; its plots go to images/reproduction/ "
                        "beside it)")
    p.add_argument("--experiments", default=",".join(EXPERIMENTS), metavar="LIST",
                   help=f"comma-separated, some of: {', '.join(EXPERIMENTS)} (default: all)")
    p.add_argument("--quick", action="store_true",
                   help="a small version of every experiment, for trying the command (its figures decide nothing)")
    p.add_argument("--rollouts", type=int, metavar="N", help="rollouts of every run (default: at least the paper's)")
    p.add_argument("--frames", type=int, metavar="N",
                   help="frames per robot of the dataset for the evaluation and the RGB network (default 1000, the "
                        "first half of the shipped networks' dataset; 2000 is all of it)")
    p.add_argument("--data", metavar="DIR", help="the dataset folder (default: OUT/data; an existing dataset of the "
                                                 "same recipe is continued, not collected again)")
    p.add_argument("--train-args", default="", metavar="ARGS",
                   help="more `bedtask train` options for the RGB network, after the shipped network's settings "
                        "(e.g. \"--steps 1000 --finetune 500\")")
    p.add_argument("--evaluate-args", default="", metavar="ARGS",
                   help="more `bedtask evaluate` options (e.g. \"--size-steps 300\")")
    p.add_argument("--report-only", action="store_true", help="write the report from what OUT holds, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    w = p.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N",
                   help="run the rollouts and the collection in N worker processes on a local Ray (default: one "
                        "per core)")
    w.add_argument("--ray-address", metavar="ADDRESS",
                   help="run them on the Ray cluster at ADDRESS (host:port of its head, or 'auto')")


def run(args) -> int:
    from ..run.parallel import Engine
    from .plan import Reproduction, Sizes
    from .report import write_report

    experiments = tuple(e.strip() for e in args.experiments.split(",") if e.strip())
    sizes = (Sizes.quick() if args.quick else Sizes()).scaled(args.rollouts, args.frames)
    sizes.train += shlex.split(args.train_args)
    sizes.evaluate += shlex.split(args.evaluate_args)
    custom = args.rollouts or args.frames or args.train_args or args.evaluate_args
    size_name = "quick" if args.quick else "custom" if custom else "default"
    command = "bedtask reproduce " + shlex.join(sys.argv[2:]) if len(sys.argv) > 2 else "bedtask reproduce"
    out, report = Path(args.out), Path(args.report)
    if not args.report_only:
        # a cluster, a local Ray (default: one worker per core), or --workers 1: everything in this process
        engine = (Engine(address=args.ray_address) if args.ray_address is not None
                  else None if args.workers == 1 else Engine(workers=args.workers))
        with engine or contextlib.nullcontext():
            Reproduction(out, sizes, experiments, engine, data=Path(args.data) if args.data else None,
                         size_name=size_name, command=command, quiet=args.quiet).run()
    elif not (out / "plan.json").is_file():
        raise ConfigError(f"{out} holds no reproduction (no plan.json): run it first, without --report-only")
    write_report(out, report, report.parent / "images" / "reproduction")
    print(f"wrote {report}")
    return 0
