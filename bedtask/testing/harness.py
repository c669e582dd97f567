"""A task tree set up on a scripted driver and ticked by hand: :class:`TreeRun`, :func:`load_tree`, :func:`tick_until`.

Everything here runs on the ``stub`` driver (physics-free, scripted; see
:mod:`drivers.stub`), found through the driver registry, so a test needs no
simulator, no robot and no network::

    run = load_tree(PAPER_TREE, driver={"outcomes": ["slip", "success"]})
    run.tick_until("SUCCESS")
    assert run.attempts("bottom") == 2 and run.covered("bottom")

py_trees keeps one blackboard per process, so one :class:`TreeRun` is live at
a time: building another detaches the first (its blackboard values are kept,
ticking it is an error).
"""

from __future__ import annotations

import fnmatch
import sys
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
from ..run import ATTEMPTS_KEY, FAILURE_KEY, clear_blackboard, start_rollout, stop_rollout
from ..trees import NodeType, TaskFile, TreeError, TreeNode, load
from ..types import Side

_MISSING = object()
_TERMINAL = (Status.SUCCESS, Status.FAILURE)


def paper_tree(name: str = "bed_making.yaml") -> Path:
    """A task file shipped with bedtask (default: the paper's tree): from the source checkout's ``trees/``, or
    from ``share/bedtask/trees`` of an installed bedtask."""
    here = Path(__file__).resolve().parents[2] / "trees" / name
    installed = Path(sys.prefix) / "share" / "bedtask" / "trees" / name
    for path in (here, installed):
        if path.is_file():
            return path
    raise ConfigError(f"no shipped task file {name!r} (looked in {here.parent} and {installed.parent})")


#: The paper's tree (``trees/bed_making.yaml``): both long sides, at most 4 attempts each, the image check.
PAPER_TREE = paper_tree()


def as_status(value: Status | str) -> Status:
    """``Status.SUCCESS`` from ``"SUCCESS"``, ``"success"`` or the status itself (``ConfigError`` otherwise)."""
    if isinstance(value, Status):
        return value
    try:
        return Status[str(value).upper()]
    except KeyError:
        raise ConfigError(f"unknown status {value!r}; expected one of: SUCCESS, FAILURE, RUNNING") from None


class SetupError(ConfigError):
    """A problem while setting a run up, with the ``step`` it came from (``tree``, ``driver``, ``strategy``,
    ``substitute``) and, for a substitution, the ``rule``; ``str()`` is the problem's own line."""

    def __init__(self, step: str, error: Exception, rule: str | None = None) -> None:
        super().__init__(str(error))
        self.step, self.error, self.rule = step, error, rule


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


def _matches(pattern: str, node: TreeNode, path: str) -> bool:
    return any(fnmatch.fnmatchcase(x, pattern) for x in (node.name, node.type.name, path))


