"""The ``bedtask`` command line.

::

    bedtask run FILE [--driver NAME] [--strategy NAME] [--blanket NAME] [--rollouts N] [--seed S]
                     [--out DIR] [--images] [--max-ticks N] [--max-wall S] [--tick-period S]
                     [--on-fault stop|next] [--resume | --overwrite] [--dry-run] [--quiet]
    bedtask validate FILE...
    bedtask test [FILE] --scenario SCENARIO... [--verbose]
    bedtask show FILE [--dot] [--ascii] [--wiring]
    bedtask replay RUN_DIR|ticks.jsonl [--rollout N] [--tree]
    bedtask summary RUN_DIR|results.jsonl...
    bedtask nodes
    bedtask collect [--out DIR] [--robots hsr,fetch | --driver hsr|fetch] [--per-robot N] [--pulls K] [--seed S]
    bedtask relabel DATA [--dry-run]
    bedtask verify DATA [--deep] [--max-lines N]
    bedtask import-bag BAG... --out DATASET --robot hsr|fetch --bed-pose X Y YAW [--fixed-frame F] [--rgb-topic T] ...
    bedtask train [--data DIR] [--out DIR] [--kinds grasp,success] [--folds K] [--lrs ...] [--regs ...] ...
    bedtask evaluate [--data DIR] [--models DIR] [--out DIR] [--no-ablations] [--frames held-out|unseen]

Exit status: 0 on success, 2 for a user error (bad file, option or name; one
line on stderr, never a traceback), 1 when the robot faulted (``run``: the faulted
rollout's row written, then one line ``error: the robot faulted in rollout R: ...``,
unless the file's ``on_fault: next`` or ``--on-fault next`` goes on) or failed
outside an action, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from .errors import BedtaskError, ConfigError, DriverError


class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors as one line and exit status 2."""

    def error(self, message: str):  # noqa: D102 - argparse hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(message: str, code: int = 2) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def _note(message: str) -> None:
    """A note on stderr, shown with ``--quiet`` too (it says what the command changed of what was asked)."""
    print(message, file=sys.stderr)


