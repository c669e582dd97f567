"""A task tree set up on a scripted driver and ticked by hand: :class:`TreeRun`, :func:`load_tree`, :func:`tick_until`.

Everything here runs on the ``stub`` driver (physics-free, scripted; see
:mod:`drivers.stub`), found through the driver registry, so a test needs no
simulator, no robot and no network::

    run = load_tree("trees/bed_making.yaml", driver={"outcomes": ["slip", "success"]})
    run.tick_until("SUCCESS")
    assert run.attempts("bottom") == 2 and run.covered("bottom")
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import py_trees
from py_trees.common import Status

from ..behaviours import NAMESPACE
from ..errors import ConfigError
from ..manipulator import Manipulator
from ..pickpoints import PickPointStrategy, make_strategy
from ..registry import make_driver
from ..trees import NodeType, TaskFile, TreeError, TreeNode, load
from ..types import Side

_MISSING = object()
_TERMINAL = (Status.SUCCESS, Status.FAILURE)


def as_status(value: Status | str) -> Status:
    """``Status.SUCCESS`` from ``"SUCCESS"``, ``"success"`` or the status itself (``ConfigError`` otherwise)."""
    if isinstance(value, Status):
        return value
    try:
        return Status[str(value).upper()]
    except KeyError:
        raise ConfigError(f"unknown status {value!r}; expected one of: SUCCESS, FAILURE, RUNNING") from None


# --------------------------------------------------------------------------- substitution


@dataclass(frozen=True)
class Substitute:
    """What a substituted node does instead, tick by tick: ``queue`` first, then ``eventually`` forever.

    ``Substitute.parse`` reads the forms a rule may take:

    ``SUCCESS`` / ``FAILURE`` / ``RUNNING``
        that status at every tick;
    ``{running: N, then: SUCCESS}``
        ``RUNNING`` for ``N`` ticks, then ``then`` (default ``SUCCESS``);
    ``{statuses: [RUNNING, FAILURE, SUCCESS], eventually: SUCCESS}``
        one status per tick, in order; after the list ``eventually``
        (default: the list again from its start).
    """

    queue: tuple[Status, ...]
    eventually: Status | None

    @classmethod
    def parse(cls, rule: Any) -> Substitute:
        if isinstance(rule, Substitute):
            return rule
        if isinstance(rule, str | Status):
            status = as_status(rule)
            return cls((status,), status)
        if not isinstance(rule, Mapping):
            raise ConfigError(f"a substitution is a status (SUCCESS, FAILURE, RUNNING), {{running: N, then: "
                              f"STATUS}} or {{statuses: [...]}}, got {rule!r}")
        keys = set(rule)
        if keys <= {"running", "then"} and "running" in keys:
            n = rule["running"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ConfigError(f"a substitution's 'running' must be a number of ticks >= 0, got {n!r}")
            then = as_status(rule.get("then", "SUCCESS"))
            return cls((Status.RUNNING,) * n + (then,), then)
        if keys <= {"statuses", "eventually"} and "statuses" in keys:
            seq = rule["statuses"]
            if not isinstance(seq, list | tuple) or not seq:
                raise ConfigError(f"a substitution's 'statuses' must be a non-empty list, got {seq!r}")
            eventually = as_status(rule["eventually"]) if rule.get("eventually") is not None else None
            return cls(tuple(as_status(s) for s in seq), eventually)
        raise ConfigError(f"a substitution mapping has 'running' (with 'then') or 'statuses' (with "
                          f"'eventually'), got keys {sorted(map(str, keys))}")

    def build(self, name: str) -> py_trees.behaviour.Behaviour:
        return py_trees.behaviours.StatusQueue(name=name, queue=list(self.queue), eventually=self.eventually)

    def describe(self) -> str:
        if len(set(self.queue)) == 1 and self.eventually == self.queue[0]:
            return self.eventually.name
        return f"{[s.name for s in self.queue]} then {self.eventually.name if self.eventually else 'again'}"


def node_path(parents: tuple[str, ...], node: TreeNode) -> str:
    return "/".join((*parents, node.name))


def substitute(tree: TreeNode, rules: Mapping[str, Any]) -> TreeNode:
    """A copy of ``tree`` with every node that a rule matches replaced by that rule's :class:`Substitute`.

    A rule's key is a pattern (``fnmatch``: ``*`` and ``?``) matched against a
    node's name, its type and its path of names from the root
    (``"Make the bed/Make the top side/Move to the top side"``); the first rule
    that matches a node wins, and the node's children go with it.  A rule that
    matches no node is an error (a misspelt name would otherwise test nothing).
    """
    parsed = {str(k): Substitute.parse(v) for k, v in rules.items()}
    used: set[str] = set()

    def visit(node: TreeNode, parents: tuple[str, ...]) -> TreeNode:
        path = node_path(parents, node)
        for pattern, sub in parsed.items():
            if any(fnmatch.fnmatchcase(x, pattern) for x in (node.name, node.type.name, path)):
                used.add(pattern)
                nt = NodeType(f"Substitute({node.type.name})", "behaviour",
                              lambda name, params, keys, children, s=sub: s.build(name),
                              doc=f"test double: {sub.describe()}")
                return TreeNode(nt, node.name, {}, {}, [], node.file, node.line)
        return replace(node, children=[visit(c, (*parents, node.name)) for c in node.children])

    out = visit(tree, ())
    unused = [p for p in parsed if p not in used]
    if unused:
        names = sorted({n.name for n in tree.walk()})
        raise ConfigError(f"substitution {unused[0]!r} matches no node of the tree (nodes: {', '.join(names)})")
    return out


# --------------------------------------------------------------------------- ticking


def _root(tree) -> py_trees.behaviour.Behaviour:
    if isinstance(tree, TreeRun):
        return tree.root
    if isinstance(tree, py_trees.trees.BehaviourTree):
        return tree.root
    return tree


def tick_until(tree, status: Status | str | None = None, max_ticks: int = 10_000) -> int:
    """Tick ``tree`` (a :class:`TreeRun`, a ``BehaviourTree`` or a root behaviour) until its root ends.

    Returns the number of ticks.  With ``status``, an ``AssertionError`` says so
    if the root ends with another status; reaching ``max_ticks`` is an
    ``AssertionError`` too (naming the node that was still running).
    """
    want = as_status(status) if status is not None else None
    root = _root(tree)
    tick = tree.tick_once if isinstance(tree, TreeRun) else (
        tree.tick if isinstance(tree, py_trees.trees.BehaviourTree) else root.tick_once)
    n = 0
    while n < max_ticks:
        tick()
        n += 1
        if root.status in _TERMINAL or (want is not None and root.status == want):
            break
    else:
        tip = root.tip()
        where = f" ({tip.name}: {tip.feedback_message or tip.status.name})" if tip is not None else ""
        raise AssertionError(f"{root.name} still {root.status.name} after {max_ticks} ticks{where}")
    if want is not None and root.status != want:
        raise AssertionError(f"{root.name} ended {root.status.name} at tick {n}, expected {want.name}"
                             + _failure_note())
    return n


def _failure_note() -> str:
    failure = py_trees.blackboard.Blackboard.storage.get(f"{NAMESPACE}/failure")
    if isinstance(failure, dict):
        return f" (last failure: {failure.get('node')}: {failure.get('reason')} {failure.get('detail') or ''})"
    return ""


# --------------------------------------------------------------------------- the run


def clear_blackboard() -> None:
    """Remove every key of the task's namespace (``/bed/...``) from py_trees' global blackboard."""
    storage = py_trees.blackboard.Blackboard.storage
    for key in list(storage):
        if key.startswith(NAMESPACE + "/"):
            del storage[key]


def make_stub(script: Mapping[str, Any] | None = None, *, seed: int = 0, side: Side | str = Side.BOTTOM,
              base: str | Path | None = None) -> Manipulator:
    """The ``stub`` driver with ``script`` (its parameters: ``outcomes``, ``moves``, ``observations``,
    ``coverage``, ...), reset with ``seed`` at ``side``.  Image paths in ``observations`` start at ``base``."""
    params = dict(script or {})
    if base is not None and "observations" in params:
        params.setdefault("files_base", str(base))
    driver = make_driver("stub", **params)
    driver.reset(seed=seed, side=Side.parse(side))
    return driver


def _action(call: tuple) -> str:
    kind = call[0]
    if kind == "move":
        return f"move {Side.parse(call[1]).value}"
    if kind == "cancel":
        return f"cancel {call[1]}"
    return kind


class TreeRun:
    """One rollout of a task tree on a driver, ticked by the test: statuses, blackboard, attempts, actions.

    Built by :func:`load_tree`.  The driver is reset with ``seed`` at the
    bottom side and the strategy re-seeded, exactly as ``bedtask run`` starts a
    rollout; the task's blackboard keys are cleared first.  :attr:`call_ticks`
    holds, for every call in the driver's ``calls`` log, the tick during which
    it was made (0: before the first tick).
    """

    def __init__(self, task: TaskFile, driver: Manipulator, strategy: PickPointStrategy, seed: int = 0,
                 tree: TreeNode | None = None) -> None:
        node = tree or task.tree
        if node is None:
            raise TreeError("the file has no 'tree:' (only sub-trees); nothing to run", task.path)
        self.task, self.driver, self.strategy, self.seed = task, driver, strategy, seed
        clear_blackboard()
        self.root = node.build()
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.tree.setup(driver=driver, strategy=strategy, images=None)
        driver.reset(seed=seed, side=Side.BOTTOM)
        strategy.reset(seed)
        self.ticks = 0
        self.call_ticks: list[int] = [0] * len(getattr(driver, "calls", []))

    # -- ticking ---------------------------------------------------------------
    def tick_once(self) -> Status:
        """Tick the tree once; returns the root's status."""
        self.tree.tick()
        self.ticks += 1
        calls = getattr(self.driver, "calls", [])
        self.call_ticks += [self.ticks] * (len(calls) - len(self.call_ticks))
        return self.root.status

    def tick(self, n: int = 1) -> Status:
        """Tick ``n`` times (stopping early if the root ends); returns the root's status."""
        for _ in range(n):
            if self.tick_once() in _TERMINAL:
                break
        return self.root.status

    def tick_until(self, status: Status | str | None = None, max_ticks: int = 10_000) -> int:
        """:func:`tick_until` on this run; returns the ticks this call took."""
        return tick_until(self, status, max_ticks)

    @property
    def status(self) -> Status:
        """The root's status now."""
        return self.root.status

    def node(self, name: str) -> py_trees.behaviour.Behaviour:
        """The first built node named ``name`` (``KeyError`` listing the names otherwise)."""
        for n in self.root.iterate():
            if n.name == name:
                return n
        raise KeyError(f"no node named {name!r} (nodes: {', '.join(sorted({n.name for n in self.root.iterate()}))})")

    # -- what happened -----------------------------------------------------------
    def blackboard(self, key: str, default: Any = _MISSING) -> Any:
        """The value at blackboard ``key`` (``KeyError`` if unset and no ``default``)."""
        storage = py_trees.blackboard.Blackboard.storage
        if key not in storage:
            if default is _MISSING:
                raise KeyError(f"blackboard key {key} is not set (set: {', '.join(sorted(storage)) or 'none'})")
            return default
        return storage[key]

    def attempt_records(self, side: Side | str | None = None) -> list[dict]:
        """The attempt records (as ``results.jsonl`` holds them), of one side or all."""
        attempts = list(self.blackboard(f"{NAMESPACE}/attempts", []) or [])
        if side is None:
            return attempts
        name = Side.parse(side).value
        return [a for a in attempts if a.get("side") == name]

    def attempts(self, side: Side | str) -> int:
        """How many grasp attempts were recorded on ``side``."""
        return len(self.attempt_records(side))

    def covered(self, side: Side | str) -> bool:
        """Whether an attempt on ``side`` ended with its coverage check passed."""
        return any(bool(a.get("covered")) for a in self.attempt_records(side))

    def actions(self, kinds: tuple[str, ...] | None = None) -> list[str]:
        """The driver's calls as words (``"move bottom"``, ``"observe"``, ``"grasp_pull"``, ``"release"``,
        ``"cancel grasp_pull"``, ...), without the reset; only those of ``kinds`` (first words) if given."""
        out = [_action(c) for c in getattr(self.driver, "calls", []) if c[0] != "reset"]
        return [a for a in out if kinds is None or a.split()[0] in kinds]

    def action_ticks(self) -> list[tuple[str, int]]:
        """``(action, tick)`` for every call of :meth:`actions`, in order."""
        calls = getattr(self.driver, "calls", [])
        return [(_action(c), t) for c, t in zip(calls, self.call_ticks, strict=False) if c[0] != "reset"]

    def close(self) -> None:
        """Shut the tree down and clear the task's blackboard keys."""
        self.tree.shutdown()
        clear_blackboard()


