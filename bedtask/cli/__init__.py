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
    bedtask causes [--factor NAME[=L1,L2]]... [--robots hsr,fetch] [--methods oracle,analytic,learned] [--rollouts N]
                   [--seed S] [--blanket NAME] [--check net|image] [--tree FILE] [--out DIR] [--workers N] ...
    bedtask calibrate --param NAME[=LOW:HIGH|=A,B]... [--trials N] [--sampler-seed S] [--held-out LIST]
                      [--rgb-model FILE] [--methods ...] [--rollouts N] [--seed S] [--out DIR] [--workers N] ...

Exit status: 0 on success, 2 for a user error (bad file, option or name; one
line on stderr, never a traceback), 1 when the robot faulted (``run``: the faulted
rollout's row written, then one line ``error: the robot faulted in rollout R: ...``,
unless the file's ``on_fault: next`` or ``--on-fault next`` goes on) or failed
outside an action, 130 when interrupted.
"""

from __future__ import annotations

import sys

from ..calibrate import cli as studies
from ..errors import BedtaskError, ConfigError, DriverError
from . import learning, tasks
from .messages import fail
from .parser import build_parser, plugin_commands

#: Every command of bedtask's own, by name (plug-ins add theirs: :func:`plugin_commands`).
COMMANDS = {**tasks.COMMANDS, **learning.COMMANDS, **studies.COMMANDS}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bedtask`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.command is None:
        build_parser().print_help(sys.stderr)
        return 2
    plugins = plugin_commands()
    try:
        if args.command in plugins:
            return plugins[args.command].run(args)
        return COMMANDS[args.command](args)
    except ConfigError as exc:
        return fail(str(exc))
    except DriverError as exc:
        return fail(f"the robot failed: {exc.reason}: {exc}", 1)
    except BedtaskError as exc:
        return fail(str(exc), 1)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `bedtask replay ... | head`
        return 0


__all__ = ["COMMANDS", "build_parser", "main", "plugin_commands"]
