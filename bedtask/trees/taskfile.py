"""A whole task file: :func:`load` reads and validates one into a :class:`TaskFile` (its tree, run section
and sub-trees), building the tree once so that a constructor's refusal is reported at its node's line."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import py_trees

from .errors import TreeError
from .parser import Parser
from .placeholders import Scope, subtree_parts
from .runspec import RunSpec, check_node_strategies, parse_run
from .treenode import TreeNode, check_wiring


@dataclass
class TaskFile:
    """A validated task file: the tree (``None`` for a file of sub-trees only) and the run section."""

    path: str
    tree: TreeNode | None
    run: RunSpec
    subtrees: list[str]

    def build(self) -> py_trees.behaviour.Behaviour:
        """The py_trees root of the tree (fresh nodes at every call)."""
        if self.tree is None:
            raise TreeError("the file has no 'tree:' (only sub-trees); nothing to build", self.path)
        return self.tree.build()

    def wiring(self) -> dict[str, dict[str, list[str]]]:
        """Blackboard key -> ``{"writers": [...], "readers": [...]}`` (node names)."""
        table: dict[str, dict[str, list[str]]] = {}
        for node in (self.tree.walk() if self.tree else ()):
            for port, key in node.keys.items():
                entry = table.setdefault(key, {"writers": [], "readers": []})
                if port in node.type.writes and port not in node.type.clears:
                    entry["writers"].append(node.name)
                elif port in node.type.reads or port in node.type.clears:
                    entry["readers"].append(node.name)  # a clearing node (RecordAttempt) reads the key at the end
        return dict(sorted(table.items()))


def load(path: str | Path, text: str | None = None) -> TaskFile:
    """Read and validate a task file; raises :class:`TreeError` (one line, with file:line) on any problem.

    With ``text``, that YAML is read as the file ``path`` (which need not exist; includes start at its folder).
    """
    parser = Parser()
    file = str(Path(path))
    if text is not None:
        parser.texts[file] = text
    doc = parser.document(file)
    run = parse_run(doc, file)
    tree = None
    if "tree" in doc:
        tree = parser.node(doc["tree"], Scope(doc, file, {}, ()), doc.line_of("tree", True))
        check_wiring(tree)
        check_node_strategies(tree)
        # constructors may still refuse a combination of values: build once to find out, with file:line
        build_check(tree)
    subs = doc.get("subtrees") or {}
    for name in subs:
        root_raw, arg_decl = subtree_parts(subs, name, file)
        parser.node(root_raw, Scope(doc, file, None, tuple(arg_decl), (f"{Path(file).name}:{name}",)),
                    subs[name].line)
    return TaskFile(file, tree, run, list(subs))


def build_check(tree: TreeNode) -> None:
    """Build ``tree`` once (a constructor's refusal is a :class:`TreeError` at its node) and let it go."""
    root = tree.build()
    for node in root.iterate():
        bb = getattr(node, "blackboard", None)
        if bb is not None:
            bb.unregister(clear=False)


def validate(path: str | Path) -> TaskFile:
    """Alias of :func:`load`: validate ``path`` and return the parsed file."""
    return load(path)
