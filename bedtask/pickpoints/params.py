"""The parameters of strategies and checkers: their declarations and the checks that share their rules.

A strategy (or a checker of :mod:`bedtask.checkers`) declares its parameters in ``PARAMS`` with
:func:`number`, :func:`integer`, :func:`flag`, :func:`choice` and :func:`text` (:class:`~bedtask.nodespec.Param`
specs), so that ``bedtask validate`` checks a task file's values, each at its line, without building it; its
constructor checks them with the ``check_*`` functions, which share the rules (:func:`number_problem`,
:func:`int_problem`) and so the messages.
"""

from __future__ import annotations

import math
import reprlib

from ..nodespec import Param, described

_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60


def number_problem(value, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> str | None:
    """Why ``value`` is not a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), or ``None``."""
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    try:
        ok = ok and math.isfinite(value)
    except OverflowError:  # an integer past the float range
        ok = False
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if ok:
        return None
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    bracket = "(" if lo_open or lo is None else "["
    return f"must be a number in {bracket}{lo_s}, {hi_s}], got {_REPR.repr(value)}"


def int_problem(value, lo: int = 0, choices: tuple[int, ...] | None = None, hi: int | None = None) -> str | None:
    """Why ``value`` is not an int in ``[lo, hi]`` (and in ``choices`` if given), or ``None``."""
    if (isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi)
            or (choices and value not in choices)):
        want = (f"one of {', '.join(map(str, choices))}" if choices else f"an integer >= {lo}"
                + (f" and <= {hi}" if hi is not None else ""))
        return f"must be {want}, got {_REPR.repr(value)}"
    return None


def check_number(strategy: str, what: str, value, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), else ``ValueError`` naming it."""
    problem = number_problem(value, lo, hi, lo_open)
    if problem:
        raise ValueError(f"{strategy}: {what} {problem}")
    return float(value)


def check_int(strategy: str, what: str, value, lo: int = 0, choices: tuple[int, ...] | None = None) -> int:
    """``value`` as an int >= ``lo`` (and in ``choices`` if given), else ``ValueError`` naming it (prefixed with
    ``strategy``, unless that is empty: a caller that names the owner itself, as ``make_checker`` does)."""
    problem = int_problem(value, lo, choices)
    if problem:
        raise ValueError(f"{strategy + ': ' if strategy else ''}{what} {problem}")
    return value


# -- declarations (PARAMS), checked by `bedtask validate` with the same rules --------------------------------
def number(default, doc: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           nullable: bool = False) -> Param:
    """A number parameter in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``), the rule of :func:`check_number`."""
    return Param("float", default, doc, check=described(lambda v: number_problem(v, lo, hi, lo_open),
                                                        _range_words(lo, hi, lo_open)), nullable=nullable)


def integer(default, doc: str, lo: int = 0, choices: tuple[int, ...] | None = None, hi: int | None = None) -> Param:
    """An integer parameter ``>= lo`` (``<= hi``, in ``choices``), the rule of :func:`check_int`."""
    return Param("int", default, doc, check=described(lambda v: int_problem(v, lo, choices, hi), _range_words(lo, hi)),
                 accepts=f"one of {', '.join(map(str, choices))}" if choices else "")


def _range_words(lo: float | None, hi: float | None, lo_open: bool = False) -> str:
    """``">= 0"``, ``"in (0, 1]"``, ``"<= 5"`` or ``""``: the range :func:`number_problem` checks, in words."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    return f"<= {hi:g}" if hi is not None else ""


def flag(default: bool | None, doc: str, nullable: bool = False) -> Param:
    """A true/false parameter, the rule of :func:`check_bool`."""
    return Param("bool", default, doc, nullable=nullable)


def choice(default: str, doc: str, choices: tuple[str, ...]) -> Param:
    """One of ``choices``, the rule of :func:`check_choice`."""
    return Param("str", default, doc, choices=choices)


def text(default: str | None, doc: str, nullable: bool = False, non_empty: bool = False, check=None) -> Param:
    """A string parameter (``non_empty``: not ``""``; ``check``: as :class:`~bedtask.nodespec.Param`'s)."""
    return Param("str", default, doc, nullable=nullable, check=_non_empty if non_empty else check)


def _non_empty(value: str) -> str | None:
    return None if value else "must not be empty"


def check_bool(strategy: str, what: str, value) -> bool:
    """``value`` if it is a bool, else ``ValueError`` naming it."""
    if not isinstance(value, bool):
        raise ValueError(f"{strategy}: {what} must be true or false, got {value!r}")
    return value


def check_choice(strategy: str, what: str, value, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``, else ``ValueError`` listing them."""
    if value not in choices:
        raise ValueError(f"{strategy}: {what} must be one of {', '.join(choices)}, got {value!r}")
    return value
