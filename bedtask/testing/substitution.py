"""Node substitution: replace nodes of a task tree by test doubles (:class:`Substitute`, :func:`substitute`),
as BehaviorTree.CPP's substitution rules do."""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import py_trees
from py_trees.common import Status

from ..errors import ConfigError
from ..trees import NodeType, TreeNode
from .arguments import SetupError, as_status, misuse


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


#: What :func:`substitute`'s (and ``load_tree``'s) ``rules`` are, for a misuse's message.
SUBSTITUTION_RULES = "a mapping of node name -> test double"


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
    if not isinstance(tree, TreeNode):
        raise SetupError("substitute", misuse("tree", "a TreeNode (a loaded task file's .tree)", tree))
    if not isinstance(rules, Mapping):
        raise SetupError("substitute", misuse("rules", SUBSTITUTION_RULES, rules))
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
