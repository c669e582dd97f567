"""Declarations a tree node type makes about itself: parameters and blackboard ports.

A node type (a behaviour, composite or decorator usable from YAML) declares

* ``PARAMS``: ``{name: Param(...)}`` — the keyword arguments its constructor
  takes from YAML, with type, default, allowed values and a one-line doc;
* ``READS`` / ``WRITES``: ``{port: default_key}`` — the blackboard keys it reads
  and writes, by port name.  A YAML node may move a port to another key
  (``blackboard: {port: /other/key}``); the node registers the resulting keys
  on its blackboard client with READ or WRITE access.

:mod:`bedtask.trees` validates YAML against these declarations before it builds
anything, so a mistake is reported with its file and line, and the generated
listing (``bedtask nodes``) and docs/reference/parameters.md lists them.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a parameter that must be given.
REQUIRED: Any = _Required()

#: YAML-level type names and what they accept.
TYPES = ("int", "float", "bool", "str", "mapping", "list", "key")


@dataclass(frozen=True)
class Param:
    """One parameter of a node type.

    ``type`` is one of :data:`TYPES` (``float`` accepts integers, and only finite
    numbers; ``key`` is a blackboard key: a string starting with ``/``); ``choices`` restricts the
    value; ``check`` returns an error message for a bad value (or ``None``);
    ``nullable`` lets ``null`` through; ``accepts`` (optional) says in words what the parameter accepts, for
    the tables (:meth:`accepted`), where the type and the ``check``'s ``words`` do not say enough.
    """

    type: str
    default: Any = REQUIRED
    doc: str = ""
    choices: tuple | None = None
    check: Callable[[Any], str | None] | None = None
    nullable: bool = False
    accepts: str = ""

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"Param type must be one of {TYPES}, got {self.type!r}")

    @property
    def required(self) -> bool:
        """True when the parameter has no default."""
        return self.default is REQUIRED

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not acceptable, or ``None``."""
        if value is None:
            return None if self.nullable else f"must be {self.describe()}, got null"
        ok = {
            "int": isinstance(value, int) and not isinstance(value, bool),
            "float": isinstance(value, int | float) and not isinstance(value, bool),
            "bool": isinstance(value, bool),
            "str": isinstance(value, str),
            "mapping": isinstance(value, dict),
            "list": isinstance(value, list),
            "key": isinstance(value, str) and value.startswith("/") and len(value) > 1 and "." not in value,
        }[self.type]
        if not ok:
            if self.type == "int" and isinstance(value, float) and value.is_integer():
                return f"must be {self.describe()}, got {_show(value)}: write {int(value)}"
            return f"must be {self.describe()}, got {_show(value)}"
        if self.type == "float" and not _finite(value):
            return f"must be a finite number, got {_show(value)}"
        if self.choices is not None and value not in self.choices:
            return f"must be one of {', '.join(map(str, self.choices))}; got {_show(value)}"
        if self.check is not None:
            return self.check(value)
        return None

    def describe(self) -> str:
        """The accepted values, in words."""
        words = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
                 "mapping": "a mapping", "list": "a list",
                 "key": "a blackboard key (a string starting with '/', no dots)"}[self.type]
        if self.choices is not None:
            words = "one of " + ", ".join(map(str, self.choices))
        return words + (" or null" if self.nullable else "")

    def accepted(self) -> str:
        """What the parameter accepts, in words, for the tables of ``bedtask nodes --markdown``: :meth:`describe`
        with the range its ``check`` declares (``words``, as :func:`at_least` and :func:`between` give)."""
        if self.accepts:
            return self.accepts
        words = getattr(self.check, "words", "")
        if not words or self.choices is not None:
            return self.describe()
        return self.describe().removesuffix(" or null") + f" {words}" + (" or null" if self.nullable else "")


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer past the float range
        return False


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60


def _show(value: Any) -> str:
    """``value`` for an error message (cut short: a message never quotes much of a file)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _REPR.repr(value)
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return f"{_REPR.repr(value)} ({type(value).__name__})"


def described(check: Callable[[Any], str | None], words: str) -> Callable[[Any], str | None]:
    """``check``, saying in ``words`` what it accepts (``">= 1"``, ``"in [0, 1]"``: :meth:`Param.accepted`)."""
    check.words = words  # type: ignore[attr-defined]
    return check


def at_least(lo: float) -> Callable[[Any], str | None]:
    """A ``check`` that the value is ``>= lo``."""
    return described(lambda v: None if v >= lo else f"must be >= {lo}, got {v}", f">= {lo}")


def between(lo: float, hi: float) -> Callable[[Any], str | None]:
    """A ``check`` that ``lo <= value <= hi``."""
    return described(lambda v: None if lo <= v <= hi else f"must be between {lo} and {hi}, got {v}",
                     f"in [{lo}, {hi}]")


@dataclass
class NodeDecl:
    """What a node class declares, gathered (see :func:`declarations`)."""

    params: dict[str, Param] = field(default_factory=dict)
    reads: dict[str, str] = field(default_factory=dict)
    writes: dict[str, str] = field(default_factory=dict)


def declarations(cls: type) -> NodeDecl:
    """The ``PARAMS``, ``READS`` and ``WRITES`` of ``cls`` (empty where it declares none)."""
    return NodeDecl(dict(getattr(cls, "PARAMS", {})), dict(getattr(cls, "READS", {})),
                    dict(getattr(cls, "WRITES", {})))


def params_problem(params: Any, constructor: Callable | None = None) -> str | None:
    """Why ``params`` are not good ``PARAMS`` declarations (a plug-in's, checked when it is loaded), or ``None``:
    they must map names to :class:`Param` specs, each a keyword argument of ``constructor`` (unless it takes
    ``**kwargs`` or has no signature to read)."""
    if params is None:
        return None
    if not isinstance(params, dict):
        return f"declares PARAMS as {type(params).__name__}, not a mapping of names to Param"
    for key, spec in params.items():
        if not isinstance(key, str) or not isinstance(spec, Param):
            return f"declares PARAMS[{key!r}] as {type(spec).__name__}, not a bedtask.nodespec.Param"
    if constructor is None:
        return None
    import inspect

    try:
        sig = inspect.signature(constructor)
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    missing = [k for k in params if k not in sig.parameters]
    if missing:
        return f"declares PARAMS {', '.join(map(repr, missing))} that its constructor does not take"
    return None


def what_is(obj: Any) -> str:
    """``obj`` in words, for a plug-in of the wrong kind: ``"a class"`` or ``"a <type name>"``."""
    return "a class" if isinstance(obj, type) else f"a {type(obj).__name__}"