def _add_workers(p: argparse.ArgumentParser, what: str) -> None:
    """``--workers`` and ``--ray-address``: where the tasks run (:class:`bedtask.run.parallel.Engine`)."""
    w = p.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N",
                   help=f"run the {what} in N worker processes on a local Ray (default: one per core for a "
                        "simulated robot, else 1; 1 runs them in this process; at most one per core)")
    w.add_argument("--ray-address", metavar="ADDRESS",
                   help=f"run the {what} on the Ray cluster at ADDRESS (host:port of its head, or 'auto'; "
                        "an unreachable one is given up after $BEDTASK_RAY_CONNECT_TIMEOUT seconds, default 30)")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="bedtask", description="Robot bed-making: behaviour trees, pick-point strategies, robots.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", help="run a task file's tree for some rollouts",
                       description="Run the tree of FILE rollout after rollout; options override the file's run: "
                                   "section.")
    r.add_argument("file", metavar="FILE")
    r.add_argument("--driver", help="the robot: sim-hsr, sim-fetch, stub, ...")
    r.add_argument("--strategy", help="the pick-point strategy: oracle, random, ...")
    r.add_argument("--blanket", help="blanket preset for simulated robots: white, yb, teal")
    r.add_argument("--rollouts", type=int, metavar="N")
    r.add_argument("--seed", type=int, metavar="S", help="rollout r is reset with seed S + r")
    r.add_argument("--out", metavar="DIR", help="output folder (default: the file's run.out, or runs/<file name>)")
    r.add_argument("--images", action="store_true", default=None, help="save images of every attempt")
    r.add_argument("--max-ticks", type=int, metavar="N", help="give a rollout up after N ticks")
    r.add_argument("--max-wall", type=float, metavar="S", help="give a rollout up after S wall seconds")
    r.add_argument("--on-fault", choices=("stop", "next"),
                   help="after a rollout the robot faulted in: stop the run with exit status 1 (the default, "
                        "or the file's run: on_fault) or go on with the next rollout; a faulted reset stops it")
    r.add_argument("--tick-period", type=float, metavar="S",
                   help="pad every tick to S seconds (0: never wait; default: the driver's period, and ticks "
                        "that wait for a pick point, e.g. a person's click, are padded to a short period)")
    again = r.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the interrupted run in --out: keep its finished rollouts and run the rest "
                            "(refused if the options differ from that run's)")
    again.add_argument("--overwrite", action="store_true",
                       help="delete what the run in --out wrote and start again (a folder that holds "
                            "anything a run did not write is refused)")
    r.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="a parameter of the run's strategy, over the file's run.strategies entry; repeatable; "
                        "VALUE is read as YAML (e.g. --param model=runs/train/grasp.pt --param snap=0)")
    r.add_argument("--dry-run", action="store_true",
                   help="a real robot's first run: observe, select pick points, plan and check every motion, and "
                        "send nothing to the arm, head, base or gripper; each grasp's planned trajectories and a "
                        "picture of it over the head image go to OUT/plans/ (the driver's dry_run: true)")
    r.add_argument("--quiet", action="store_true", help="no progress display")
    _add_workers(r, "rollouts")

    v = sub.add_parser("validate", help="check task files without running them")
    v.add_argument("files", nargs="+", metavar="FILE")

    te = sub.add_parser("test", help="run scenarios: a tree on a scripted robot, checked against expectations",
                        description="Run each SCENARIO (a driver script, node substitutions and the expected "
                                    "outcome) on the tree of FILE (default: the scenario's tree:) with the stub "
                                    "driver. Exit status 0 when every expectation holds, 1 when one fails (the "
                                    "line names it and the tick it failed at), 2 for bad input.")
    te.add_argument("file", metavar="FILE", nargs="?", help="the task file (default: each scenario's tree:)")
    te.add_argument("--scenario", "-s", nargs="+", required=True, metavar="SCENARIO", help="scenario files")
    te.add_argument("--verbose", "-v", action="store_true", help="print the driver's actions of each scenario")
    s = sub.add_parser("show", help="print a task file's tree as text or Graphviz dot")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--dot", action="store_true", help="Graphviz dot text instead (render: dot -Tsvg)")
    s.add_argument("--ascii", action="store_true", help="ASCII instead of Unicode")
    s.add_argument("--wiring", action="store_true", help="also list blackboard keys and who writes/reads them")

    rp = sub.add_parser("replay", help="print a run's tick log (status transitions) as text")
    rp.add_argument("path", metavar="RUN_DIR|ticks.jsonl")
    rp.add_argument("--rollout", type=int, metavar="N", help="only rollout N")
    rp.add_argument("--tree", action="store_true", help="draw the tree with statuses after every tick")

    sm = sub.add_parser("summary", help="the summary table of one or more runs")
    sm.add_argument("paths", nargs="+", metavar="RUN_DIR|results.jsonl")

    nd = sub.add_parser("nodes", help="list node types, pick-point strategies, coverage checkers and drivers")
    nd.add_argument("--markdown", action="store_true",
                    help="Markdown tables of their parameters instead (the docs' generated tables)")
    nd.add_argument("--section", choices=("node-types", "strategies", "checkers"),
                    help="with --markdown: only node types, strategies or checkers")
    nd.add_argument("--name", action="append", metavar="NAME", help="with --section: only this one (repeatable)")

    c = sub.add_parser("collect", help="collect labelled pick-point data on the simulated robots",
                       description="The paper's protocol: toss, short supervisor pulls, a head RGB-D frame after "
                                   "each, labelled from the red corner mark. Resumable: run it again to continue.")
    c.add_argument("--out", default="data/sim", metavar="DIR", help="dataset folder (default: data/sim)")
    c.add_argument("--robots", default="hsr,fetch", help="comma-separated: hsr, fetch (default: both)")
    c.add_argument("--per-robot", type=int, default=1000, metavar="N", help="samples per robot (default 1000)")
    c.add_argument("--pulls", type=int, default=5, metavar="K", help="short pulls per rollout (default 5)")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="first rollout seed (default 0)")
    c.add_argument("--blanket", default="white", help="blanket preset (default white: the one with red marks)")
    c.add_argument("--threshold", type=float, default=0.9,
                   help="side coverage at which a frame is labelled 'covered' (default 0.9)")
    c.add_argument("--quiet", action="store_true", help="no progress display")
    c.add_argument("--driver", metavar="NAME",
                   help="collect on a robot through this driver (hsr, fetch) with an operator, who tosses the "
                        "blanket and makes the short pulls, confirming each (Enter, or /bedtask/operator_ready); "
                        "the robot's frames carry no simulator truth. --robots, --threshold and the workers are "
                        "not used")
    _add_workers(c, "collection rollouts")

    rl = sub.add_parser("relabel", help="label a collected dataset again with the current labeller",
                        description="Find the red mark in every frame's RGB image again (e.g. after the "
                                    "labeller changed) and rewrite the manifest's label columns; the old "
                                    "manifest is kept beside it. Not while `bedtask collect` writes there.")
    rl.add_argument("data", metavar="DATA", help="dataset folder")
    rl.add_argument("--dry-run", action="store_true", help="only count what would change")

    ib = sub.add_parser("import-bag", help="a labelled dataset from camera recordings (ROS 1/2 bags, MCAP)",
                        description="Read ROS 1 bags, ROS 2 bags (sqlite3 or mcap storage) and MCAP files; pair "
                                    "each depth frame with the colour frame nearest in stamp, take the intrinsics "
                                    "from camera_info, the head camera's pose from the bag's /tf and /tf_static at "
                                    "each image's stamp relative to --bed-pose, and label each frame from the red "
                                    "mark as `bedtask collect` does. Each bag is one rollout. Unpaired depth "
                                    "frames and unlabelled frames (with the reason) are reported. The dataset is "
                                    "`bedtask collect`'s format.")
    ib.add_argument("bags", nargs="+", metavar="BAG", help="a .bag file, a ROS 2 bag folder or an .mcap file")
    ib.add_argument("--out", required=True, metavar="DATASET", help="dataset folder (new, or an earlier import's)")
    ib.add_argument("--robot", required=True, choices=("hsr", "fetch"), help="the robot that recorded them")
    ib.add_argument("--rgb-topic", metavar="TOPIC", help="colour image topic (default: the robot's head camera's)")
    ib.add_argument("--depth-topic", metavar="TOPIC",
                    help="depth image topic, registered to the colour image (default: the robot's head camera's)")
    ib.add_argument("--info-topic", metavar="TOPIC", help="the colour camera_info topic (default: the robot's)")
    ib.add_argument("--max-dt", type=float, default=0.05, metavar="S",
                    help="pair a depth frame with a colour frame at most S seconds apart in stamp (default 0.05)")
    ib.add_argument("--side", choices=("bottom", "top"), default="bottom",
                    help="the side of the bed the robot stood at (default bottom)")
    ib.add_argument("--bed-pose", nargs=3, type=float, metavar=("X", "Y", "YAW"),
                    help="the bed's pose in the fixed frame: the floor point under its centre (m) and the yaw of "
                         "its long axis (rad), as the ROS drivers' bed_pose (docs/robots.md)")
    ib.add_argument("--fixed-frame", metavar="FRAME",
                    help="the tf frame --bed-pose is given in (default: map, or odom when a bag has no map frame)")
    ib.add_argument("--tf-tolerance", type=float, default=0.1, metavar="S",
                    help="a frame whose camera pose has no tf message within S seconds of its stamp is kept "
                         "unlabelled (default 0.1); between two messages the pose is interpolated")
    ib.add_argument("--camera-pose", metavar="EX,EY,EZ,AX,AY,AZ",
                    help="instead of tf: the head camera's eye and look-at point in the bed frame, metres, for "
                         "every frame")

    vf = sub.add_parser("verify", help="check a collected dataset: manifest rows, images, meta.json",
                        description="Check every row of DATA's manifest (every column, no duplicate sample id, "
                                    "both images present, values of their kind) and meta.json; with --deep also "
                                    "decode every image and check its size. One line per problem; exit status 0 "
                                    "when there is none, 2 otherwise.")
    vf.add_argument("data", metavar="DATA", help="dataset folder")
    vf.add_argument("--deep", action="store_true", help="also decode every image and check its size against its row")
    vf.add_argument("--max-lines", type=int, default=20, metavar="N",
                    help="print at most N problems (default 20), then how many more there are")

    t = sub.add_parser("train", help="train the grasp and success networks on a collected dataset",
                       description="Hold out rollouts, cache frozen-extractor features of the 10x augmented "
                                   "frames, choose lr and L2 regularisation by cross-validation grouped by "
                                   "rollout, train on all folds; writes OUT/grasp.pt, OUT/success.pt, "
                                   "cross-validation tables and learning curves.")
    t.add_argument("--data", nargs="+", action="extend", metavar="DIR[:WEIGHT]",
                   help="dataset folder (default: data/sim); several (e.g. --data real:3 sim:1, or --data repeated) "
                        "are split apart by rollout and drawn in proportion to their weights (default 1 each)")
    t.add_argument("--out", default="runs/train", metavar="DIR", help="output folder (default: runs/train)")
    t.add_argument("--robots", default="hsr,fetch", help="train on these robots' frames (default: both)")
    t.add_argument("--kinds", default=None,
                   help="which networks (default: grasp,success; with --input rgb: grasp)")
    t.add_argument("--input", choices=("depth", "rgb"), default="depth",
                   help="the images the grasp network takes: depth (the default, the paper's) or rgb (the paper's "
                        "Section 5.3.1 comparison; the grasp network only, the success network takes depth)")
    t.add_argument("--holdout", type=float, default=0.1, help="fraction of rollouts held out (default 0.1)")
    t.add_argument("--folds", type=int, default=10, help="cross-validation folds (default 10)")
    t.add_argument("--lrs", default="3e-4,1e-3", help="learning rates to cross-validate (default 3e-4,1e-3)")
    t.add_argument("--regs", default="1e-5,1e-4", help="L2 regularisation to cross-validate (default 1e-5,1e-4)")
    t.add_argument("--cv-steps", type=int, default=300, metavar="N", help="Adam steps per CV fit (default 300)")
    t.add_argument("--steps", type=int, default=3000, metavar="N", help="Adam steps of the final fit (default 3000)")
    t.add_argument("--batch", type=int, default=32, metavar="B", help="batch size (default 32)")
    t.add_argument("--extractor", metavar="FILE",
                   help="pre-trained extractor weights (bedtask extractor or torchvision ResNet-18 state_dict; "
                        "default: the shipped bedtask/models/extractor.pt)")
    t.add_argument("--grasp-head", choices=("heatmap", "regression"), default="heatmap",
                   help="the grasp network's head: a score per feature cell (heatmap, the default) or the "
                        "paper's two convolutions and two dense layers regressing (x, y) (regression)")
    t.add_argument("--members", type=int, default=None, metavar="K",
                   help="heads in the heatmap ensemble, their score maps averaged (default 5; 1: a single head)")
    t.add_argument("--finetune", type=int, default=0, metavar="N",
                   help="after the final fit, fine-tune the whole grasp network (extractor included) for N steps "
                        "on the augmented images (default 0: the extractor stays frozen, as in the paper)")
    t.add_argument("--finetune-lr", type=float, default=1e-3, metavar="LR",
                   help="its starting learning rate, decayed along a cosine (default 1e-3, as `bedtask finetune "
                        "--select-lr` can choose on a validation split)")
    t.add_argument("--no-augment", action="store_true", help="train without the 10x augmentation")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")

    f = sub.add_parser("finetune", help="fine-tune a trained grasp network whole, extractor included",
                       description="Go on training a grasp checkpoint (one of `bedtask train`, or the shipped "
                                   "network) whole, from its weights: the extractor (BatchNorm statistics kept) and "
                                   "the head train on the augmented images of --data, as `bedtask train --finetune "
                                   "N` does. Rollouts the checkpoint trained on are trained on again, those it held "
                                   "out stay held out, and --holdout of every other rollout (frames it never saw) "
                                   "is held out; the output names them.")
    f.add_argument("--model", required=True, metavar="FILE",
                   help="grasp checkpoint: from `bedtask train`, or the shipped bedtask/models/grasp.pt")
    f.add_argument("--data", required=True, nargs="+", action="extend", metavar="DIR[:WEIGHT]",
                   help="dataset folder(s) to fine-tune on, e.g. the one it was trained on, or --data real:3 sim:1 "
                        "(drawn in proportion to the weights, default 1 each)")
    f.add_argument("--holdout", type=float, default=None, metavar="F",
                   help="fraction of each dataset's rollouts the checkpoint never trained on to hold out (default: "
                        "the checkpoint's, 0.1 for the shipped network)")
    f.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: writes grasp.pt there, and copies the success.pt beside --model")
    f.add_argument("--steps", type=int, default=2000, metavar="N", help="Adam steps (default 2000)")
    f.add_argument("--lr", type=float, default=1e-3,
                   help="starting learning rate, cosine decay (default 1e-3)")
    f.add_argument("--select-lr", default=None, metavar="LRS",
                   help="instead of --lr, choose among these comma-separated learning rates (e.g. "
                        "1e-4,3e-4,1e-3) on a validation split of the training rollouts, never the held-out "
                        "ones: the head is refitted without them and each lr fine-tunes a copy for --steps; "
                        "writes OUT/finetune_selection.{json,csv} and OUT/lr-<lr>/, then fine-tunes the "
                        "checkpoint on all its training rollouts with the winner into OUT/")
    f.add_argument("--val-fraction", type=float, default=0.1, metavar="F",
                   help="with --select-lr: the fraction of each robot's training rollouts to validate on "
                        "(default 0.1)")
    f.add_argument("--select-only", action="store_true",
                   help="with --select-lr: stop after the selection (the winner of OUT/lr-<lr>/ is trained "
                        "on the fit rollouts only)")
    f.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")

    e = sub.add_parser("evaluate", help="evaluate trained networks on their held-out rollouts",
                       description="L2 pixel error, per-image CSV, label scatter and error heat map, Harris on the "
                                   "same images, success-network accuracy, data-size and frozen-extractor "
                                   "ablations; writes OUT/report.md and PNG plots.")
    e.add_argument("--data", nargs="+", action="extend", metavar="DIR",
                   help="dataset folder (default: data/sim); the same folders the networks trained on (weights are "
                        "ignored): each dataset's frames are also reported apart")
    e.add_argument("--models", default="runs/train", metavar="DIR",
                   help="folder with grasp.pt and success.pt from `bedtask train` (default: runs/train)")
    e.add_argument("--out", default="runs/evaluate", metavar="DIR", help="output folder (default: runs/evaluate)")
    e.add_argument("--no-ablations", action="store_true", help="skip the data-size and frozen-extractor ablations")
    e.add_argument("--frames", choices=("held-out", "unseen"), default="held-out",
                   help="score the checkpoint's held-out rollouts (default); or every rollout of --data, a test set "
                        "collected apart (`bedtask collect --seed` past the training data's seeds; refused if the "
                        "networks trained or validated on any of its rollouts; no ablations then)")
    e.add_argument("--frozen-steps", type=int, default=400, metavar="N",
                   help="Adam steps of each arm of the frozen-vs-full ablation (default 400)")
    e.add_argument("--frozen-batch", type=int, default=16, metavar="B", help="its batch size (default 16)")
    e.add_argument("--size-steps", type=int, default=None, metavar="N",
                   help="Adam steps of each fit of the data-size ablation (default: the checkpoint's own training "
                        "steps)")
    e.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    for name, command in _plugin_commands().items():
        command.add_arguments(sub.add_parser(name, help=command.HELP, description=command.DESCRIPTION))
    return p


