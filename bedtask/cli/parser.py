"""The ``bedtask`` command line's parser: :func:`build_parser`, one function per command's arguments, and the
commands other packages add (:func:`plugin_commands`)."""

from __future__ import annotations

import argparse


class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors as one line and exit status 2."""

    def error(self, message: str):  # noqa: D102 - argparse hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _add_workers(p: argparse.ArgumentParser, what: str) -> None:
    """``--workers`` and ``--ray-address``: where the tasks run (:class:`bedtask.run.parallel.Engine`)."""
    w = p.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N",
                   help=f"run the {what} in N worker processes on a local Ray (default: one per core for a "
                        "simulated robot, else 1; 1 runs them in this process; at most one per core)")
    w.add_argument("--ray-address", metavar="ADDRESS",
                   help=f"run the {what} on the Ray cluster at ADDRESS (host:port of its head, or 'auto'; "
                        "an unreachable one is given up after $BEDTASK_RAY_CONNECT_TIMEOUT seconds, default 30)")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``bedtask`` and all its commands, those of plug-ins included (usage errors are one line
    and exit status 2)."""
    p = _Parser(prog="bedtask", description="Robot bed-making: behaviour trees, pick-point strategies, robots.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _run_arguments(sub)
    _validate_arguments(sub)
    _test_arguments(sub)
    _show_arguments(sub)
    _replay_arguments(sub)
    _summary_arguments(sub)
    _nodes_arguments(sub)
    _collect_arguments(sub)
    _relabel_arguments(sub)
    _import_bag_arguments(sub)
    _verify_arguments(sub)
    _train_arguments(sub)
    _finetune_arguments(sub)
    _evaluate_arguments(sub)
    _study_arguments(sub)
    for name, command in plugin_commands().items():
        command.add_arguments(sub.add_parser(name, help=command.HELP, description=command.DESCRIPTION))
    return p


def _run_arguments(sub) -> None:
    """The arguments of ``bedtask run``."""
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


def _validate_arguments(sub) -> None:
    """The arguments of ``bedtask validate``."""
    v = sub.add_parser("validate", help="check task files without running them")
    v.add_argument("files", nargs="+", metavar="FILE")


def _test_arguments(sub) -> None:
    """The arguments of ``bedtask test``."""
    te = sub.add_parser("test", help="run scenarios: a tree on a scripted robot, checked against expectations",
                        description="Run each SCENARIO (a driver script, node substitutions and the expected "
                                    "outcome) on the tree of FILE (default: the scenario's tree:) with the stub "
                                    "driver. Exit status 0 when every expectation holds, 1 when one fails (the "
                                    "line names it and the tick it failed at), 2 for bad input.")
    te.add_argument("file", metavar="FILE", nargs="?", help="the task file (default: each scenario's tree:)")
    te.add_argument("--scenario", "-s", nargs="+", required=True, metavar="SCENARIO", help="scenario files")
    te.add_argument("--verbose", "-v", action="store_true", help="print the driver's actions of each scenario")


def _show_arguments(sub) -> None:
    """The arguments of ``bedtask show``."""
    s = sub.add_parser("show", help="print a task file's tree as text or Graphviz dot")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--dot", action="store_true", help="Graphviz dot text instead (render: dot -Tsvg)")
    s.add_argument("--ascii", action="store_true", help="ASCII instead of Unicode")
    s.add_argument("--wiring", action="store_true", help="also list blackboard keys and who writes/reads them")


def _replay_arguments(sub) -> None:
    """The arguments of ``bedtask replay``."""
    rp = sub.add_parser("replay", help="print a run's tick log (status transitions) as text")
    rp.add_argument("path", metavar="RUN_DIR|ticks.jsonl")
    rp.add_argument("--rollout", type=int, metavar="N", help="only rollout N")
    rp.add_argument("--tree", action="store_true", help="draw the tree with statuses after every tick")


def _summary_arguments(sub) -> None:
    """The arguments of ``bedtask summary``."""
    sm = sub.add_parser("summary", help="the summary table of one or more runs")
    sm.add_argument("paths", nargs="+", metavar="RUN_DIR|results.jsonl")


def _nodes_arguments(sub) -> None:
    """The arguments of ``bedtask nodes``."""
    nd = sub.add_parser("nodes", help="list node types, pick-point strategies, coverage checkers and drivers")
    nd.add_argument("--markdown", action="store_true",
                    help="Markdown tables of their parameters instead (the docs' generated tables)")
    nd.add_argument("--section", choices=("node-types", "strategies", "checkers"),
                    help="with --markdown: only node types, strategies or checkers")
    nd.add_argument("--name", action="append", metavar="NAME", help="with --section: only this one (repeatable)")


def _collect_arguments(sub) -> None:
    """The arguments of ``bedtask collect``."""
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


def _relabel_arguments(sub) -> None:
    """The arguments of ``bedtask relabel``."""
    rl = sub.add_parser("relabel", help="label a collected dataset again with the current labeller",
                        description="Find the red mark in every frame's RGB image again (e.g. after the "
                                    "labeller changed) and rewrite the manifest's label columns; the old "
                                    "manifest is kept beside it. Not while `bedtask collect` writes there.")
    rl.add_argument("data", metavar="DATA", help="dataset folder")
    rl.add_argument("--dry-run", action="store_true", help="only count what would change")


def _import_bag_arguments(sub) -> None:
    """The arguments of ``bedtask import-bag``."""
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
                         "its long axis (rad), as the ROS drivers' bed_pose (docs/reference/robots.md)")
    ib.add_argument("--fixed-frame", metavar="FRAME",
                    help="the tf frame --bed-pose is given in (default: map, or odom when a bag has no map frame)")
    ib.add_argument("--tf-tolerance", type=float, default=0.1, metavar="S",
                    help="a frame whose camera pose has no tf message within S seconds of its stamp is kept "
                         "unlabelled (default 0.1); between two messages the pose is interpolated")
    ib.add_argument("--camera-pose", metavar="EX,EY,EZ,AX,AY,AZ",
                    help="instead of tf: the head camera's eye and look-at point in the bed frame, metres, for "
                         "every frame")


