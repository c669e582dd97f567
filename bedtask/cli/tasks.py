"""The commands on task files and runs: ``run``, ``validate``, ``test``, ``show``, ``replay``, ``summary``
and ``nodes`` (:data:`COMMANDS`)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError
from .messages import fail, note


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
    from ..run import default_out, run_tree
    from ..trees import load

    task = load(args.file)
    result = run_tree(task, driver=args.driver, strategy=args.strategy, blanket=args.blanket,
                      rollouts=args.rollouts, seed=args.seed, out=args.out or default_out(task), images=args.images,
                      max_ticks=args.max_ticks, tick_period=args.tick_period, max_wall=args.max_wall,
                      on_fault=args.on_fault, params=_key_values(args.param, "--param"), workers=args.workers,
                      ray_address=args.ray_address, note=note, progress=not args.quiet,
                      existing="resume" if args.resume else "overwrite" if args.overwrite else "refuse",
                      dry_run=args.dry_run,
                      keep_records=False)  # the rows are in the files: memory stays flat however many
    print(result.summary, end="")
    print(result.wrote_line())
    if result.interrupted:
        print(f"interrupted: {result.count} finished rollout(s) kept", file=sys.stderr)
        return 130
    if result.fault is not None:
        return fail(f"the robot faulted in rollout {result.fault['rollout']}: {result.fault['line']}", 1)
    return 0


def _validate(args) -> int:
    from ..trees import load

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
    from ..testing import run_scenario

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
    from ..trees import ascii_or_unicode_tree, load, to_dot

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
    from ..run import replay

    replay(args.path, rollout=args.rollout, tree=args.tree)
    return 0


def _summary(args) -> int:
    from ..run import format_summary, read_results, read_run, read_timing, results_path, summarise, with_timing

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


def _nodes(args) -> int:
    from ..checkers import CHECKERS
    from ..pickpoints import STRATEGIES
    from ..registry import DRIVERS, driver_capabilities
    from ..trees import NODE_TYPES, markdown
    from ..trees.display import usable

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


#: The commands of this module, by name: each takes the parsed arguments and returns the exit status.
COMMANDS = {"run": _run, "validate": _validate, "show": _show, "replay": _replay, "summary": _summary,
            "nodes": _nodes, "test": _test}