def substitute(tree: TreeNode, rules: Mapping[str, Any]) -> TreeNode:
    """A copy of ``tree`` with every node that a rule matches replaced by that rule's :class:`Substitute`.

    A rule's key is a pattern (``fnmatch``: ``*`` and ``?``) matched against a
    node's name, its type and its path of names from the root
    (``"Make the bed/Make the top side/Move to the top side"``); the first rule
    that matches a node wins, and the node's children go with it.  A rule that
    matches no node is an error (a misspelt name would otherwise test nothing),
    and so is one whose nodes all went with a node another rule replaced.
    """
    parsed: dict[str, Substitute] = {}
    for key, value in rules.items():
        try:
            parsed[str(key)] = Substitute.parse(value)
        except ConfigError as exc:
            raise SetupError("substitute", ConfigError(f"substitution {str(key)!r}: {exc}"), str(key)) from None
    used: set[str] = set()
    replaced_by: dict[str, str] = {}  # pattern -> the rule whose node it lay under

    def shadowed(node: TreeNode, parents: tuple[str, ...], by: str) -> None:
        for pattern in parsed:
            if pattern != by and _matches(pattern, node, "/".join((*parents, node.name))):
                replaced_by.setdefault(pattern, by)
        for c in node.children:
            shadowed(c, (*parents, node.name), by)

    def visit(node: TreeNode, parents: tuple[str, ...]) -> TreeNode:
        path = "/".join((*parents, node.name))
        for pattern, sub in parsed.items():
            if _matches(pattern, node, path):
                used.add(pattern)
                for c in node.children:
                    shadowed(c, (*parents, node.name), pattern)
                nt = NodeType(f"Substitute({node.type.name})", "behaviour",
                              lambda name, params, keys, children, s=sub: s.build(name),
                              doc=f"test double: {sub.describe()}")
                return TreeNode(nt, node.name, {}, {}, [], node.file, node.line)
        return replace(node, children=[visit(c, (*parents, node.name)) for c in node.children])

    out = visit(tree, ())
    for pattern in parsed:
        if pattern in used:
            continue
        if pattern in replaced_by:
            msg = (f"substitution {pattern!r} matches only nodes under a node that rule {replaced_by[pattern]!r} "
                   "replaced")
        else:
            names = sorted({n.name for n in tree.walk()})
            msg = f"substitution {pattern!r} matches no node of the tree (nodes: {', '.join(names)})"
        raise SetupError("substitute", ConfigError(msg), pattern)
    return out


# --------------------------------------------------------------------------- ticking


def still_running(root: py_trees.behaviour.Behaviour, ticks: int) -> str:
    """``"<root> still RUNNING after N ticks (<the running leaf>: <its feedback>)"``."""
    tip = root.tip()
    where = f" ({tip.name}: {tip.feedback_message or tip.status.name})" if tip is not None else ""
    return f"{root.name} still {root.status.name} after {ticks} ticks{where}"


def _failure_note() -> str:
    failure = py_trees.blackboard.Blackboard.storage.get(FAILURE_KEY)
    if isinstance(failure, dict):
        return f" (last failure: {failure.get('node')}: {failure.get('reason')} {failure.get('detail') or ''})"
    return ""


def tick_until(tree, status: Status | str | None = None, max_ticks: int = 10_000) -> int:
    """Tick ``tree`` (a :class:`TreeRun`, a ``BehaviourTree`` or a root behaviour) until its root ends, or
    until it reports ``status`` (so ``"RUNNING"`` returns at the first tick that runs).

    Returns the number of ticks this call made.  With ``status``, an
    ``AssertionError`` says so if the root ends with another status; reaching
    ``max_ticks`` is an ``AssertionError`` too (naming the node still running).
    For a :class:`TreeRun` the ticks in messages count from its start, and a
    run that has already ended is not ticked again.
    """
    want = as_status(status) if status is not None else None
    if isinstance(tree, TreeRun):
        root, tick, start = tree.root, tree.tick_once, tree.ticks
        if tree.ended:
            if want is not None and tree.status != want:
                raise AssertionError(f"{root.name} ended {tree.status.name} at tick {tree.ticks}, expected "
                                     f"{want.name}" + _failure_note())
            return 0
    else:
        root = tree.root if isinstance(tree, py_trees.trees.BehaviourTree) else tree
        tick = tree.tick if isinstance(tree, py_trees.trees.BehaviourTree) else root.tick_once
        start = 0
    n = 0
    while n < max_ticks:
        tick()
        n += 1
        if root.status in _TERMINAL or (want is not None and root.status == want):
            break
    else:
        raise AssertionError(still_running(root, start + n))
    if want is not None and root.status != want:
        raise AssertionError(f"{root.name} ended {root.status.name} at tick {start + n}, expected {want.name}"
                             + _failure_note())
    return n


# --------------------------------------------------------------------------- the run


