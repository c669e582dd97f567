"""The command lines of ``bedtask causes`` and ``bedtask calibrate`` (registered in :mod:`bedtask.cli.parser`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from ..errors import ConfigError
from ..fileio import write_atomic
from .arms import METHODS, ROBOTS, default_tree, folder_runner, parse_list
from .factors import FACTORS, factor, parse_factors, parse_level

CAUSES_HELP = "vary simulation choices one at a time on the same seeds and measure each one's effect"
CAUSES_DESCRIPTION = (
    "For each robot and method, run the default simulation and, on the same seeds, each --factor at each of "
    "its levels with everything else at its default; report each level's effect on end coverage and grasps per "
    "rollout (the mean per-seed difference with a 95 % interval) in OUT/causes.md and OUT/causes.json. "
    f"Resumable: the same command again runs only what is missing. Factors: {', '.join(FACTORS)}; or any "
    "SECTION.FIELD of the simulated robots' physics, grasp, sensor, robot and material settings.")
CALIBRATE_HELP = "fit a few simulation values to the paper's HSR main result and judge them on held-out figures"
CALIBRATE_DESCRIPTION = (
    "Fit at most five --param values with Optuna (TPE, seeded) to the paper's HSR white-blanket end coverage and "
    "grasps of the methods, then measure the defaults and the best values on those figures and on the ones not "
    "fitted to (--held-out); recommend the values as new defaults only when both get closer to the paper. "
    "Changes no default: writes OUT/calibration.md and OUT/calibration.json. Resumable (OUT/study.db).")


def _common(p: argparse.ArgumentParser, out: str) -> None:
    p.add_argument("--out", default=out, metavar="DIR", help=f"where the runs and the report go (default: {out})")
    p.add_argument("--rollouts", type=int, default=24, metavar="N",
                   help="seeds per arm (default 24, the paper's HSR rollouts per method)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="the first seed (default 0)")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated, some of {', '.join(METHODS)} (default: all three)")
    p.add_argument("--check", default="net", choices=("net", "image"),
                   help="the coverage check: net (the success network, as the paper; default) or image")
    p.add_argument("--tree", metavar="FILE", help="the task file (default: the paper's for --check)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    w = p.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N",
                   help="rollouts in N worker processes on a local Ray (default: one per core; 1: in this process)")
    w.add_argument("--ray-address", metavar="ADDRESS", help="rollouts on the Ray cluster at ADDRESS")


def add_causes_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--factor", action="append", default=[], metavar="NAME[=L1,L2]",
                   help="a factor and the levels to try (default: its own levels); repeatable; 'all': every "
                        "listed factor at its own levels")
    p.add_argument("--robots", default=",".join(ROBOTS), help="comma-separated: hsr, fetch (default: both)")
    p.add_argument("--blanket", default="white", help="the blanket preset (default white)")
    p.add_argument("--figures", metavar="FILE",
                   help="also write the two tables as a figures file that docs pages include "
                        "(e.g. docs/reference/figures/causes.json)")
    _common(p, "runs/causes")


def add_calibrate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--param", action="append", default=[], metavar="NAME[=LOW:HIGH|=A,B]",
                   help="a value to fit, in its range (default: the factor's own) or among levels; repeatable, "
                        "at most 5")
    p.add_argument("--trials", type=int, default=30, metavar="N", help="Optuna trials in all (default 30)")
    p.add_argument("--sampler-seed", type=int, default=0, metavar="S", help="the TPE sampler's seed (default 0)")
    p.add_argument("--held-out", default="fetch,yb,teal,timing", metavar="LIST",
                   help="the figures not fitted to, some of fetch, yb, teal, rgb, timing (default: all but rgb)")
    p.add_argument("--rgb-model", metavar="FILE", help="the RGB grasp network, for --held-out rgb")
    p.add_argument("--fresh-seed", type=int, metavar="S",
                   help="also measure the fitted figures, before and after, on --rollouts seeds from S, which no trial "
                        "ran (default: right after the fit's seeds; -1: not at all)")
    _common(p, "runs/calibrate")


def _check_sizes(args) -> None:
    if args.rollouts < 1:
        raise ConfigError(f"--rollouts must be at least 1, got {args.rollouts}")
    if getattr(args, "trials", 1) < 1:
        raise ConfigError(f"--trials must be at least 1, got {args.trials}")
    if args.tree is not None and not Path(args.tree).is_file():
        raise ConfigError(f"--tree {args.tree}: no such file")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder")


@contextlib.contextmanager
def _engine(args):
    import importlib.util

    from ..run.parallel import Engine, local_workers

    workers = local_workers(args.workers, lambda line: print(line, file=sys.stderr))
    if args.ray_address is not None:
        engine = Engine(address=args.ray_address)
    elif workers == 1 or (workers is None and importlib.util.find_spec("ray") is None):
        engine = None  # here, one rollout after another
    else:
        engine = Engine(workers=workers)  # default: one per core
    with engine or contextlib.nullcontext():
        yield engine


def command_line(name: str, args: argparse.Namespace) -> str:
    """The whole command that reruns ``args`` (every option written out, defaults included): the report's
    record of what made it."""
    words = ["bedtask", name]
    for key, value in vars(args).items():
        option = "--" + key.replace("_", "-")
        if key == "command" or value is None or value is False:
            continue
        if value is True:
            words.append(option)
        elif isinstance(value, list):
            for v in value:
                words += [option, str(v)]
        else:
            words += [option, str(value)]
    return shlex.join(words)


def run_causes(args) -> int:
    from ..reproduce.figures import write_figures
    from .causes import Causes, defaults_table, effects_table, markdown

    _check_sizes(args)
    factors = parse_factors(args.factor)
    if not factors:
        raise ConfigError("give the factors to vary: --factor NAME[=L1,L2] (e.g. --factor stop_force=6,12)")
    robots = parse_list("--robots", args.robots, ROBOTS)
    methods = parse_list("--methods", args.methods, METHODS)
    tree = Path(args.tree) if args.tree else default_tree(args.check)
    out, command = Path(args.out), command_line("causes", args)
    say = (lambda _: None) if args.quiet else (lambda line: print(line, file=sys.stderr))
    with _engine(args) as engine:
        study = Causes(factors, robots, methods, args.seed, args.rollouts, folder_runner(out / "runs", tree, engine),
                       args.blanket, say)
        study.run()
    write_atomic(out / "causes.json", json.dumps(study.to_json(command), indent=2) + "\n")
    write_atomic(out / "causes.md", markdown(study, command))
    print(f"wrote {out / 'causes.md'}, {out / 'causes.json'}")
    if args.figures:
        tables = {"defaults": {"text": "\n" + "\n".join(defaults_table(study)) + "\n"},
                  "effects": {"text": "\n" + "\n".join(effects_table(study)) + "\n"}}
        write_figures(Path(args.figures), tables, {"made_by": command})
        print(f"wrote {args.figures}")
    return 0


def parse_params(items: list[str]) -> list:
    """``--param NAME[=LOW:HIGH | =A,B]`` as (factor, levels), the factor's range replaced where one is given."""
    out = []
    for item in items:
        name, eq, text = item.partition("=")
        f = factor(name.strip())
        if any(g.name == f.name for g, _ in out):
            raise ConfigError(f"--param {f.name} is given twice")
        levels: tuple = ()
        if eq and ":" in text:
            if isinstance(f.default, str):
                raise ConfigError(f"--param {f.name} takes levels (A,B), not a range")
            lo, _, hi = text.partition(":")
            try:
                low, high = float(lo), float(hi)
            except ValueError:
                raise ConfigError(f"--param {item!r}: LOW:HIGH must be two numbers") from None
            if not low < high or (f.log and low <= 0):
                raise ConfigError(f"--param {item!r}: LOW must be below HIGH" + (" and above 0" if f.log else ""))
            f = replace(f, low=low, high=high)
        elif eq:
            levels = tuple(parse_level(t.strip()) for t in text.split(","))
            f = replace(f, low=None, high=None)
        out.append((f, levels))
    return out


