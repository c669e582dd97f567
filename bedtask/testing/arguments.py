"""Checking what a test passes to the testing kit, and the kit's errors: :func:`misuse` (the one message of a
wrong argument), the ``check_*`` functions, :func:`as_status`, :class:`SetupError`, :class:`NotLiveError` and
:class:`UnknownNodeError`."""

from __future__ import annotations

import numbers
import os
from collections.abc import Mapping
from typing import Any

from py_trees.common import Status

from ..errors import ConfigError
from ..trees.errors import short
from ..types import BedGeometry, Side


def given(value: Any) -> str:
    """What a caller passed, in words for a message: ``"list ['a', 'b']"``, ``"None"``, ``"the class X"``."""
    if value is None:
        return "None"
    if isinstance(value, type):
        return f"the class {value.__name__}"
    return f"{type(value).__name__} {short(value)}"


def misuse(arg: str, expected: str, value: Any) -> ConfigError:
    """The kit's one error for a wrong argument: ``"<arg>: expected <expected>, got <what was given>"``."""
    return ConfigError(f"{arg}: expected {expected}, got {given(value)}")


def check_int(value: Any, arg: str, lo: int = 0) -> int:
    """``value`` as an ``int`` if it is an integer (not a bool) >= ``lo``; :func:`misuse` otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
        raise misuse(arg, f"an integer >= {lo}", value)
    return int(value)


def check_side(value: Any, arg: str = "side") -> Side:
    """The :class:`Side` named ``value``; a ``ConfigError`` naming ``arg`` otherwise."""
    try:
        return Side.parse(value)
    except ValueError as exc:
        raise ConfigError(f"{arg}: {exc}") from None


def check_folder(value: Any, arg: str) -> None:
    """``value`` is a folder (a ``str`` or a path) or ``None``; :func:`misuse` otherwise."""
    if value is not None and not isinstance(value, str | os.PathLike):
        raise misuse(arg, "a folder (a str or a Path) or None", value)


def _number(value: Any, arg: str, expected: str, positive: bool = False) -> None:
    """``value`` is a real number (not a bool, not a numeric string); the stub checks the range, except
    ``positive`` here (the stub's own message for ``action_timeout`` names ``robot_times``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or (positive and not float(value) > 0):
        raise misuse(arg, expected, value)


_FRACTION = "a number in [0, 1]"
_SECONDS = "a positive number of robot seconds"


def check_script(script: Any, arg: str = "script") -> dict[str, Any]:
    """The stub driver's script as a dict, its values' types checked (a string where a number belongs, a
    list where a mapping does, ...); the stub itself checks the names, outcomes and ranges."""
    if not isinstance(script, Mapping):
        raise misuse(arg, "a mapping of the stub's parameters (outcomes, moves, observations, coverage, ...)",
                     script)
    p = "stub driver: "
    outcomes = script.get("outcomes")
    entries = [outcomes] if isinstance(outcomes, Mapping) else outcomes if isinstance(outcomes, list | tuple) else []
    for i, entry in enumerate(entries):
        if isinstance(entry, Mapping):
            for key in ("gain", "coverage"):
                if key in entry:
                    _number(entry[key], f"{p}outcomes[{i}].{key}", _FRACTION)
    coverage = script.get("coverage")
    if _items(coverage) is not None:
        for i, c in enumerate(_items(coverage)):
            _number(c, f"{p}coverage[{i}]", _FRACTION)
    elif coverage is not None:
        _number(coverage, f"{p}coverage", f"{_FRACTION} or a list of them")
    if "action_timeout" in script:
        _number(script["action_timeout"], f"{p}action_timeout", _SECONDS, positive=True)
    times = script.get("robot_times")
    if times is not None:
        if not isinstance(times, Mapping):
            raise misuse(f"{p}robot_times", "a mapping of action (move, grasp) -> robot seconds", times)
        for key, value in times.items():
            _number(value, f"{p}robot_times.{key}", _SECONDS)
    if "image_size" in script:
        size = script["image_size"]
        items = _items(size)
        if items is None or len(items) != 2 or not all(_whole(n) for n in items):
            raise misuse(f"{p}image_size", "(width, height) in whole pixels", size)
    flag = script.get("fail_observe", False)
    if not (isinstance(flag, bool | _np_bool()) or (_whole(flag) and flag in (0, 1))):
        raise misuse(f"{p}fail_observe", "true or false", flag)
    if script.get("bed") is not None and not isinstance(script["bed"], BedGeometry):
        raise misuse(f"{p}bed", "a BedGeometry (bedtask.types) or None", script["bed"])
    check_folder(script.get("files_base"), f"{p}files_base")
    return dict(script)


def _items(value: Any) -> list | None:
    """The entries of a list-like ``value`` (a list, a tuple, an array, ...); ``None`` for a scalar, a
    string or a mapping."""
    if value is None or isinstance(value, str | bytes | Mapping):
        return None
    try:
        return list(value)
    except TypeError:
        return None


def _whole(value: Any) -> bool:
    """Whether ``value`` is a whole number (an integer, or a float such as 640.0), not a bool or a string."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    return isinstance(value, numbers.Integral) or float(value).is_integer()


def _np_bool() -> type:
    import numpy as np

    return np.bool_


def as_status(value: Status | str, arg: str | None = None) -> Status:
    """``Status.SUCCESS`` from ``"SUCCESS"``, ``"success"`` or the status itself (``ConfigError`` otherwise,
    its message starting with ``arg:`` when given)."""
    if isinstance(value, Status):
        return value
    try:
        return Status[str(value).upper()]
    except KeyError:
        where = f"{arg}: " if arg else ""
        raise ConfigError(f"{where}unknown status {value!r}; expected one of: SUCCESS, FAILURE, RUNNING") from None


class SetupError(ConfigError):
    """A problem while setting a run up, with the ``step`` it came from (``tree``, ``driver``, ``strategy``,
    ``substitute``, ``seed``) and, for a substitution, the ``rule``; ``str()`` is the problem's own line."""

    def __init__(self, step: str, error: Exception, rule: str | None = None) -> None:
        super().__init__(str(error))
        self.step, self.error, self.rule = step, error, rule


class NotLiveError(ConfigError, AssertionError):
    """A :class:`TreeRun` ticked after :meth:`TreeRun.close`, or after another run took the blackboard
    (a ``ConfigError``, and an ``AssertionError`` as a detached run's tick always was)."""


class UnknownNodeError(ConfigError, KeyError):
    """:meth:`TreeRun.node` of a name no node has (a ``ConfigError``, and the ``KeyError`` it always was)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""