def make_stub(script: Mapping[str, Any] | None = None, *, seed: int = 0, side: Side | str = Side.BOTTOM,
              base: str | Path | None = None) -> Manipulator:
    """The ``stub`` driver with ``script`` (its parameters: ``outcomes``, ``moves``, ``observations``,
    ``coverage``, ...), reset with ``seed`` at ``side``.  Image paths in ``observations`` start at ``base``
    (default: the working folder)."""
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

    Built by :func:`load_tree`.  The rollout starts as ``bedtask run`` starts
    one (:func:`bedtask.run.start_rollout`: the task's blackboard keys cleared,
    the driver reset with ``seed`` at the bottom side, the strategy re-seeded).
    :attr:`call_ticks` holds, for every call in the driver's ``calls`` log, the
    tick during which it was made (0: before the first tick).  When the root
    ends (or the run is closed or detached) the blackboard's task keys are kept
    in the run, so :meth:`blackboard` and :meth:`attempts` still answer.
    """

    _live: TreeRun | None = None

    def __init__(self, task: TaskFile, driver: Manipulator, strategy: PickPointStrategy, seed: int = 0,
                 tree: TreeNode | None = None) -> None:
        node = tree or task.tree
        if node is None:
            raise TreeError("the file has no 'tree:' (only sub-trees); nothing to run", task.path)
        if TreeRun._live is not None and TreeRun._live is not self:
            TreeRun._live._detach("another TreeRun was built")
        self.task, self.driver, self.strategy, self.seed = task, driver, strategy, seed
        self.snapshot: dict[str, Any] | None = None
        self._detached: str | None = None
        clear_blackboard()
        self.root = node.build()
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.tree.setup(driver=driver, strategy=strategy, images=None)
        start_rollout(driver, strategy, seed, list(task.wiring()))
        TreeRun._live = self
        self.ticks = 0
        self.call_ticks: list[int] = [0] * len(getattr(driver, "calls", []))

    # -- ticking ---------------------------------------------------------------
    @property
    def ended(self) -> bool:
        """Whether the root has ended (SUCCESS or FAILURE)."""
        return self.root.status in _TERMINAL

    def tick_once(self) -> Status:
        """Tick the tree once; returns the root's status.  A run that has ended is not ticked again."""
        if self._detached:
            raise AssertionError(f"this TreeRun no longer owns the blackboard ({self._detached}): one TreeRun "
                                 "is live at a time")
        if self.ended:
            raise AssertionError(f"the run has ended ({self.status.name} at tick {self.ticks}); build a new one")
        self.tree.tick()
        self.ticks += 1
        calls = getattr(self.driver, "calls", [])
        self.call_ticks += [self.ticks] * (len(calls) - len(self.call_ticks))
        if self.ended:
            self._keep()
        return self.root.status

    def tick(self, n: int = 1) -> Status:
        """Tick ``n`` times (stopping early if the root ends); returns the root's status."""
        for _ in range(n):
            if self.tick_once() in _TERMINAL:
                break
        return self.root.status

    def tick_until(self, status: Status | str | None = None, max_ticks: int = 10_000) -> int:
        """:func:`tick_until` on this run; returns the ticks this call made."""
        return tick_until(self, status, max_ticks)

    def stop(self) -> None:
        """End a rollout that did not end by itself, as a run's limit does (:func:`bedtask.run.stop_rollout`:
        running driver actions cancelled, the gripper opened)."""
        if not self._detached:
            stop_rollout(self.root, self.driver)
            self._keep()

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
    def _storage(self) -> dict[str, Any]:
        return self.snapshot if self.snapshot is not None else py_trees.blackboard.Blackboard.storage

    def _keep(self) -> None:
        storage = py_trees.blackboard.Blackboard.storage
        self.snapshot = {k: v for k, v in storage.items() if k.startswith(NAMESPACE + "/")}

    def _detach(self, why: str) -> None:
        if self.snapshot is None:
            self._keep()
        self._detached = why

    def blackboard(self, key: str, default: Any = _MISSING) -> Any:
        """The value at blackboard ``key`` (``KeyError`` if unset and no ``default``)."""
        storage = self._storage()
        if key not in storage:
            if default is _MISSING:
                written = ", ".join(sorted(self.task.wiring())) or "none"
                raise KeyError(f"blackboard key {key} is not set (keys this tree writes: {written})")
            return default
        return storage[key]

    def attempt_records(self, side: Side | str | None = None) -> list[dict]:
        """The attempt records (as ``results.jsonl`` holds them), of one side or all."""
        attempts = list(self.blackboard(ATTEMPTS_KEY, []) or [])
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
        ``"cancel grasp_pull"``, ...), without the reset; only those of ``kinds`` (first words) if given.
        Only a driver that logs its calls (the stub's ``calls``) has any."""
        out = [_action(c) for c in getattr(self.driver, "calls", []) if c[0] != "reset"]
        return [a for a in out if kinds is None or a.split()[0] in kinds]

    def action_ticks(self) -> list[tuple[str, int]]:
        """``(action, tick)`` for every call of :meth:`actions`, in order."""
        calls = getattr(self.driver, "calls", [])
        return [(_action(c), t) for c, t in zip(calls, self.call_ticks, strict=False) if c[0] != "reset"]

    def close(self) -> None:
        """Shut the tree down; the blackboard's task keys are kept in the run, then cleared."""
        if self.snapshot is None:
            self._keep()
        self.tree.shutdown()
        if TreeRun._live is self:
            clear_blackboard()
            TreeRun._live = None


def _task(source: str | Path) -> tuple[TaskFile, bool]:
    """The validated task file of ``source`` (a path, or YAML text), and whether it was text."""
    if isinstance(source, Path):
        return load(source), False
    text = str(source)
    if "\n" in text or (":" in text and not text.strip().endswith((".yaml", ".yml"))):
        return load(Path("<yaml>"), text=text), True
    return load(Path(text)), False


def load_tree(source: str | Path, *, driver: Manipulator | Mapping[str, Any] | None = None,
              strategy: str | PickPointStrategy | None = None, strategy_params: Mapping[str, Any] | None = None,
              seed: int = 0, substitutions: Mapping[str, Any] | None = None,
              files_base: str | Path | None = None) -> TreeRun:
    """A :class:`TreeRun` of a task file (a path) or of YAML text, validated as ``bedtask validate`` does.

    ``driver``: a :class:`~bedtask.manipulator.Manipulator`, or the stub
    driver's script (a mapping of its parameters, over the task file's
    ``run: drivers: stub:`` ones; default: those alone).  ``strategy``: a
    strategy name (with ``strategy_params``) or instance; default the file's
    ``run: strategy`` with its parameters.  ``substitutions``: node
    substitution rules (:func:`substitute`).  Relative image paths of the
    stub's ``observations`` start at ``files_base`` (default: the working folder).
    Problems raise :class:`SetupError` (a ``ConfigError`` naming the step).
    """
    try:
        task, _ = _task(source)
    except ConfigError as exc:
        raise SetupError("tree", exc) from None
    if driver is None or isinstance(driver, Mapping):
        try:
            driver = make_stub({**task.run.drivers.get("stub", {}), **dict(driver or {})}, seed=seed,
                               base=files_base)
        except ConfigError as exc:
            raise SetupError("driver", exc) from None
    if not isinstance(driver, Manipulator):
        raise SetupError("driver", ConfigError(f"driver must be a Manipulator or the stub's script (a mapping), "
                                               f"got {type(driver).__name__}"))
    if not isinstance(strategy, PickPointStrategy):
        name = strategy or task.run.strategy
        params = dict(task.run.strategies.get(name, {})) if strategy is None else {}
        params.update(strategy_params or {})
        try:
            strategy = make_strategy(name, params, bed=driver.bed, robot_reach=driver.reach_beyond_centre)
        except ConfigError as exc:
            raise SetupError("strategy", exc) from None
    tree = substitute(task.tree, substitutions) if substitutions and task.tree is not None else None
    try:
        return TreeRun(task, driver, strategy, seed=seed, tree=tree)
    except TreeError:
        raise
    except ConfigError as exc:  # a node refused the driver or strategy at setup
        raise SetupError("tree", exc) from None