def _verify_arguments(sub) -> None:
    """The arguments of ``bedtask verify``."""
    vf = sub.add_parser("verify", help="check a collected dataset: manifest rows, images, meta.json",
                        description="Check every row of DATA's manifest (every column, no duplicate sample id, "
                                    "both images present, values of their kind) and meta.json; with --deep also "
                                    "decode every image and check its size. One line per problem; exit status 0 "
                                    "when there is none, 2 otherwise.")
    vf.add_argument("data", metavar="DATA", help="dataset folder")
    vf.add_argument("--deep", action="store_true", help="also decode every image and check its size against its row")
    vf.add_argument("--max-lines", type=int, default=20, metavar="N",
                    help="print at most N problems (default 20), then how many more there are")


def _train_arguments(sub) -> None:
    """The arguments of ``bedtask train``."""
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


def _finetune_arguments(sub) -> None:
    """The arguments of ``bedtask finetune``."""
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


def _evaluate_arguments(sub) -> None:
    """The arguments of ``bedtask evaluate``."""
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


def _study_arguments(sub) -> None:
    """The arguments of ``bedtask causes`` and ``bedtask calibrate`` (:mod:`bedtask.calibrate.cli`)."""
    from ..calibrate import cli

    cli.add_causes_arguments(sub.add_parser("causes", help=cli.CAUSES_HELP, description=cli.CAUSES_DESCRIPTION))
    cli.add_calibrate_arguments(sub.add_parser("calibrate", help=cli.CALIBRATE_HELP,
                                               description=cli.CALIBRATE_DESCRIPTION))


def plugin_commands() -> dict:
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