def _plugin_commands() -> dict:
    """Commands other packages add through the ``bedtask.commands`` entry-point group (e.g. ``ros-sim`` from
    ``bedtask_drivers.ros``): each a module with ``HELP``, ``DESCRIPTION``, ``add_arguments(parser)`` and ``run(args)``.
    A module that fails to import is left out rather than breaking every other command."""
    import importlib.metadata

    commands = {}
    for ep in importlib.metadata.entry_points(group="bedtask.commands"):
        try:
            commands[ep.name] = ep.load()
        except Exception:  # noqa: BLE001 - a broken plugin must not take the whole CLI down
            continue
    return commands


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bedtask`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.command is None:
        _parser().print_help(sys.stderr)
        return 2
    plugins = _plugin_commands()
    try:
        if args.command in plugins:
            return plugins[args.command].run(args)
        return {"run": _run, "validate": _validate, "show": _show, "replay": _replay, "summary": _summary,
                "nodes": _nodes, "test": _test, "collect": _collect, "relabel": _relabel, "verify": _verify,
                "import-bag": _import_bag,
                "train": _train, "finetune": _finetune, "evaluate": _evaluate}[args.command](args)
    except ConfigError as exc:
        return _fail(str(exc))
    except DriverError as exc:
        return _fail(f"the robot failed: {exc.reason}: {exc}", 1)
    except BedtaskError as exc:
        return _fail(str(exc), 1)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `bedtask replay ... | head`
        return 0


def _key_values(items: list[str], option: str) -> dict | None:
    """``["k=v", ...]`` as a dict, each value read as YAML (``snap=0`` is a number, ``fallback=true`` a bool);
    ``None`` for none."""
    import yaml

    out = {}
    for item in items:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"{option} expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError as exc:
            why = getattr(exc, "problem", None) or exc
            raise ConfigError(f"{option} {key.strip()}: the value {text!r} is not YAML ({why})") from None
    return out or None


def _run(args) -> int:
    from .run import default_out, run_tree
    from .trees import load

    task = load(args.file)
    result = run_tree(task, driver=args.driver, strategy=args.strategy, blanket=args.blanket,
                      rollouts=args.rollouts, seed=args.seed, out=args.out or default_out(task), images=args.images,
                      max_ticks=args.max_ticks, tick_period=args.tick_period, max_wall=args.max_wall,
                      on_fault=args.on_fault, params=_key_values(args.param, "--param"), workers=args.workers,
                      ray_address=args.ray_address, note=_note, progress=not args.quiet,
                      existing="resume" if args.resume else "overwrite" if args.overwrite else "refuse",
                      dry_run=args.dry_run,
                      keep_records=False)  # the rows are in the files: memory stays flat however many
    print(result.summary, end="")
    print(f"wrote {result.files['results']}, {result.files['timing']}, {result.files['ticks']}, "
          f"{result.files['summary']}"
          + (f", {result.out / 'images'}/" if (result.out / "images").is_dir() else "")
          + (f", {result.files['plans']}/" if "plans" in result.files else ""))
    if result.interrupted:
        print(f"interrupted: {result.count} finished rollout(s) kept", file=sys.stderr)
        return 130
    if result.fault is not None:
        return _fail(f"the robot faulted in rollout {result.fault['rollout']}: {result.fault['line']}", 1)
    return 0


def _validate(args) -> int:
    from .trees import load

    bad = 0
    for f in args.files:
        try:
            t = load(f)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            bad += 1
            continue
        n = sum(1 for _ in t.tree.walk()) if t.tree else 0
        print(f"{f}: ok ({n} nodes" + (f", sub-trees: {', '.join(t.subtrees)}" if t.subtrees else "") + ")")
    return 2 if bad else 0


def _test(args) -> int:
    from .testing import run_scenario

    failed = bad = 0
    for f in args.scenario:
        try:
            result = run_scenario(f, tree=args.file)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            bad += 1
            continue
        print(result.line())
        if args.verbose and result.run is not None:
            print("      actions: " + ", ".join(f"{a}@{t}" for a, t in result.run.action_ticks()))
        failed += not result.passed
    total = len(args.scenario)
    print(f"{total - failed - bad} passed, {failed} failed" + (f", {bad} not run (bad input)" if bad else ""))
    return 2 if bad else 1 if failed else 0


def _show(args) -> int:
    from .trees import ascii_or_unicode_tree, load, to_dot

    task = load(args.file)
    root = task.build()
    if args.dot:
        print(to_dot(root, Path(args.file).stem), end="")
        return 0
    unicode = not args.ascii and (sys.stdout.encoding or "").lower().replace("-", "") == "utf8"
    print(ascii_or_unicode_tree(root, unicode=unicode), end="")
    if args.wiring:
        print("\nblackboard:")
        for key, who in task.wiring().items():
            w = ", ".join(dict.fromkeys(who["writers"])) or "-"
            r = ", ".join(dict.fromkeys(who["readers"])) or "-"
            print(f"  {key}\n      written by: {w}\n      read by:    {r}")
    return 0


def _replay(args) -> int:
    from .run import replay

    replay(args.path, rollout=args.rollout, tree=args.tree)
    return 0


def _summary(args) -> int:
    from .run import format_summary, read_results, read_run, read_timing, results_path, summarise, with_timing

    records, seen = [], set()
    for p in args.paths:
        real = results_path(p).resolve()
        if real in seen:  # the same run given twice (a folder and its results.jsonl, a link, ...)
            print(f"note: {p}: already counted", file=sys.stderr)
            continue
        seen.add(real)
        # a run folder's rows are checked against its run.json (as --resume checks them); a bare file is taken as is
        rows = read_run(p) if real.with_name("run.json").is_file() else read_results(p)
        records += with_timing(rows, read_timing(p))
    print(format_summary(summarise(records)), end="")
    return 0


def _collect(args) -> int:
    if args.driver is not None:
        return _collect_robot(args)
    import shlex

    from .fileio import write_json
    from .learning.collect import CollectConfig, collect, collect_engine, label_report
    from .learning.dataset import Dataset
    from .run.parallel import WorkerLost

    robots = tuple(r.strip() for r in args.robots.split(",") if r.strip())
    cfg = CollectConfig(robots=robots, per_robot=args.per_robot, pulls=args.pulls, seed=args.seed,
                        blanket=args.blanket, threshold=args.threshold)
    command = "bedtask " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    engine = collect_engine(args.out, cfg, workers=args.workers, address=args.ray_address)
    try:
        with engine or contextlib.nullcontext():
            summary = collect(args.out, cfg, quiet=args.quiet, command=command, engine=engine)
    except (RuntimeError, WorkerLost) as exc:
        return _fail(f"collection stopped: {exc}", 1)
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

    from .fileio import write_json
    from .learning.collect import label_report
    from .learning.dataset import MANIFEST, Dataset
    from .learning.robot_collect import RobotCollectConfig, collect_robot

    cfg = RobotCollectConfig(driver=args.driver, per_robot=args.per_robot, pulls=args.pulls, seed=args.seed,
                             blanket=args.blanket)
    out = Path(args.out)

    def kept() -> str:
        n = len(Dataset.open(out)) if (out / MANIFEST).is_file() else 0
        return f"{n} frames in {out} are kept: run the same command again to continue"

    try:
        s = collect_robot(out, cfg, quiet=args.quiet, command="bedtask " + shlex.join(sys.argv[1:]))
    except DriverError as exc:
        return _fail(f"collection stopped: the robot failed: {exc.reason}: {exc}; {kept()}", 1)
    except KeyboardInterrupt:
        print(f"interrupted: {kept()}", file=sys.stderr)
        return 130
    write_json(out / "labels.json", label_report(Dataset.open(out)))
    why = "; ".join(f"{n} {reason}" for reason, n in s["unlabelled"].items())
    print(f"{s['frames']} frames in {out} ({s['new']} new from {s['tosses']} toss(es): {s['labelled']} labelled, "
          f"{s['new'] - s['labelled']} unlabelled" + (f" ({why})" if why else "") + ")")
    return 0


def _relabel(args) -> int:
    from .learning.collect import relabel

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

    from .learning.bags import ImportConfig, import_bags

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
    from .learning.verify import verify_dataset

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
    from .learning.dataset import parse_data_spec

    if not data:
        return "data/sim"
    specs = [parse_data_spec(d) for d in data]
    return specs[0][0] if len(specs) == 1 else specs


def _train(args) -> int:
    import shlex

    from .learning.log import log_to_terminal
    from .learning.train import GRASP_HEADS, TrainConfig, train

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

    from .learning.log import log_to_terminal
    from .learning.train import finetune_checkpoint, select_finetune_lr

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

    from .learning.evaluate import EvalConfig, evaluate
    from .learning.log import log_to_terminal

    log_to_terminal()
    cfg = EvalConfig(ablate_size=not args.no_ablations, ablate_frozen=not args.no_ablations,
                     frozen_steps=args.frozen_steps, frozen_batch=args.frozen_batch, size_steps=args.size_steps,
                     threads=args.threads,
                     frames=args.frames)
    evaluate(_data_specs(args.data), args.models, args.out, cfg, command="bedtask " + shlex.join(sys.argv[1:]))
    print((Path(args.out) / "report.md").read_text(encoding="utf-8"), end="")
    print(f"wrote {args.out}/: report.md, evaluation.json, per_image.csv and the plots")
    return 0


def _nodes(args) -> int:
    from .checkers import CHECKERS
    from .pickpoints import STRATEGIES
    from .registry import DRIVERS, driver_capabilities
    from .trees import NODE_TYPES, markdown
    from .trees.display import usable

    if args.markdown:
        if args.name and not args.section:
            raise ConfigError("--name needs --section")
        for name in args.name or ():
            registry = {"node-types": NODE_TYPES, "strategies": STRATEGIES, "checkers": CHECKERS}[args.section]
            if name not in registry:
                raise registry.unknown(name)
        print(markdown(args.section, args.name), end="")
        return 0
    if args.section or args.name:
        raise ConfigError("--section and --name go with --markdown")
    print("node types:")
    for name in usable(NODE_TYPES):
        nt = NODE_TYPES.get(name)
        params = ", ".join(f"{p}={'REQUIRED' if s.required else s.default!r}" for p, s in nt.params.items())
        print(f"  {name:18s} {nt.kind:10s} {nt.summary()}")
        if params:
            print(f"  {'':18s} {'':10s} params: {params}")
    print("pick-point strategies: " + ", ".join(usable(STRATEGIES)))
    print("coverage checkers:     " + ", ".join(usable(CHECKERS)))
    print("drivers (capabilities):")
    for name in DRIVERS.names():
        try:
            caps = ", ".join(sorted(driver_capabilities(name))) or "none"
        except ConfigError as exc:
            caps = f"unavailable: {exc}"
        print(f"  {name:18s} {caps}")
    _print_plugins({"strategy": STRATEGIES, "checker": CHECKERS, "node type": NODE_TYPES})
    return 0


def _print_plugins(registries: dict) -> None:
    """The plug-ins of ``bedtask nodes``: each entry point with its distribution; a broken one in one line."""
    rows = [(kind, *row) for kind, registry in registries.items() for row in registry.plugins()]
    if not rows:
        return
    print("plug-ins (entry points of installed packages):")
    for kind, name, dist, problem in rows:
        print(f"  broken: {problem}" if problem else f"  {kind:10s} {name:18s} {dist}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