def load_tree(source: str | Path, *, driver: Manipulator | Mapping[str, Any] | None = None,
              strategy: str | PickPointStrategy | None = None, strategy_params: Mapping[str, Any] | None = None,
              seed: int = 0, substitutions: Mapping[str, Any] | None = None) -> TreeRun:
    """A :class:`TreeRun` of a task file (a path) or of YAML text, validated as ``bedtask validate`` does.

    ``driver``: a :class:`~bedtask.manipulator.Manipulator`, or the stub
    driver's script (a mapping of its parameters; default: the plain stub).
    ``strategy``: a strategy name (with ``strategy_params``) or instance;
    default the file's ``run: strategy``.  ``substitutions``: node
    substitution rules (:func:`substitute`).  Relative image paths in the
    stub's ``observations`` start at the task file's folder.
    """
    text = None
    path = Path(source) if isinstance(source, Path) else None
    if path is None:
        if "\n" in str(source) or not str(source).strip().endswith((".yaml", ".yml")):
            text, path = str(source), Path("<yaml>")
        else:
            path = Path(source)
    task = load(path, text=text) if text is not None else load(path)
    base = path.parent if text is None else Path()
    if driver is None or isinstance(driver, Mapping):
        driver = make_stub(driver, seed=seed, base=base)
    if not isinstance(driver, Manipulator):
        raise ConfigError(f"driver must be a Manipulator or the stub's script (a mapping), got "
                          f"{type(driver).__name__}")
    if not isinstance(strategy, PickPointStrategy):
        name = strategy or task.run.strategy
        params = dict(task.run.strategies.get(name, {})) if strategy is None else {}
        params.update(strategy_params or {})
        strategy = make_strategy(name, params, bed=driver.bed, robot_reach=driver.reach_beyond_centre)
    tree = substitute(task.tree, substitutions) if substitutions and task.tree is not None else None
    return TreeRun(task, driver, strategy, seed=seed, tree=tree)
