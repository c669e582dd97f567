"""A task tree set up on a scripted driver and ticked by hand: :class:`TreeRun`, :func:`load_tree`, :func:`tick_until`.

Everything here runs on the ``stub`` driver (physics-free, scripted; see
:mod:`bedtask_drivers.stub`), found through the driver registry, so a test needs no
simulator, no robot and no network::

    run = load_tree(PAPER_TREE, driver={"outcomes": ["slip", "success"]})
    run.tick_until("SUCCESS")
    assert run.attempts("bottom") == 2 and run.covered("bottom")

py_trees keeps one blackboard per process, so one :class:`TreeRun` is live at
a time: building another detaches the first (its blackboard values are kept,
ticking it is an error).

Misuse -- an argument of the wrong type, shape or value, an unknown name, a
run ticked after :meth:`TreeRun.close` -- raises one
:class:`~bedtask.errors.ConfigError` (a ``ValueError``) whose message names
the argument, what was given and what was expected (:mod:`bedtask.testing.arguments`); an ``AssertionError``
means the tree did something else than the test expected.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import py_trees
from py_trees.common import Status

from ..behaviours import NAMESPACE
from ..errors import ConfigError
from ..manipulator import Manipulator
from ..pickpoints import STRATEGIES, PickPointStrategy, make_strategy
from ..registry import make_driver
from ..run import ATTEMPTS_KEY, FAILURE_KEY, clear_blackboard, start_rollout, stop_rollout
from ..trees import TaskFile, TreeError, TreeNode, load
from ..trees.errors import suggest
from ..types import Side
from .arguments import (
    NotLiveError,
    SetupError,
    UnknownNodeError,
    as_status,
    check_folder,
    check_int,
    check_script,
    check_side,
    given,
    misuse,
)
from .substitution import SUBSTITUTION_RULES, substitute

_MISSING = object()
_TERMINAL = (Status.SUCCESS, Status.FAILURE)


def paper_tree(name: str = "bed_making.yaml") -> Path:
    """A task file shipped with bedtask (default: the paper's tree): from the source checkout's ``trees/``, or
    from ``share/bedtask/trees`` of an installed bedtask."""
    if not isinstance(name, str):
        raise misuse("name", "a task file's name (such as 'bed_making.yaml')", name)
    here = Path(__file__).resolve().parents[2] / "trees" / name
    installed = Path(sys.prefix) / "share" / "bedtask" / "trees" / name
    for path in (here, installed):
        if path.is_file():
            return path
    raise ConfigError(f"no shipped task file {name!r} (looked in {here.parent} and {installed.parent})")


#: The paper's tree (``trees/bed_making.yaml``): both long sides, at most 4 attempts each, the image check.
PAPER_TREE = paper_tree()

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
    want = as_status(status, "status") if status is not None else None
    max_ticks = check_int(max_ticks, "max_ticks", 1)
    if not isinstance(tree, TreeRun | py_trees.trees.BehaviourTree | py_trees.behaviour.Behaviour):
        raise misuse("tree", "a TreeRun, a BehaviourTree or a behaviour", tree)
    if isinstance(tree, TreeRun):
        root, tick, start = tree.root, tree.tick_once, tree.ticks
        if tree.ended:  # not ticked again (closed or not): only its status is checked
            if want is not None and tree.status != want:
                raise AssertionError(f"{root.name} ended {tree.status.name} at tick {tree.ticks}, expected "
                                     f"{want.name}" + _failure_note())
            return 0
        tree._check_live("tick_until")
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
    script = check_script({} if script is None else script)
    seed = check_int(seed, "seed")
    side = check_side(side)
    check_folder(base, "base")
    return _stub(script, seed, side, base)


def _stub(script: Mapping[str, Any], seed: int, side: Side, base: str | Path | None) -> Manipulator:
    params = dict(script)
    if base is not None and "observations" in params:
        params.setdefault("files_base", str(base))
    driver = make_driver("stub", **params)
    driver.reset(seed=seed, side=side)
    return driver


#: The driver calls :meth:`TreeRun.actions` and ``assert_actions`` name, and the word each one takes after it.
ACTIONS = {"move": ("bottom", "top"), "grasp_pull": (), "observe": (), "observe_top": (), "release": (),
           "cancel": ("move_to_side", "grasp_pull")}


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
        self._closed = False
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

    def _check_live(self, what: str) -> None:
        if self._closed:
            raise NotLiveError(f"{what}: this TreeRun was closed; build a new one with load_tree (a closed run "
                               "still answers blackboard, attempts and actions)")
        if self._detached:
            raise NotLiveError(f"this TreeRun no longer owns the blackboard ({self._detached}): one TreeRun "
                               "is live at a time")

    def tick_once(self) -> Status:
        """Tick the tree once; returns the root's status.  A run that has ended is not ticked again, a closed
        one neither (:class:`NotLiveError`)."""
        self._check_live("tick_once")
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
        n = check_int(n, "tick(n)")
        self._check_live("tick")
        for _ in range(n):
            if self.tick_once() in _TERMINAL:
                break
        return self.root.status

    def tick_until(self, status: Status | str | None = None, max_ticks: int = 10_000) -> int:
        """:func:`tick_until` on this run; returns the ticks this call made."""
        return tick_until(self, status, max_ticks)

    def stop(self) -> None:
        """End a rollout that did not end by itself, as a run's limit does (:func:`bedtask.run.stop_rollout`:
        running driver actions cancelled, the gripper opened).  On a closed run it does nothing."""
        if not self._detached and not self._closed:
            stop_rollout(self.root, self.driver)
            self._keep()

    @property
    def status(self) -> Status:
        """The root's status now."""
        return self.root.status

    def node(self, name: str) -> py_trees.behaviour.Behaviour:
        """The first built node named ``name`` (:class:`UnknownNodeError`, a ``KeyError``, listing the names
        otherwise)."""
        if not isinstance(name, str):
            raise misuse("name", "a node's name (a str)", name)
        for n in self.root.iterate():
            if n.name == name:
                return n
        names = sorted({n.name for n in self.root.iterate()})
        raise UnknownNodeError(f"name: no node named {name!r}{suggest(name, names)} (nodes: {', '.join(names)})")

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
        if not isinstance(key, str):
            raise misuse("key", "a blackboard key (a str such as '/bed/side')", key)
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
        name = check_side(side).value
        return [a for a in attempts if a.get("side") == name]

    def attempts(self, side: Side | str) -> int:
        """How many grasp attempts were recorded on ``side``."""
        check_side(side)
        return len(self.attempt_records(side))

    def covered(self, side: Side | str) -> bool:
        """Whether an attempt on ``side`` ended with its coverage check passed."""
        check_side(side)
        return any(bool(a.get("covered")) for a in self.attempt_records(side))

    def actions(self, kinds: tuple[str, ...] | None = None) -> list[str]:
        """The driver's calls as words (``"move bottom"``, ``"observe"``, ``"grasp_pull"``, ``"release"``,
        ``"cancel grasp_pull"``, ...), without the reset; only those of ``kinds`` (first words) if given.
        Only a driver that logs its calls (the stub's ``calls``) has any."""
        out = [_action(c) for c in getattr(self.driver, "calls", []) if c[0] != "reset"]
        if kinds is None:
            return out
        if isinstance(kinds, str) or not isinstance(kinds, list | tuple | set | frozenset):
            raise misuse("kinds", f"a list of action kinds (of: {', '.join(self.action_kinds())})", kinds)
        for kind in kinds:
            if kind not in self.action_kinds():
                known = self.action_kinds()
                raise ConfigError(f"kinds: unknown action kind {kind!r}{suggest(str(kind), known)} "
                                  f"(kinds: {', '.join(known)})")
        return [a for a in out if a.split()[0] in kinds]

    def action_kinds(self) -> list[str]:
        """The kinds of action :meth:`actions` may name: the stub's (:data:`ACTIONS`) and any other the driver
        has logged."""
        logged = {c[0] for c in getattr(self.driver, "calls", []) if c and isinstance(c[0], str)} - {"reset"}
        return [*ACTIONS, *sorted(logged - set(ACTIONS))]

    def action_ticks(self) -> list[tuple[str, int]]:
        """``(action, tick)`` for every call of :meth:`actions`, in order."""
        calls = getattr(self.driver, "calls", [])
        return [(_action(c), t) for c, t in zip(calls, self.call_ticks, strict=False) if c[0] != "reset"]

    def close(self) -> None:
        """Shut the tree down; the blackboard's task keys are kept in the run, then cleared.  Closing again
        does nothing; ticking a closed run is an error (:class:`NotLiveError`)."""
        if self._closed:
            return
        self._closed = True
        if self.snapshot is None:
            self._keep()
        self.tree.shutdown()
        if TreeRun._live is self:
            clear_blackboard()
            TreeRun._live = None


