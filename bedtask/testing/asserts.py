"""Assertions on a :class:`~bedtask.testing.harness.TreeRun` (or a node) whose messages say what happened.

An ``AssertionError`` is the tree doing something else than expected; a wrong argument (a run that is not a
run, an unknown side or action, a run not ticked yet) is a :class:`~bedtask.errors.ConfigError` instead.
"""

from __future__ import annotations

import math
from typing import Any

import py_trees
from py_trees.common import Status

from ..errors import ConfigError
from ..trees.errors import suggest
from .arguments import as_status, check_int, check_side, misuse
from .harness import ACTIONS, TreeRun


def same(expected: Any, actual: Any) -> bool:
    """Whether ``actual`` equals ``expected``, numbers within float rounding, mappings and lists item by item."""
    if isinstance(expected, bool) or isinstance(actual, bool):
        return expected is actual if isinstance(expected, bool) and isinstance(actual, bool) else expected == actual
    if isinstance(expected, float) or isinstance(actual, float):
        try:
            return math.isclose(float(expected), float(actual), rel_tol=1e-6, abs_tol=1e-9)
        except (TypeError, ValueError):
            return False
    if isinstance(expected, dict) and isinstance(actual, dict):
        return expected.keys() == actual.keys() and all(same(v, actual[k]) for k, v in expected.items())
    if isinstance(expected, list | tuple) and isinstance(actual, list | tuple):
        return len(expected) == len(actual) and all(same(a, b) for a, b in zip(expected, actual, strict=True))
    return expected == actual


def assert_status(node, status: Status | str) -> None:
    """``node`` (a :class:`TreeRun`, a ``BehaviourTree`` or a behaviour) has ``status``."""
    if not isinstance(node, TreeRun | py_trees.trees.BehaviourTree | py_trees.behaviour.Behaviour):
        raise misuse("node", "a TreeRun, a BehaviourTree or a behaviour", node)
    want = as_status(status, "status")
    root = node.root if isinstance(node, TreeRun | py_trees.trees.BehaviourTree) else node
    if root.status != want:
        note = f" ({root.feedback_message})" if root.feedback_message else ""
        raise AssertionError(f"{root.name} is {root.status.name}, expected {want.name}{note}")


def assert_blackboard(run: TreeRun, key: str, expected: Any) -> None:
    """Blackboard ``key`` holds ``expected`` (numbers within float rounding; see :func:`same`)."""
    _check_run(run)
    actual = run.blackboard(key)
    if not same(expected, actual):
        raise AssertionError(f"blackboard {key} is {actual!r}, expected {expected!r}")


def assert_attempts(run: TreeRun, side: str, count: int, covered: bool | None = None) -> None:
    """``side`` had ``count`` attempts (and, if given, was ``covered`` or not)."""
    _check_run(run, "assert_attempts")
    side = check_side(side).value
    count = check_int(count, "count")
    if covered is not None and not isinstance(covered, bool):
        raise misuse("covered", "true, false or None", covered)
    records = run.attempt_records(side)
    reasons = [a.get("failure_reason") or ("covered" if a.get("covered") else "?") for a in records]
    if len(records) != count:
        raise AssertionError(f"{len(records)} attempt(s) on the {side} side, expected {count} (outcomes: "
                             f"{', '.join(map(str, reasons)) or 'none'})")
    if covered is not None and run.covered(side) != covered:
        raise AssertionError(f"the {side} side was {'covered' if run.covered(side) else 'not covered'}, "
                             f"expected {'covered' if covered else 'not covered'} (outcomes: {', '.join(reasons)})")


def assert_actions(run: TreeRun, expected: list[str]) -> None:
    """The driver received ``expected`` (compared on the kinds of action it names), in order."""
    _check_run(run, "assert_actions")
    expected = _check_actions(run, expected)
    kinds = tuple({a.split()[0] for a in expected})
    actual = run.actions(kinds)
    if actual != list(expected):
        for i, (a, e) in enumerate(zip(actual, expected, strict=False)):
            if a != e:
                raise AssertionError(f"action {i + 1} was {a!r}, expected {e!r} (actions: {actual})")
        raise AssertionError(f"{len(actual)} action(s), expected {len(expected)} (actions: {actual})")


def _check_run(run, ticked: str | None = None) -> None:
    """``run`` is a :class:`TreeRun` (and, for ``ticked``, one that has been ticked: an assertion on what a
    run did, made before it ran, would pass or fail for nothing)."""
    if not isinstance(run, TreeRun):
        raise misuse("run", "a TreeRun (from load_tree or bedtask_tree)", run)
    if ticked and run.ticks == 0:
        raise ConfigError(f"run: {ticked} on a run that has not been ticked yet, expected one ticked first "
                          "(run.tick_until(...))")


def _check_actions(run: TreeRun, expected) -> list[str]:
    """``expected`` as a list of actions of the forms :meth:`TreeRun.actions` gives (``move bottom``,
    ``grasp_pull``, ``cancel grasp_pull``, ...); a ``ConfigError`` naming the first wrong one otherwise."""
    if isinstance(expected, str) or not isinstance(expected, list | tuple):
        raise misuse("expected", "a list of actions (such as ['move bottom', 'grasp_pull'])", expected)
    if not expected:
        raise misuse("expected", "at least one action (such as 'grasp_pull')", expected)
    known = run.action_kinds()
    for i, action in enumerate(expected):
        if not isinstance(action, str):
            raise misuse(f"expected[{i}]", "an action (a str such as 'grasp_pull')", action)
        words = action.split()
        if not words or words[0] not in known:
            raise ConfigError(f"expected[{i}]: unknown action {action!r}{suggest(action, known)} (actions: "
                              f"{', '.join(known)})")
        takes = ACTIONS.get(words[0])
        if takes is not None and ((len(words) != 2 or words[1] not in takes) if takes else len(words) != 1):
            form = f"{words[0]} {'|'.join(takes)}" if takes else words[0]
            raise ConfigError(f"expected[{i}]: write {form!r}, got {action!r}")
    return list(expected)
