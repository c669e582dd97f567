"""Scenario files: a tree, a driver script, node substitutions and the expected outcome, checked tick by tick.

A scenario (``bedtask test TREE --scenario SCENARIO.yaml``)::

    version: 1
    name: a grasp that always misses          # default: the file's name
    tree: ../bed_making.yaml                  # relative to this file; the command line's TREE wins
    strategy: oracle                          # default: the tree file's run strategy
    strategy_params: {}
    seed: 0
    max_ticks: 2000
    driver:                                   # the stub driver's script (drivers/stub/)
      outcomes: [miss]
    substitute:                               # node -> test double (name, type or path; * and ? match)
      "Coverage at start": SUCCESS
    expect:
      status: SUCCESS                         # the root's final status
      attempts: {bottom: 4, top: 4}           # attempts recorded per side
      covered: {bottom: false, top: false}    # whether a side's check passed
      failure: {reason: grasp_missed}         # fields of /bed/failure at the end
      blackboard: {/bed/side: top}            # blackboard values at the end
      actions: [move bottom, grasp_pull, grasp_pull, grasp_pull, grasp_pull,
                move top, grasp_pull, grasp_pull, grasp_pull, grasp_pull]

``actions`` is compared with the driver's calls of the kinds it names (its
first words: ``move SIDE``, ``grasp_pull``, ``observe``, ``observe_top``,
``release``, ``cancel ACTION``), in order.  Expectations are checked after every
tick, so a scenario fails at the tick where it first goes wrong (an attempt
too many, an action out of order), and the rest at the end.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from py_trees.common import Status

from ..run import FAILURE_KEY
from ..trees import TreeError, YList, YMap, load_yaml
from ..types import Side
from .arguments import SetupError, as_status, misuse
from .asserts import same
from .harness import ACTIONS, TreeRun, load_tree, still_running

FIELDS = ("version", "name", "description", "tree", "strategy", "strategy_params", "seed", "max_ticks", "driver",
          "substitute", "expect")
EXPECT = ("status", "attempts", "covered", "failure", "blackboard", "actions")
#: The fields of ``/bed/failure``.
FAILURE_FIELDS = ("node", "reason", "detail")


@dataclass
class Expectation:
    """One expected fact: ``what`` (e.g. ``attempts.bottom``), its value and the line it was written on."""

    what: str
    value: Any
    line: int


@dataclass
class Scenario:
    """A parsed scenario file."""

    path: str
    name: str
    tree: str | None
    strategy: str | None = None
    strategy_params: dict = field(default_factory=dict)
    seed: int = 0
    max_ticks: int = 2000
    driver: dict = field(default_factory=dict)
    substitute: dict = field(default_factory=dict)
    expect: list[Expectation] = field(default_factory=list)
    lines: dict[str, int] = field(default_factory=dict)
    #: the line of each substitution rule
    rule_lines: dict[str, int] = field(default_factory=dict)


@dataclass
class ScenarioResult:
    """What running a scenario gave: passed, or the first expectation that failed and the tick it failed at."""

    scenario: Scenario
    passed: bool
    ticks: int
    message: str = ""
    tick: int | None = None
    run: TreeRun | None = None

    def line(self) -> str:
        """One line for the terminal."""
        if self.passed:
            return f"ok    {self.scenario.name} ({self.ticks} ticks)"
        return f"FAIL  {self.scenario.name}: {self.message}"


def _plain(value: Any) -> Any:
    """YAML containers as plain dicts and lists (for comparing with blackboard values)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _check_int(value: Any, what: str, lo: int, file: str, line: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise TreeError(f"{what} must be an integer >= {lo}, got {value!r}", file, line)
    return value


def _side_table(raw: Any, what: str, kind: type, file: str, line: int) -> list[Expectation]:
    if not isinstance(raw, YMap):
        raise TreeError(f"expect.{what} must map sides (bottom, top) to values, got {raw!r}", file, line)
    out = []
    for side, value in raw.items():
        try:
            name = Side.parse(side).value
        except ValueError:
            raise TreeError(f"expect.{what}: unknown side {side!r} (sides: bottom, top)", file,
                            raw.line_of(side)) from None
        vline = raw.line_of(side, True)
        if kind is int:
            _check_int(value, f"expect.{what}.{name}", 0, file, vline)
        elif not isinstance(value, bool):
            raise TreeError(f"expect.{what}.{name} must be true or false, got {value!r}", file, vline)
        out.append(Expectation(f"{what}.{name}", value, vline))
    return out


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file; ``TreeError`` (``file:line: message``) on any problem."""
    if not isinstance(path, str | os.PathLike):
        raise misuse("path", "a scenario file's path (a str or a Path)", path)
    file = str(Path(path))
    doc = load_yaml(file)
    if not isinstance(doc, YMap):
        raise TreeError("a scenario must be a mapping with 'expect:' (and 'tree:', 'driver:', ...)", file, 1)
    if doc.get("version", 1) != 1:
        raise TreeError(f"unsupported version {doc['version']!r} (this bedtask reads version 1)", file,
                        doc.line_of("version", True))
    if isinstance(doc.get("tree"), YMap) or "run" in doc or "subtrees" in doc:
        raise TreeError("this is a task file, not a scenario (give the task file before --scenario)", file, 1)
    for key in doc:
        if key not in FIELDS:
            raise TreeError(f"unknown scenario key {key!r} (accepted: {', '.join(FIELDS)})", file, doc.line_of(key))
    if "expect" not in doc:
        raise TreeError("a scenario needs 'expect:' (what the run must show)", file, doc.line)
    lines = {k: doc.line_of(k, True) for k in doc}
    sc = Scenario(file, str(doc.get("name") or Path(file).stem), None, lines=lines)
    if "tree" in doc:
        if not isinstance(doc["tree"], str):
            raise TreeError(f"'tree' must be a task file's path, got {doc['tree']!r}", file, lines["tree"])
        sc.tree = str(Path(file).parent / doc["tree"])
    if "strategy" in doc:
        if not isinstance(doc["strategy"], str):
            raise TreeError(f"'strategy' must be a strategy name, got {doc['strategy']!r}", file, lines["strategy"])
        sc.strategy = doc["strategy"]
    for key in ("strategy_params", "driver", "substitute"):
        if key in doc:
            if not isinstance(doc[key], YMap):
                raise TreeError(f"'{key}' must be a mapping, got {doc[key]!r}", file, lines[key])
            setattr(sc, key, _plain(doc[key]))
            if key == "substitute":
                sc.rule_lines = {str(k): doc[key].line_of(k) for k in doc[key]}
    if "seed" in doc:
        sc.seed = _check_int(doc["seed"], "'seed'", 0, file, lines["seed"])
    if "max_ticks" in doc:
        sc.max_ticks = _check_int(doc["max_ticks"], "'max_ticks'", 1, file, lines["max_ticks"])
    sc.expect = _expectations(doc["expect"], file, lines["expect"])
    return sc


def _expectations(raw: Any, file: str, line: int) -> list[Expectation]:
    if not isinstance(raw, YMap) or not raw:
        raise TreeError(f"'expect' must map expectations ({', '.join(EXPECT)}) to values", file, line)
    out: list[Expectation] = []
    for key, value in raw.items():
        vline = raw.line_of(key, True)
        if key not in EXPECT:
            raise TreeError(f"unknown expectation {key!r} (accepted: {', '.join(EXPECT)})", file, raw.line_of(key))
        if key == "status":
            try:
                status = as_status(value)
            except ValueError as exc:
                raise TreeError(f"expect.status: {exc}", file, vline) from None
            if status not in (Status.SUCCESS, Status.FAILURE):
                raise TreeError(f"expect.status: a tree ends SUCCESS or FAILURE, got {value!r}", file, vline)
            out.append(Expectation("status", status, vline))
        elif key in ("attempts", "covered"):
            out += _side_table(value, key, int if key == "attempts" else bool, file, vline)
        elif key in ("failure", "blackboard"):
            if not isinstance(value, YMap):
                raise TreeError(f"expect.{key} must be a mapping, got {value!r}", file, vline)
            for k, v in value.items():
                if key == "failure" and k not in FAILURE_FIELDS:
                    raise TreeError(f"expect.failure: /bed/failure has no field {k!r} (fields: "
                                    f"{', '.join(FAILURE_FIELDS)})", file, value.line_of(k))
                out.append(Expectation(f"{key}.{k}", _plain(v), value.line_of(k, True)))
        else:
            out.append(Expectation("actions", _actions(value, file, vline), vline))
    return out


def _actions(value: Any, file: str, line: int) -> list[str]:
    if not isinstance(value, YList) or not value:
        raise TreeError("expect.actions must list at least one action (move bottom, grasp_pull, ...)", file, line)
    out = []
    for i, raw in enumerate(value):
        words = str(raw).split() if isinstance(raw, str) else []
        iline = value.item_lines[i]
        if not words or words[0] not in ACTIONS:
            raise TreeError(f"expect.actions: unknown action {raw!r} (actions: {', '.join(ACTIONS)})", file, iline)
        takes = ACTIONS[words[0]]
        if (len(words) != 2 or words[1] not in takes) if takes else len(words) != 1:
            form = f"{words[0]} {'|'.join(takes)}" if takes else words[0]
            raise TreeError(f"expect.actions: write {form!r}, got {raw!r}", file, iline)
        out.append(" ".join(words))
    return out


def _show(value: Any) -> str:
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


_UNSET = object()


class _Checker:
    """Checks a scenario's expectations against a run, after each tick (``during``) and at the end (``final``)."""

    def __init__(self, sc: Scenario, run: TreeRun) -> None:
        self.sc, self.run = sc, run

    def fail(self, e: Expectation, tick: int, message: str) -> tuple[str, int]:
        return f"{self.sc.path}:{e.line}: expect.{e.what} failed at tick {tick}: {message}", tick

    def during(self) -> tuple[str, int] | None:
        tick = self.run.ticks
        for e in self.sc.expect:
            if e.what.startswith("attempts."):
                n = self.run.attempts(e.what.split(".")[1])
                if n > e.value:
                    return self.fail(e, tick, f"expected {e.value} attempt(s), attempt {n} ended")
            elif e.what == "actions":
                problem = self._actions(e)
                if problem is not None and problem[1] is not None:
                    return self.fail(e, problem[1], problem[0])
        return None

    def _actions(self, e: Expectation) -> tuple[str, int | None] | None:
        kinds = tuple({a.split()[0] for a in e.value})
        actual = [(a, t) for a, t in self.run.action_ticks() if a.split()[0] in kinds]
        for i, (a, t) in enumerate(actual):
            if i >= len(e.value):
                return f"action {i + 1} was {a!r}, after the {len(e.value)} expected", t
            if a != e.value[i]:
                return f"action {i + 1} was {a!r}, expected {e.value[i]!r}", t
        if len(actual) < len(e.value):
            return f"{len(actual)} action(s) of {len(e.value)}; the next expected was {e.value[len(actual)]!r}", None
        return None

    def final(self) -> tuple[str, int] | None:
        run, tick = self.run, self.run.ticks
        for e in self.sc.expect:
            kind, _, key = e.what.partition(".")
            if kind == "status":
                if run.status != e.value:
                    return self.fail(e, tick, f"the tree ended {run.status.name}, expected {e.value.name}")
            elif kind == "attempts":
                n = run.attempts(key)
                if n != e.value:
                    return self.fail(e, tick, f"{n} attempt(s) on the {key} side, expected {e.value}")
            elif kind == "covered":
                if run.covered(key) != e.value:
                    got = "covered" if run.covered(key) else "not covered"
                    return self.fail(e, tick, f"the {key} side was {got}, expected covered: {str(e.value).lower()}")
            elif kind == "failure":
                failure = run.blackboard(FAILURE_KEY, None) or {}
                if not same(e.value, failure.get(key)):
                    return self.fail(e, tick, f"/bed/failure {key} is {_show(failure.get(key))}, expected "
                                              f"{_show(e.value)}")
            elif kind == "blackboard":
                actual = run.blackboard(key, _UNSET)
                if actual is _UNSET:
                    written = ", ".join(sorted(run.task.wiring())) or "none"
                    return self.fail(e, tick, f"{key} is not set (keys this tree writes: {written})")
                if not same(e.value, actual):
                    return self.fail(e, tick, f"{key} is {_show(actual)}, expected {_show(e.value)}")
            elif kind == "actions":
                problem = self._actions(e)
                if problem is not None:
                    return self.fail(e, problem[1] or tick, problem[0])
        return None


def run_scenario(scenario: Scenario | str | Path, tree: str | Path | None = None) -> ScenarioResult:
    """Run a scenario (a :class:`Scenario` or its file) on the stub driver; ``tree`` overrides its ``tree:``.

    Bad input (the scenario, the tree, the script, a substitution that matches
    no node) raises :class:`~bedtask.trees.TreeError` (``file:line: message``);
    a failed expectation is a result.  The run's blackboard values stay
    readable in ``result.run``; the global blackboard is cleared after it.
    """
    if not isinstance(scenario, Scenario | str | os.PathLike):
        raise misuse("scenario", "a Scenario or a scenario file's path", scenario)
    if tree is not None and not isinstance(tree, str | os.PathLike):
        raise misuse("tree", "a task file's path (a str or a Path) or None", tree)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    run = _setup(sc, tree)
    checker = _Checker(sc, run)
    try:
        while run.ticks < sc.max_ticks:
            run.tick_once()
            problem = checker.during()
            if problem is not None:
                return ScenarioResult(sc, False, run.ticks, problem[0], problem[1], run)
            if run.ended:
                break
        else:
            message = still_running(run.root, run.ticks)
            run.stop()
            where = f"{sc.path}:{sc.lines['max_ticks']}" if "max_ticks" in sc.lines else sc.path
            return ScenarioResult(sc, False, run.ticks, f"{where}: max_ticks: {message}", run.ticks, run)
        problem = checker.final()
    finally:
        run.close()
    if problem is not None:
        return ScenarioResult(sc, False, run.ticks, problem[0], problem[1], run)
    return ScenarioResult(sc, True, run.ticks, run=run)


def _setup(sc: Scenario, tree: str | Path | None) -> TreeRun:
    """The scenario's run; a problem becomes a ``TreeError`` at the scenario key it comes from."""
    tree_file = str(tree) if tree is not None else sc.tree
    if tree_file is None:
        raise TreeError("no tree: give the scenario a 'tree:' or name the task file on the command line", sc.path,
                        sc.lines.get("expect"))
    if not Path(tree_file).is_file():
        where = sc.lines.get("tree") if tree is None else None
        raise TreeError(f"tree: no such task file {tree_file}", sc.path, where)
    try:
        return load_tree(tree_file, driver=_with_base(sc), strategy=sc.strategy,
                         strategy_params=sc.strategy_params, seed=sc.seed, substitutions=sc.substitute or None)
    except SetupError as exc:
        if exc.step == "tree" and isinstance(exc.error, TreeError):
            raise exc.error from None  # the task file's own file:line
        if exc.step == "substitute" and exc.rule in sc.rule_lines:
            raise TreeError(str(exc), sc.path, sc.rule_lines[exc.rule]) from None
        line = sc.lines.get(exc.step) or (sc.lines.get("strategy_params") if exc.step == "strategy" else None)
        raise TreeError(f"{exc.step}: {exc}", sc.path, line) from None


def _with_base(sc: Scenario) -> dict:
    """The driver script with relative image paths starting at the scenario's folder."""
    script = dict(sc.driver)
    if "observations" in script:
        script.setdefault("files_base", str(Path(sc.path).parent))
    return script
