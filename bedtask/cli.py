"""The ``bedtask`` command line.

::

    bedtask run FILE [--driver NAME] [--strategy NAME] [--blanket NAME] [--rollouts N] [--seed S]
                     [--out DIR] [--images] [--max-ticks N] [--quiet]
    bedtask validate FILE...
    bedtask show FILE [--dot] [--ascii] [--wiring]
    bedtask replay RUN_DIR|ticks.jsonl [--rollout N] [--tree]
    bedtask summary RUN_DIR|results.jsonl...
    bedtask nodes

Exit status: 0 on success, 2 for a user error (bad file, option or name; one
line on stderr, never a traceback), 1 when the robot failed outside an action
(e.g. a reset), 130 when interrupted.
"""

from __future__ import annotations

import argparse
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
    r.add_argument("--quiet", action="store_true", help="no progress display")

    v = sub.add_parser("validate", help="check task files without running them")
    v.add_argument("files", nargs="+", metavar="FILE")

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

    sub.add_parser("nodes", help="list node types, pick-point strategies, coverage checkers and drivers")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bedtask`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.command is None:
        _parser().print_help(sys.stderr)
        return 2
    try:
        return {"run": _run, "validate": _validate, "show": _show, "replay": _replay, "summary": _summary,
                "nodes": _nodes}[args.command](args)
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


def _run(args) -> int:
    from .run import Overrides, Progress, is_sim, resolve, run_task
    from .trees import load

    task = load(args.file)
    if task.tree is None:
        raise ConfigError(f"{args.file}: has no 'tree:' to run (only sub-trees)")
    spec = resolve(task, Overrides(driver=args.driver, strategy=args.strategy, blanket=args.blanket,
                                   rollouts=args.rollouts, seed=args.seed, out=args.out, images=args.images,
                                   max_ticks=args.max_ticks))
    progress = Progress(quiet=args.quiet)
    if args.blanket is not None and not is_sim(spec.driver):
        progress.message(f"note: --blanket applies to simulated drivers only; {spec.driver} ignores it")
    result = run_task(task, spec, progress)
    print(result.summary, end="")
    print(f"wrote {result.files['results']}, {result.files['ticks']}, {result.files['summary']}"
          + (f", {Path(spec.out) / 'images'}/" if spec.images else ""))
    if result.interrupted:
        print(f"interrupted: {len(result.records)} finished rollout(s) kept", file=sys.stderr)
        return 130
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
    from .run import format_summary, read_results, summarise

    records = []
    for p in args.paths:
        records += read_results(p)
    print(format_summary(summarise(records)), end="")
    return 0


def _nodes(args) -> int:
    from .checkers import CHECKERS
    from .pickpoints import STRATEGIES
    from .registry import DRIVERS
    from .trees import NODE_TYPES

    print("node types:")
    for name in NODE_TYPES.names():
        nt = NODE_TYPES.get(name)
        params = ", ".join(f"{p}={'REQUIRED' if s.required else s.default!r}" for p, s in nt.params.items())
        print(f"  {name:18s} {nt.kind:10s} {nt.summary()}")
        if params:
            print(f"  {'':18s} {'':10s} params: {params}")
    print("pick-point strategies: " + ", ".join(STRATEGIES.names()))
    print("coverage checkers:     " + ", ".join(CHECKERS.names()))
    print("drivers:               " + ", ".join(DRIVERS.names()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
