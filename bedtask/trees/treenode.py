"""The validated tree: :class:`TreeNode` (a node's type, parameters, keys, children and origin), and the
check that every blackboard key a node reads is written by some node (:func:`check_wiring`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import py_trees

from ..errors import ConfigError
from .errors import TreeError
from .nodetypes import NodeType


@dataclass
class TreeNode:
    """One validated node: its type, name, parameters, blackboard keys (port -> key), children, origin."""

    type: NodeType
    name: str
    params: dict[str, Any]
    keys: dict[str, str]
    children: list[TreeNode]
    file: str
    line: int

    @property
    def label(self) -> str:
        """``Type`` or ``Type 'name'`` when the node has its own name, for messages."""
        return self.type.name if self.name == self.type.name else f"{self.type.name} {self.name!r}"

    def walk(self):
        """This node and all below it, depth first."""
        yield self
        for c in self.children:
            yield from c.walk()

    def build(self) -> py_trees.behaviour.Behaviour:
        """The py_trees node (and children); a constructor's ``ConfigError`` gets this node's file:line."""
        children = [c.build() for c in self.children]
        try:
            return self.type.build(self.name, dict(self.params), dict(self.keys), children)
        except TreeError:
            raise
        except (ConfigError, ValueError, TypeError) as exc:
            raise TreeError(f"{self.label}: {exc}", self.file, self.line) from None


def check_wiring(root: TreeNode) -> None:
    """Every key a node reads must be written by some node of the tree (clearing does not count)."""
    written: dict[str, str] = {}
    for node in root.walk():
        for port, key in node.keys.items():
            if port in node.type.writes and port not in node.type.clears:
                written.setdefault(key, node.name)
    for node in root.walk():
        for port, key in node.keys.items():
            if port in node.type.reads and key not in written:
                known = ", ".join(sorted(written)) or "none"
                raise TreeError(f"{node.label} reads blackboard key {key} (port {port!r}) but no "
                                f"node in the tree writes it (keys written: {known})", node.file, node.line)
