"""The ``run:`` section of a task file (:class:`RunSpec`, its fields :data:`RUN_FIELDS`, :func:`parse_run`),
and the checks of the drivers' and strategies' parameters a file gives (:func:`check_params`), there and in
``SelectPickPoint`` nodes."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from ..nodespec import Param, at_least
from ..registry import DRIVERS, Registry
from .errors import TreeError, joined, kind_of, short, suggest
from .treenode import TreeNode
from .yamlfile import YMap


@dataclass
class RunSpec:
    """The ``run:`` section: how ``bedtask run`` runs the tree (every field has a default).

    ``drivers`` / ``strategies`` hold per-name parameters, used when that driver
    or strategy is the one chosen (so ``--strategy`` on the command line picks up
    the right ones).  ``lines`` maps each given field to its line, for errors.
    """

    driver: str = "sim-hsr"
    strategy: str = "oracle"
    blanket: str = "white"
    rollouts: int = 1
    seed: int = 0
    out: str | None = None
    max_ticks: int = 100_000
    tick_period: float | None = None
    max_wall: float | None = None
    images: bool = False
    on_fault: str = "stop"
    drivers: dict[str, dict] = field(default_factory=dict)
    strategies: dict[str, dict] = field(default_factory=dict)
    file: str | None = None
    lines: dict[str, int] = field(default_factory=dict)

    def line(self, name: str) -> int | None:
        """The line of field ``name`` in the file, if it was given there."""
        return self.lines.get(name)


RUN_FIELDS: dict[str, Param] = {
    "driver": Param("str", "sim-hsr", "the driver (robot) to run on: sim-hsr, sim-fetch, stub, ..."),
    "strategy": Param("str", "oracle", "the pick-point strategy"),
    "blanket": Param("str", "white", "the blanket preset, for simulated drivers (white, yb, teal)"),
    "rollouts": Param("int", 1, "how many rollouts", check=at_least(1)),
    "seed": Param("int", 0, "rollout r is reset with seed + r", check=at_least(0)),
    "out": Param("str", None, "output folder (default: runs/<file name>)", nullable=True),
    "max_ticks": Param("int", 100_000, "give a rollout up after this many ticks", check=at_least(1)),
    "tick_period": Param("float", None, "seconds per tick: each tick is padded to it (null: the driver's, and a "
                         "tick waiting for a pick point is padded to bedtask.run.WAIT_TICK_PERIOD)", nullable=True,
                         check=lambda v: None if 0 <= v < float("inf") else f"must be >= 0 seconds, got {v}"),
    "max_wall": Param("float", None, "give a rollout up after this many wall seconds (null: no limit)",
                      nullable=True, check=lambda v: None if v > 0 else f"must be > 0 seconds, got {v}"),
    "images": Param("bool", False, "save images of every attempt"),
    "on_fault": Param("str", "stop", "after a rollout the robot faulted in (status fault): stop the run "
                      "(exit 1) or go on with the next rollout; a fault in the reset stops it either way",
                      choices=("stop", "next")),
    "drivers": Param("mapping", None, "parameters per driver name", nullable=True),
    "strategies": Param("mapping", None, "parameters per strategy name", nullable=True),
}


def parse_run(doc: YMap, file: str) -> RunSpec:
    """The validated ``run:`` section of ``doc`` (defaults where absent)."""
    spec = RunSpec(file=file)
    if "run" not in doc:
        return spec
    raw = doc["run"]
    if not isinstance(raw, YMap):
        raise TreeError(f"'run' must be a mapping of run options, got {kind_of(raw)}", file, doc.line_of("run", True))
    for key, value in raw.items():
        _set_option(spec, raw, key, value, file)
    if spec.driver not in DRIVERS:
        raise TreeError(str(DRIVERS.unknown(spec.driver)), file, spec.line("driver"))
    for name in spec.drivers:
        if name not in DRIVERS:
            raise TreeError(f"run option 'drivers': {DRIVERS.unknown(name)}", file, raw["drivers"].line_of(name))
    for name, params in (raw.get("drivers") or {}).items():
        if params:
            check_params("driver", DRIVERS, str(name), params, file, raw["drivers"].line_of(name), build=True)
    check_strategy(spec, spec.strategy)
    for name, params in (raw.get("strategies") or {}).items():
        check_strategy(spec, str(name), params, raw["strategies"].line_of(name), build=True)
    return spec


def _set_option(spec: RunSpec, raw: YMap, key: Any, value: Any, file: str) -> None:
    """Check run option ``key`` against :data:`RUN_FIELDS` and set it on ``spec``."""
    if key not in RUN_FIELDS:
        raise TreeError(f"unknown run option {key!r}{suggest(key, RUN_FIELDS)} "
                        f"(accepted: {', '.join(RUN_FIELDS)})", file, raw.line_of(key))
    problem = RUN_FIELDS[key].problem(value)
    if problem:
        raise TreeError(f"run option {key!r}{joined(problem)}", file, raw.line_of(key, True))
    spec.lines[key] = raw.line_of(key, True)
    if key not in ("drivers", "strategies"):
        setattr(spec, key, value)
        return
    table = {}
    for name, params in (value or {}).items():
        if not isinstance(params, dict):
            raise TreeError(f"run option {key!r}: parameters of {name!r} must be a mapping, got "
                            f"{kind_of(params)}", file, value.line_of(name, True))
        table[str(name)] = dict(params)
    setattr(spec, key, table)


def check_strategy(spec: RunSpec, name: str, params: dict | None = None, line: int | None = None, *,
                   build: bool = False) -> None:
    """Check that strategy ``name`` exists and takes ``params``, as :func:`check_params` does."""
    strategies = _strategies()
    if name not in strategies:
        raise TreeError(str(strategies.unknown(name)), spec.file, line or spec.line("strategy"))
    check_params("strategy", strategies, name, params, spec.file, line, build=build)


def check_params(kind: str, registry: Registry, name: str, params: dict | None, file: str | None,
                 line: int | None, *, build: bool = False) -> None:
    """Check that the ``kind`` (``"strategy"``, ``"driver"``) registered in ``registry`` as ``name`` takes
    ``params``, as building it would, and raise :class:`TreeError` at the offending line (of each value, when
    ``params`` is a YAML mapping; else ``line``).

    The names are checked against the class's declared ``PARAMS`` (:class:`~bedtask.nodespec.Param` specs)
    or, without them, its signature; the values against the ``PARAMS``.  With ``build``, a strategy (unless
    its ``validate_by_building`` is false) or a driver whose ``validate_by_building`` is true is then built
    once, for a value or combination of values its constructor refuses.
    """
    if not params:
        return
    try:
        factory = registry.get(name)
    except ConfigError as exc:  # e.g. it needs a package that is not installed: run would refuse it too
        raise TreeError(str(exc), file, line) from None
    declared = getattr(factory, "PARAMS", None)
    if not isinstance(declared, dict):
        declared = None
    accepted = list(declared) if declared is not None else signature_params(factory)

    def where(p: Any, value: bool) -> int | None:
        return params.line_of(p, value) if isinstance(params, YMap) else line

    for p in params:
        if accepted is not None and p not in accepted:
            raise TreeError(f"{kind} {name!r} has no parameter {short(p)}{suggest(p, accepted)} "
                            f"(accepted: {', '.join(accepted) or 'none'})", file, where(p, False))
    for p, value in params.items():
        problem = declared[p].problem(value) if declared is not None else None
        if problem:
            raise TreeError(f"{kind} {name!r}: parameter {p!r}{joined(problem)}", file, where(p, True))
    # strategies are built once unless they say otherwise; drivers only when they say it is cheap (the stub)
    if build and getattr(factory, "validate_by_building", kind == "strategy"):
        if kind == "strategy":
            _build_strategy(name, params, file, line)
        else:
            _build_driver(registry, name, params, file, line)


def _build_driver(registry: Registry, name: str, params: dict, file: str | None, line: int | None) -> None:
    """Build driver ``name`` once (a cheap one), for a value or combination its constructor refuses."""
    from ..types import Side

    try:
        driver = registry.create(name, **dict(params))
        driver.reset(seed=0, side=Side.BOTTOM)
        driver.close()
    except ConfigError as exc:
        raise TreeError(f"driver {name!r}: {exc}", file, line) from None


def _build_strategy(name: str, params: dict, file: str | None, line: int | None) -> None:
    """Build strategy ``name`` once, for a combination of values its constructor refuses."""
    from ..pickpoints import make_strategy

    try:
        make_strategy(name, dict(params))
    except ConfigError as exc:
        raise TreeError(str(exc), file, line) from None


def signature_params(factory: Callable) -> list[str] | None:
    """The keyword arguments ``factory`` takes, or ``None`` if it takes any (``**kwargs``) or cannot tell."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    return [p for p in sig.parameters if p not in ("self", "args", "kwargs")]


def check_node_strategies(tree: TreeNode) -> None:
    """Check the ``strategy`` and ``params`` of every ``SelectPickPoint`` that names its own strategy, and the
    ``params`` of every ``CheckCoverage``'s checker, against their declared ``PARAMS`` (built-in or plug-in)."""
    from ..checkers import CHECKERS

    for node in tree.walk():
        kind, registry, key = {"SelectPickPoint": ("strategy", _strategies(), "strategy"),
                               "CheckCoverage": ("coverage checker", CHECKERS, "checker")
                               }.get(node.type.name, (None, None, None))
        name = node.params.get(key, "image" if key == "checker" else None) if kind else None
        if isinstance(name, str):
            params = node.params.get("params")
            check_params(kind, registry, name, params if isinstance(params, dict) else None,
                         getattr(params, "file", None) or node.file, node.line, build=kind == "strategy")


def _strategies() -> Registry:
    from ..pickpoints import STRATEGIES  # imported when first needed, not with the trees

    return STRATEGIES
