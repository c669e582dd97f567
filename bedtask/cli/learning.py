"""The commands on data and networks: ``collect``, ``relabel``, ``import-bag``, ``verify``, ``train``,
``finetune`` and ``evaluate`` (:data:`COMMANDS`)."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from ..errors import ConfigError, DriverError
from .messages import fail


def _collect(args) -> int:
    if args.driver is not None:
        return _collect_robot(args)
    import shlex

    from ..fileio import write_json
    from ..learning.collect import CollectConfig, collect, collect_engine, label_report
    from ..learning.dataset import Dataset
    from ..run.parallel import WorkerLost

    robots = tuple(r.strip() for r in args.robots.split(",") if r.strip())
    cfg = CollectConfig(robots=robots, per_robot=args.per_robot, pulls=args.pulls, seed=args.seed,
                        blanket=args.blanket, threshold=args.threshold)
    command = "bedtask " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    engine = collect_engine(args.out, cfg, workers=args.workers, address=args.ray_address)
    try:
        with engine or contextlib.nullcontext():
            summary = collect(args.out, cfg, quiet=args.quiet, command=command, engine=engine)
    except (RuntimeError, WorkerLost) as exc:
        return fail(f"collection stopped: {exc}", 1)
    print(f"{summary['samples']} samples in {args.out} ({summary['new']} new in {summary['wall_s']:.0f} s, "
          f"{summary['rate']:.2f} samples/s): " + ", ".join(f"{r} {n}" for r, n in summary["per_robot"].items()))
    report = label_report(Dataset.open(args.out))
    write_json(Path(args.out) / "labels.json", report)
    a = report["all"]
    err = ("no label to compare" if a["error_px_median"] is None else
           f"median {a['error_px_median']:.1f} px, mean {a['error_px_mean']:.1f} px")
    print(f"labels: {a['labelled']}/{a['samples']} frames have a red mark; labeller error vs the simulator's "
          f"corner: {err}; {a['covered']} frames 'covered' (written to {Path(args.out) / 'labels.json'})")
    return 0


def _collect_robot(args) -> int:
    """``bedtask collect --driver NAME``: the protocol on a robot, with its operator."""
    import shlex

    from ..fileio import write_json
    from ..learning.collect import label_report
    from ..learning.dataset import MANIFEST, Dataset
    from ..learning.robot_collect import RobotCollectConfig, collect_robot

    cfg = RobotCollectConfig(driver=args.driver, per_robot=args.per_robot, pulls=args.pulls, seed=args.seed,
                             blanket=args.blanket)
    out = Path(args.out)

    def kept() -> str:
        n = len(Dataset.open(out)) if (out / MANIFEST).is_file() else 0
        return f"{n} frames in {out} are kept: run the same command again to continue"

    try:
        s = collect_robot(out, cfg, quiet=args.quiet, command="bedtask " + shlex.join(sys.argv[1:]))
    except DriverError as exc:
        return fail(f"collection stopped: the robot failed: {exc.reason}: {exc}; {kept()}", 1)
    except KeyboardInterrupt:
        print(f"interrupted: {kept()}", file=sys.stderr)
        return 130
    write_json(out / "labels.json", label_report(Dataset.open(out)))
    why = "; ".join(f"{n} {reason}" for reason, n in s["unlabelled"].items())
    print(f"{s['frames']} frames in {out} ({s['new']} new from {s['tosses']} toss(es): {s['labelled']} labelled, "
          f"{s['new'] - s['labelled']} unlabelled" + (f" ({why})" if why else "") + ")")
    return 0


def _relabel(args) -> int:
    from ..learning.collect import relabel

    s = relabel(args.data, dry_run=args.dry_run)
    b, a = s["before"], s["after"]
    verb = "would change" if args.dry_run else "changed"
    print(f"{args.data}: {s['frames']} frames, {s['changed']} labels {verb} ({s['wall_s']:.0f} s); "
          f"labelled {b['found']} -> {a['found']}, more than 20 px from the true corner {b['over_20px']} -> "
          f"{a['over_20px']} (labeller {s['labeller']})")
    if not args.dry_run:
        print(f"the old manifest is {s['backup']}; {Path(args.data) / 'labels.json'} rewritten")
    return 0


def _import_bag(args) -> int:
    import shlex

    from ..learning.bags import ImportConfig, import_bags

    camera = _floats(args.camera_pose, "--camera-pose") if args.camera_pose is not None else None
    cfg = ImportConfig(robot=args.robot, rgb_topic=args.rgb_topic, depth_topic=args.depth_topic,
                       info_topic=args.info_topic, max_dt=args.max_dt, side=args.side, camera=camera,
                       bed_pose=tuple(args.bed_pose) if args.bed_pose else None, fixed_frame=args.fixed_frame,
                       tf_tolerance=args.tf_tolerance)
    s = import_bags(args.bags, args.out, cfg, command="bedtask " + shlex.join(sys.argv[1:]))
    for b in s["bags"]:
        print(f"{b['bag']}: rollout {b['rollout']}: {b['frames']} frames, {b['labelled']} labelled, "
              f"{b['unpaired']} depth frames unpaired, {b['rgb_unused']} colour frames unused; {b['camera_pose']}")
    why = "; ".join(f"{n} {reason}" for reason, n in s["unlabelled"].items())
    print(f"{s['frames']} frames written to {s['out']}: {s['labelled']} labelled, "
          f"{s['frames'] - s['labelled']} unlabelled" + (f" ({why})" if why else "")
          + f"; {s['unpaired']} depth frames unpaired (listed in {Path(s['out']) / 'meta.json'})")
    return 0


def _verify(args) -> int:
    from ..learning.verify import verify_dataset

    v = verify_dataset(args.data, deep=args.deep)
    for note in v["notes"]:
        print(f"{args.data}: note: {note}")
    problems = v["problems"]
    shown = max(args.max_lines, 0)
    for line in problems[:shown]:
        print(f"{args.data}: {line}")
    if len(problems) > shown:
        print(f"{args.data}: ... and {len(problems) - shown} more")
    what = "images decoded and sized" if args.deep else "images present"
    if problems:
        print(f"{args.data}: {len(problems)} problem{'s' if len(problems) > 1 else ''} ({v['samples']} samples)")
        return 2
    print(f"{args.data}: ok ({v['samples']} samples, {what})")
    return 0


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ConfigError(f"{what} is empty")
    return vals


def _data_specs(data: list[str] | None):
    """``--data``: one folder as it is (a run on one dataset, as ever), or several ``(folder, weight)``."""
    from ..learning.dataset import parse_data_spec

    if not data:
        return "data/sim"
    specs = [parse_data_spec(d) for d in data]
    return specs[0][0] if len(specs) == 1 else specs


def _train(args) -> int:
    import shlex

    from ..learning.log import log_to_terminal
    from ..learning.train import GRASP_HEADS, TrainConfig, train

    if args.kinds is None:
        args.kinds = "grasp,success" if args.input == "depth" else "grasp"
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in ("grasp", "success")]
    if bad or not kinds:
        raise ConfigError(f"--kinds takes grasp and/or success, got {args.kinds!r}")
    if args.input != "depth" and "success" in kinds:
        raise ConfigError(f"--input {args.input} trains the grasp network only (the success network takes depth): "
                          "use --kinds grasp, and train the success network in a depth run")
    cfg = TrainConfig(robots=tuple(r.strip() for r in args.robots.split(",") if r.strip()), holdout=args.holdout,
                      folds=args.folds, lrs=_floats(args.lrs, "--lrs"), regs=_floats(args.regs, "--regs"),
                      batch=args.batch, cv_steps=args.cv_steps, steps=args.steps,
                      finetune_steps=args.finetune, finetune_lr=args.finetune_lr, augment=not args.no_augment,
                      seed=args.seed, extractor=args.extractor, threads=args.threads,
                      grasp_head=dict(GRASP_HEADS[args.grasp_head]), input=args.input)
    if args.members is not None:
        if cfg.grasp_head["type"] != "heatmap":
            raise ConfigError("--members needs the heatmap grasp head")
        cfg.grasp_head["members"] = args.members
    log_to_terminal()
    summary = train(_data_specs(args.data), args.out, cfg, kinds=kinds,
                    command="bedtask " + shlex.join(sys.argv[1:]))
    for k in kinds:
        print(f"{k}: {summary[k]['checkpoint']}  held-out {summary[k]['held_out']}")
    print(f"wrote {Path(args.out) / 'train.json'}, cv_*.csv, learning_curve_*.png")
    return 0


def _finetune(args) -> int:
    import shlex

    from ..learning.log import log_to_terminal
    from ..learning.train import finetune_checkpoint, select_finetune_lr

    log_to_terminal()
    command = "bedtask " + shlex.join(sys.argv[1:])
    data = _data_specs(args.data)
    lr, selection = args.lr, None
    if args.select_lr is not None:
        selection = select_finetune_lr(args.model, data, args.out, lrs=_floats(args.select_lr, "--select-lr"),
                                       steps=args.steps, val=args.val_fraction, threads=args.threads,
                                       command=command)
        for r in selection["table"]:
            print(f"lr {r['lr']:g}: validation {r['error_px_mean']:.1f} ± {r['error_px_std']:.1f} px "
                  f"(median {r['error_px_median']:.1f})")
        print(f"chose lr {selection['best_lr']:g}; wrote {Path(args.out) / 'finetune_selection.json'}, .csv")
        if args.select_only:
            return 0
        lr = selection["best_lr"]
    elif args.select_only:
        raise ConfigError("--select-only needs --select-lr")
    s = finetune_checkpoint(args.model, data, args.out, steps=args.steps, lr=lr, threads=args.threads,
                            command=command, selection=selection, holdout=args.holdout)
    before, after = s["held_out_before"], s["held_out"]
    rollouts = s["held_out_rollouts"]
    shown = ", ".join(rollouts[:10]) + (f" and {len(rollouts) - 10} more" if len(rollouts) > 10 else "")
    print(f"held out: {len(rollouts)} rollouts, {s['held_out_frames']} frames the checkpoint never trained on"
          + (" (its own held-out rollouts)" if s["own_split"] else "") + (f": {shown}" if rollouts else "")
          + f"; trained on {s['trained_before']} rollouts it had trained on before and the rest "
          f"(listed in {Path(args.out) / 'finetune.json'})")
    print(f"grasp: {s['checkpoint']}  held-out {before.get('error_px_mean', float('nan')):.1f} -> "
          f"{after.get('error_px_mean', float('nan')):.1f} px ({s['steps']} steps, {s['s']:.0f} s)")
    print(f"wrote {Path(args.out) / 'finetune.json'}, learning_curve_grasp_finetune.png")
    return 0


def _evaluate(args) -> int:
    import shlex

    from ..learning.evaluate import EvalConfig, evaluate
    from ..learning.log import log_to_terminal

    log_to_terminal()
    cfg = EvalConfig(ablate_size=not args.no_ablations, ablate_frozen=not args.no_ablations,
                     frozen_steps=args.frozen_steps, frozen_batch=args.frozen_batch, size_steps=args.size_steps,
                     threads=args.threads,
                     frames=args.frames)
    evaluate(_data_specs(args.data), args.models, args.out, cfg, command="bedtask " + shlex.join(sys.argv[1:]))
    print((Path(args.out) / "report.md").read_text(encoding="utf-8"), end="")
    print(f"wrote {args.out}/: report.md, evaluation.json, per_image.csv and the plots")
    return 0


#: The commands of this module, by name: each takes the parsed arguments and returns the exit status.
COMMANDS = {"collect": _collect, "relabel": _relabel, "verify": _verify, "import-bag": _import_bag,
            "train": _train, "finetune": _finetune, "evaluate": _evaluate}
