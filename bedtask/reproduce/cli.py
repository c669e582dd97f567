"""``bedtask reproduce``: the paper's experiments in simulation, and the report beside the paper's numbers."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shlex
import sys
from pathlib import Path

from ..errors import ConfigError
from ..fileio import OutputError, why

HELP = "rerun the paper's experiments in simulation and write the report beside the paper's numbers"
DESCRIPTION = ("Run the paper's experiments (main result on the HSR and the Fetch, transfer to other blankets, "
               "the RGB-trained network, the pick-point error and its ablations, the timing table) into OUT, "
               "then write the report (docs/reference/reproduction.md by default, its figures in figures/ beside it) "
               "with the paper's number beside each of ours, 95 % bootstrap intervals and a verdict.  Seeded and "
               "resumable: run the same command again and it goes on where it stopped, rerunning nothing already done.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .plan import EXPERIMENTS, UNSEEN_SEED, Sizes

    p.add_argument("--out", default="runs/reproduce", metavar="DIR",
                   help="where the experiments' runs, dataset and networks go (default: runs/reproduce)")
    p.add_argument("--report", default="docs/reference/reproduction.md", metavar="FILE",
                   help="the report to write (default: docs/reference/reproduction.md; its plots go to "
                        "images/reproduction/ and its figures to figures/ beside it)")
    p.add_argument("--experiments", default=",".join(EXPERIMENTS), metavar="LIST",
                   help=f"comma-separated, some of: {', '.join(EXPERIMENTS)} (default: all)")
    p.add_argument("--quick", action="store_true",
                   help="a small version of every experiment, for trying the command (its figures decide nothing)")
    p.add_argument("--rollouts", type=int, metavar="N", help="rollouts of every run (default: at least the paper's)")
    p.add_argument("--frames", type=int, metavar="N",
                   help="frames per robot of the dataset for the evaluation and the RGB network (default 1000, the "
                        "first half of the shipped networks' dataset; 2000 is all of it)")
    p.add_argument("--unseen-frames", type=int, metavar="N",
                   help=f"frames per robot of the test set collected from seeds no dataset used ({UNSEEN_SEED} on), "
                        f"for the headline pick-point error (default {Sizes().unseen})")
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
    from ..run.parallel import Engine, local_workers
    from .plan import Reproduction, Sizes, parse_experiments
    from .report import write_report

    # every check comes before the first stage (and before any worker starts): a mistake is one line, not a
    # traceback after hours of stages, and plan.json keeps the command of the invocation whose stages ran
    experiments = parse_experiments(args.experiments)
    sizes = (Sizes.quick() if args.quick else Sizes()).scaled(args.rollouts, args.frames, args.unseen_frames)
    sizes.train += _split("--train-args", args.train_args)
    sizes.evaluate += _split("--evaluate-args", args.evaluate_args)
    _check_options("--train-args", ["train", "--data", "D", "--out", "O", "--input", "rgb", *sizes.train])
    _check_options("--evaluate-args", ["evaluate", "--data", "D", "--models", "M", "--out", "O", *sizes.evaluate])
    custom = args.rollouts or args.frames or args.unseen_frames or args.train_args or args.evaluate_args
    size_name = "quick" if args.quick else "custom" if custom else "default"
    command = "bedtask reproduce " + shlex.join(sys.argv[2:]) if len(sys.argv) > 2 else "bedtask reproduce"
    out, report = Path(args.out), Path(args.report)
    data = Path(args.data) if args.data else None
    images = report.parent / "images" / "reproduction"
    if args.report.endswith(("/", os.sep)) or report.is_dir():
        raise ConfigError(f"--report {args.report} is a folder: name the report's file (e.g. "
                          f"{report / 'reproduction.md'})")
    _check_writable(report.parent, f"--report {report}")
    _check_writable(images, f"--report {report} (its plots in {images})")
    if not args.report_only:
        _check_writable(out, f"--out {out}")
        if "learning" in experiments:
            _check_writable(data or out / "data", f"--data {data or out / 'data'}")
        repro = Reproduction(out, sizes, experiments, None, data=data, size_name=size_name, command=command,
                             quiet=args.quiet)
        repro.check()
        # a cluster, a local Ray (default: one worker per core), or --workers 1: everything in this process
        workers = local_workers(args.workers, lambda line: print(line, file=sys.stderr))  # as run and collect
        engine = (Engine(address=args.ray_address) if args.ray_address is not None
                  else None if workers == 1 else Engine(workers=workers))
        with engine or contextlib.nullcontext():
            repro.engine = engine
            repro.run()
    elif not (out / "plan.json").is_file():
        raise ConfigError(f"{out} holds no reproduction (no plan.json): run it first, without --report-only")
    try:
        write_report(out, report, images)
    except OutputError as exc:
        if args.report_only:
            raise
        later = f"bedtask reproduce --report-only --out {shlex.quote(str(out))} --report OTHER.md"
        raise OutputError(f"{exc}; the finished stages are kept in {out}: write the report later with "
                          f"`{later}`") from None
    print(f"wrote {report}")
    return 0


def _split(option: str, text: str) -> list[str]:
    """``text`` split as a shell would; a ConfigError for unbalanced quotes."""
    try:
        return shlex.split(text)
    except ValueError as exc:
        raise ConfigError(f"{option} {text!r} cannot be split into options: {str(exc).lower()} (unbalanced "
                          "quotes?)") from None


def _check_options(option: str, argv: list[str]) -> None:
    """Refuse options of ``option`` that the ``bedtask`` command ``argv[0]`` would refuse (after hours of
    stages): an unknown option, a value of the wrong type."""
    from ..cli import build_parser

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(argv)
    except SystemExit:
        said = [re.sub(r"\s*\(see [^()]* --help\)$", "", ln.split("error: ", 1)[1])
                for ln in err.getvalue().splitlines() if "error: " in ln]
        raise ConfigError(f"{option}: `bedtask {argv[0]}` refuses it: "
                          + (said[-1] if said else "it only prints its help")) from None


def _check_writable(folder: Path, what: str) -> None:
    """Refuse (a ConfigError) an output folder that cannot take a file: a file where a folder must be, a
    read-only or full file system.  A small probe file is written, synced and removed in ``folder`` or, where
    it does not exist yet, in its nearest existing parent (where it would be made); nothing else is made."""
    base = folder
    while not base.exists() and base != base.parent:
        if base.is_symlink():
            raise ConfigError(f"{what}: {base} is a broken symbolic link")
        base = base.parent
    if not base.is_dir():
        raise ConfigError(f"{what} cannot be written: {base} is not a folder")
    probe = base / f".bedtask-probe.{os.getpid()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, b"bedtask\n")
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise ConfigError(f"{what} cannot be written: {why(exc)} ({base})") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(probe)
