"""Sub-trees' arguments: the ``${arg}`` placeholders and what a sub-tree declares.

While a ``Subtree`` is expanded its template's values are copied with their placeholders filled
(:func:`substitute`, counted against :data:`MAX_COPIED_VALUES`); without arguments (a template checked on its
own) a value holding a placeholder stays :class:`Unresolved`, and its type is not checked.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from ..nodespec import REQUIRED
from .errors import TreeError, kind_of, suggest
from .yamlfile import YList, YMap

MAX_COPIED_VALUES = 200_000  # parameter values copied while expanding sub-trees

PLACEHOLDER = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_IDENTIFIER = r"[A-Za-z_][A-Za-z0-9_]*"


@dataclass
class Scope:
    """Where we are while parsing: the file's document, sub-tree arguments, and the include stack."""

    doc: YMap
    file: str
    args: dict[str, Any] | None  # None: checking a sub-tree template without arguments
    arg_names: tuple[str, ...] = ()
    stack: tuple[str, ...] = ()


class Unresolved(str):
    """A value still holding a ``${arg}`` placeholder (sub-tree template check): its type is not checked."""


class Budget:
    """How many parameter values one load has copied, against :data:`MAX_COPIED_VALUES`."""

    def __init__(self) -> None:
        self.copied = 0

    def spend(self, file: str, line: int) -> None:
        self.copied += 1
        if self.copied > MAX_COPIED_VALUES:
            raise TreeError(f"expanding the sub-trees copies more than {MAX_COPIED_VALUES} parameter values "
                            "(each Subtree copies its sub-tree's)", file, line)


def substitute(budget: Budget, value: Any, scope: Scope, file: str, line: int) -> Any:
    """``value`` (at ``line``) with the placeholders of ``scope``'s arguments filled, mappings and lists copied."""
    budget.spend(file, line)
    if isinstance(value, str) and "${" in value:
        return _fill(value, scope, file, line)
    if isinstance(value, YMap):
        out = YMap()
        out.file, out.line = value.file, value.line
        out.key_lines, out.value_lines = value.key_lines, value.value_lines
        for k, v in value.items():
            out[k] = substitute(budget, v, scope, file, value.line_of(k, True))
        return out
    if isinstance(value, YList):
        out_l = YList()
        out_l.file, out_l.line, out_l.item_lines = value.file, value.line, value.item_lines
        for i, v in enumerate(value):
            out_l.append(substitute(budget, v, scope, file, value.item_lines[i]))
        return out_l
    return value


def _fill(value: str, scope: Scope, file: str, line: int) -> Any:
    """The string ``value`` with its placeholders filled: a whole-value placeholder takes the argument as is."""
    names = PLACEHOLDER.findall(value)
    if not names or PLACEHOLDER.sub("", value).count("${"):
        raise TreeError(f"malformed placeholder in {value!r}: write ${{name}}", file, line)
    for n in names:
        if n not in scope.arg_names:
            takes = ", ".join(scope.arg_names) or "none"
            where = f"sub-tree '{scope.stack[-1]}'" if scope.stack else "the main tree"
            raise TreeError(f"unknown placeholder ${{{n}}}: {where} takes arguments: {takes}", file, line)
    if scope.args is None:
        return Unresolved(value)
    m = PLACEHOLDER.fullmatch(value)
    if m:
        return scope.args[m.group(1)]
    return PLACEHOLDER.sub(lambda mm: str(scope.args[mm.group(1)]), value)


def subtree_parts(subs: YMap, use: str, file: str) -> tuple[Any, dict[str, Any]]:
    """The root node and the arguments (name -> default or REQUIRED) of sub-tree ``use``."""
    entry = subs[use]
    if not isinstance(entry, YMap):
        raise TreeError(f"sub-tree {use!r} must be a mapping with 'tree:' (and optionally 'args:'), got "
                        f"{kind_of(entry)}", file, subs.line_of(use, True))
    for k in entry:
        if k not in ("tree", "args", "doc"):
            raise TreeError(f"sub-tree {use!r} has no key {k!r}{suggest(k, ('tree', 'args', 'doc'))} "
                            "(accepted: tree, args, doc)", file, entry.line_of(k))
    if "tree" not in entry:
        raise TreeError(f"sub-tree {use!r} has no 'tree:'", file, entry.line)
    decl = entry.get("args")
    if isinstance(decl, YList):
        return entry["tree"], _args_of_list(decl, use, file)
    if isinstance(decl, YMap):
        return entry["tree"], _args_of_mapping(decl, file)
    if decl is not None:
        raise TreeError(f"sub-tree {use!r}: 'args' must be a list of names or a mapping of names to defaults, "
                        f"got {kind_of(decl)}", file, entry.line_of("args", True))
    return entry["tree"], {}


def _args_of_list(decl: YList, use: str, file: str) -> dict[str, Any]:
    """``args: [name, {name: default}, ...]``."""
    out: dict[str, Any] = {}
    for i, a in enumerate(decl):
        default = REQUIRED
        if isinstance(a, YMap) and len(a) == 1:  # - {name: default}
            (a, default), = a.items()
        if not isinstance(a, str) or not re.fullmatch(_IDENTIFIER, a):
            raise TreeError(f"sub-tree arguments are names (required) or {{name: default}} mappings, got "
                            f"{kind_of(a)}", file, decl.item_lines[i])
        if a in out:
            raise TreeError(f"sub-tree {use!r} declares argument {a!r} twice", file, decl.item_lines[i])
        out[a] = default
    return out


def _args_of_mapping(decl: YMap, file: str) -> dict[str, Any]:
    """``args: {name: default, ...}``."""
    out: dict[str, Any] = {}
    for a, default in decl.items():
        if not isinstance(a, str) or not re.fullmatch(_IDENTIFIER, a):
            raise TreeError(f"sub-tree argument names must be identifiers, got {a!r}", file, decl.line_of(a))
        out[a] = default
    return out