def _task(source: str | Path) -> tuple[TaskFile, bool]:
    """The validated task file of ``source`` (a path, or YAML text), and whether it was text."""
    if not isinstance(source, str | os.PathLike):
        raise misuse("source", "a task file's path or YAML text", source)
    if isinstance(source, os.PathLike):
        source = Path(source)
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
    try:
        seed = check_int(seed, "seed")
    except ConfigError as exc:
        raise SetupError("seed", exc) from None
    _check_setup(strategy, strategy_params, substitutions)
    driver = _driver(task, driver, seed, files_base)
    if not isinstance(strategy, PickPointStrategy):
        strategy = _strategy(task, strategy, strategy_params, driver)
    tree = substitute(task.tree, substitutions) if substitutions and task.tree is not None else None
    try:
        return TreeRun(task, driver, strategy, seed=seed, tree=tree)
    except TreeError:
        raise
    except ConfigError as exc:  # a node refused the driver or strategy at setup
        raise SetupError("tree", exc) from None


def _check_setup(strategy: Any, strategy_params: Any, substitutions: Any) -> None:
    """:func:`load_tree`'s ``substitutions``, ``strategy`` and ``strategy_params`` are of their kinds (a
    :class:`SetupError` naming the step otherwise)."""
    if substitutions is not None and not isinstance(substitutions, Mapping):
        raise SetupError("substitute", misuse("substitutions", SUBSTITUTION_RULES, substitutions))
    if strategy is not None and not isinstance(strategy, str | PickPointStrategy):
        hint = f" ({strategy.__name__}())" if isinstance(strategy, type) else ""
        raise SetupError("strategy", misuse(
            "strategy", f"a strategy name ({', '.join(STRATEGIES.names())}) or a PickPointStrategy instance{hint}",
            strategy))
    if strategy_params is not None and not isinstance(strategy_params, Mapping):
        raise SetupError("strategy", misuse("strategy_params", "a mapping of parameter name -> value",
                                            strategy_params))
    if strategy_params and isinstance(strategy, PickPointStrategy):
        raise SetupError("strategy", ConfigError(
            f"strategy_params: only for a strategy given by name, got {given(dict(strategy_params))} with the "
            f"instance {type(strategy).__name__} (give its parameters when you build it)"))