def run_calibrate(args) -> int:
    import importlib.util

    from .calibration import Calibration
    from .fit import HELD_OUT, check_params, fitted_targets, held_out_targets

    if importlib.util.find_spec("optuna") is None:
        raise ConfigError("bedtask calibrate needs Optuna: pip install 'bedtask[research]' (bash scripts/setup.sh "
                          "installs it)")
    _check_sizes(args)
    params = parse_params(args.param)
    check_params(params)
    methods = parse_list("--methods", args.methods, METHODS)
    groups = parse_list("--held-out", args.held_out, HELD_OUT)
    if args.rgb_model is not None and not Path(args.rgb_model).is_file():
        raise ConfigError(f"--rgb-model {args.rgb_model}: no such file")
    fitted, held = fitted_targets(methods), held_out_targets(groups, methods, args.rgb_model)
    tree = Path(args.tree) if args.tree else default_tree(args.check)
    out = Path(args.out)
    fresh = args.seed + args.rollouts if args.fresh_seed is None else None if args.fresh_seed == -1 else args.fresh_seed
    if fresh is not None and fresh < args.seed + args.rollouts and fresh + args.rollouts > args.seed:
        raise ConfigError(f"--fresh-seed {fresh}: its seeds overlap the fit's ({args.seed}.."
                          f"{args.seed + args.rollouts - 1}); give one from {args.seed + args.rollouts}")
    say = (lambda _: None) if args.quiet else (lambda line: print(line, file=sys.stderr))
    with _engine(args) as engine:
        report = Calibration(out, params, fitted, held, folder_runner(out / "runs", tree, engine), args.seed,
                             args.rollouts, args.trials, args.sampler_seed, command_line("calibrate", args), say,
                             fresh).run()
    print(report["decision"])
    print(f"wrote {out / 'calibration.md'}, {out / 'calibration.json'}")
    return 0


COMMANDS = {"causes": run_causes, "calibrate": run_calibrate}
