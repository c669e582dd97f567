"""Assertions on a :class:`~bedtask.testing.harness.TreeRun` (or a node) whose messages say what happened."""

from __future__ import annotations

import math
from typing import Any

from py_trees.common import Status

from .harness import TreeRun, as_status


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
    want = as_status(status)
    root = node.root if hasattr(node, "root") else node
    if root.status != want:
        note = f" ({root.feedback_message})" if root.feedback_message else ""
        raise AssertionError(f"{root.name} is {root.status.name}, expected {want.name}{note}")


def assert_blackboard(run: TreeRun, key: str, expected: Any) -> None:
    """Blackboard ``key`` holds ``expected`` (numbers within float rounding; see :func:`same`)."""
    actual = run.blackboard(key)
    if not same(expected, actual):
        raise AssertionError(f"blackboard {key} is {actual!r}, expected {expected!r}")


def assert_attempts(run: TreeRun, side: str, count: int, covered: bool | None = None) -> None:
    """``side`` had ``count`` attempts (and, if given, was ``covered`` or not)."""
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
    if not expected:
        raise ValueError("assert_actions needs at least one expected action")
    kinds = tuple({a.split()[0] for a in expected})
    actual = run.actions(kinds)
    if actual != list(expected):
        for i, (a, e) in enumerate(zip(actual, expected, strict=False)):
            if a != e:
                raise AssertionError(f"action {i + 1} was {a!r}, expected {e!r} (actions: {actual})")
        raise AssertionError(f"{len(actual)} action(s), expected {len(expected)} (actions: {actual})")