def _driver(task: TaskFile, driver: Any, seed: int, files_base: Any) -> Manipulator:
    """:func:`load_tree`'s driver: the one given, or the stub with the task file's ``drivers: stub:``
    parameters under the given script, reset with ``seed`` at the bottom side."""
    try:
        check_folder(files_base, "files_base")
    except ConfigError as exc:
        raise SetupError("driver", exc) from None
    if driver is None or isinstance(driver, Mapping):
        try:
            script = check_script({} if driver is None else driver, "driver")
            driver = _stub({**task.run.drivers.get("stub", {}), **script}, seed, Side.BOTTOM, files_base)
        except ConfigError as exc:
            raise SetupError("driver", exc) from None
    if not isinstance(driver, Manipulator):
        raise SetupError("driver", misuse("driver", "a Manipulator or the stub's script (a mapping)", driver))
    return driver


def _strategy(task: TaskFile, name: str | None, strategy_params: Mapping[str, Any] | None,
              driver: Manipulator) -> PickPointStrategy:
    """:func:`load_tree`'s strategy by ``name`` (default: the file's ``run: strategy`` with its parameters),
    with ``strategy_params`` over them, for ``driver``'s bed and reach."""
    chosen = name or task.run.strategy
    params = dict(task.run.strategies.get(chosen, {})) if name is None else {}
    params.update(strategy_params or {})
    try:
        return make_strategy(chosen, params, bed=driver.bed, robot_reach=driver.reach_beyond_centre)
    except ConfigError as exc:
        raise SetupError("strategy", exc) from None
