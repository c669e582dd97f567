"""YAML documents -> :class:`~bedtask.trees.TreeNode` trees, checking everything on the way.

Each node's type, keys, parameters (against the type's declared :class:`~bedtask.nodespec.Param` specs),
name, blackboard ports and children are checked in that order, and ``Subtree`` nodes are expanded in place
(their files read once per load); the first problem is a :class:`~bedtask.trees.TreeError` at its line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..nodespec import REQUIRED, Param
from .errors import TreeError, joined, kind_of, suggest, type_of
from .nodetypes import NODE_TYPES, NodeType
from .placeholders import Budget, Scope, Unresolved, substitute, subtree_parts
from .treenode import TreeNode
from .yamlfile import YList, YMap, load_yaml

#: How large a tree may expand (file:line past it): the sub-tree templates count, each ``Subtree`` as a copy
#: of its sub-tree.
MAX_TREE_NODES = 10_000  # nodes expanded by one load: the tree and the sub-tree templates
MAX_TREE_DEPTH = 100  # nodes nested in one another, through sub-trees

TOP_LEVEL = ("version", "description", "run", "tree", "subtrees")


def check_top_level(doc: YMap, file: str) -> None:
    """Check the file's top-level keys and ``version``."""
    for k in doc:
        if k not in TOP_LEVEL:
            raise TreeError(f"unknown top-level key {k!r}{suggest(k, TOP_LEVEL)} (accepted: {', '.join(TOP_LEVEL)})",
                            file, doc.line_of(k))
    if "version" in doc and doc["version"] != 1:
        raise TreeError(f"unsupported version {doc['version']!r} (this bedtask reads version 1)", file,
                        doc.line_of("version", True))
    if "tree" not in doc and "subtrees" not in doc:
        raise TreeError("the file has neither 'tree:' nor 'subtrees:'", file, doc.line)
    if "subtrees" in doc and not isinstance(doc["subtrees"], YMap):
        raise TreeError(f"'subtrees' must map names to sub-trees, got {kind_of(doc['subtrees'])}", file,
                        doc.line_of("subtrees", True))


class Parser:
    """Turns YAML documents into :class:`TreeNode` trees, checking everything on the way."""

    def __init__(self) -> None:
        self.docs: dict[str, YMap] = {}
        #: file -> YAML text given instead of the file's contents (``load(path, text=...)``)
        self.texts: dict[str, str] = {}
        self.nodes = 0  # nodes expanded, against MAX_TREE_NODES
        self.depth = 0
        self.budget = Budget()

    def document(self, path: str | Path, included_from: tuple[str, int, str] | None = None) -> YMap:
        """The parsed file ``path``; ``included_from`` is ``(file, line, as written)`` of a ``Subtree file:``."""
        path = str(Path(path))
        if path not in self.docs:
            data = load_yaml(path, self.texts.get(path))
            if not isinstance(data, YMap):
                if included_from is not None:  # say what it is, never what it holds
                    file, line, other = included_from
                    raise TreeError(f"Subtree file {other!r} is not a task file: it holds {type_of(data)}, not a "
                                    "mapping with 'tree:' or 'subtrees:'", file, line)
                raise TreeError(f"a task file must be a mapping with 'tree:' (and optionally 'run:', 'subtrees:'), "
                                f"got {kind_of(data)}", path, getattr(data, "line", 1) or 1)
            check_top_level(data, path)
            self.docs[path] = data
        return self.docs[path]

    # -- nodes ----------------------------------------------------------------
    def node(self, raw: Any, scope: Scope, line: int) -> TreeNode:
        """The validated node ``raw`` (at ``line`` unless it is a mapping, which knows its own)."""
        self.nodes += 1
        if self.nodes > MAX_TREE_NODES:
            raise TreeError(f"the tree expands to more than {MAX_TREE_NODES} nodes (each Subtree counts as a copy "
                            "of its sub-tree)", scope.file, getattr(raw, "line", line))
        self.depth += 1
        try:
            if self.depth > MAX_TREE_DEPTH:
                raise TreeError(f"tree nodes are nested deeper than {MAX_TREE_DEPTH} levels (sub-trees included)",
                                scope.file, getattr(raw, "line", line))
            return self._node(raw, scope, line)
        finally:
            self.depth -= 1

    def _node(self, raw: Any, scope: Scope, line: int) -> TreeNode:
        nt = self.node_type(raw, scope, line)
        accepted = self.check_keys(raw, nt, scope)
        params = self.params(raw, nt, scope, accepted)
        name = self.name(raw, nt, scope)
        if nt.kind == "subtree":
            for key in ("children", "child", "blackboard"):
                if key in raw:
                    raise TreeError(f"Subtree takes no {key!r}: the sub-tree it names is expanded here",
                                    scope.file, raw.line_of(key))
            return self.subtree(raw, params, name if "name" in raw else None, scope, raw.line)
        keys = self.blackboard(raw, nt, scope)
        children = self.children(raw, nt, scope)
        return TreeNode(nt, str(name), params, keys, children, scope.file, raw.line)

    def node_type(self, raw: Any, scope: Scope, line: int) -> NodeType:
        """The registered type that node ``raw`` names (``raw`` must be a mapping with ``type``)."""
        file = scope.file
        if not isinstance(raw, YMap):
            hint = ""
            if isinstance(raw, str) and raw in NODE_TYPES:
                hint = f" (write `type: {raw}`)"
            raise TreeError(f"a tree node must be a mapping with a 'type' key, got {kind_of(raw)}{hint}", file, line)
        if "type" not in raw:
            single = [k for k in raw if k in NODE_TYPES]
            hint = f" (write `type: {single[0]}` and its parameters beside it)" if single else ""
            raise TreeError(f"tree node has no 'type' key{hint}", file, raw.line)
        tline = raw.line_of("type", True)
        tname = substitute(self.budget, raw["type"], scope, file, tline)
        if not isinstance(tname, str) or isinstance(tname, Unresolved):
            raise TreeError(f"'type' must be a node type name, got {kind_of(tname)}", file, tline)
        try:
            return NODE_TYPES.get(tname)  # a registered name or package.module:Name
        except ConfigError as exc:
            raise TreeError(str(exc), file, tline) from None

    @staticmethod
    def check_keys(raw: YMap, nt: NodeType, scope: Scope) -> list[str]:
        """Refuse a key that is neither a parameter of ``nt`` nor a reserved key; the accepted keys."""
        accepted = list(nt.params) + ["name", "blackboard", "doc"] + (
            ["children"] if nt.kind == "composite" else ["child"] if nt.kind == "decorator" else [])
        for key in raw:
            if key in ("type", "name", "blackboard", "doc") or key in nt.params:
                continue
            if key in ("children", "child"):
                continue  # checked with the children
            raise TreeError(f"{nt.name} has no parameter {key!r}{suggest(key, accepted)} "
                            f"(accepted: {', '.join(accepted)})", scope.file, raw.line_of(key))
        return accepted

    def params(self, raw: YMap, nt: NodeType, scope: Scope, accepted: list[str]) -> dict[str, Any]:
        """The node's parameters, placeholders filled, each checked against its declared spec."""
        file = scope.file
        params: dict[str, Any] = {}
        for pname, spec in nt.params.items():
            if pname not in raw:
                if spec.required:
                    raise TreeError(f"{nt.name} needs parameter {pname!r}: {spec.doc} (accepted: "
                                    f"{', '.join(accepted)})", file, raw.line)
                continue
            vline = raw.line_of(pname, True)
            value = substitute(self.budget, raw[pname], scope, file, vline)
            if not isinstance(value, Unresolved):
                problem = spec.problem(value)
                if problem:
                    raise TreeError(f"{nt.name}: parameter {pname!r}{joined(problem)}", file, vline)
            params[pname] = value
        return params

    def name(self, raw: YMap, nt: NodeType, scope: Scope) -> Any:
        """The node's ``name`` (a non-empty string), by default its type's."""
        if "name" not in raw:
            return nt.name
        nline = raw.line_of("name", True)
        name = substitute(self.budget, raw["name"], scope, scope.file, nline)
        if not isinstance(name, str) or not name.strip():
            raise TreeError(f"'name' must be a non-empty string, got {kind_of(name)}", scope.file, nline)
        return name

    def blackboard(self, raw: YMap, nt: NodeType, scope: Scope) -> dict[str, str]:
        """Port -> key: the type's defaults, moved by the node's ``blackboard`` mapping."""
        keys = dict(nt.ports)
        if "blackboard" not in raw:
            return keys
        bb = raw["blackboard"]
        bline = raw.line_of("blackboard", True)
        if not isinstance(bb, YMap):
            raise TreeError(f"{nt.name}: 'blackboard' must map port names to keys, got {kind_of(bb)}",
                            scope.file, bline)
        for port, key in bb.items():
            kline = bb.line_of(port)
            if port not in nt.ports:
                ports = ", ".join(sorted(nt.ports)) or "none"
                raise TreeError(f"{nt.name} has no blackboard port {port!r}{suggest(port, nt.ports)} "
                                f"(ports: {ports})", scope.file, kline)
            key = substitute(self.budget, key, scope, scope.file, bb.line_of(port, True))
            if isinstance(key, Unresolved):
                keys[port] = str(key)
                continue
            problem = Param("key").problem(key)
            if problem:
                raise TreeError(f"{nt.name}: blackboard port {port!r} {problem}", scope.file, bb.line_of(port, True))
            keys[port] = key
        return keys

    def children(self, raw: YMap, nt: NodeType, scope: Scope) -> list[TreeNode]:
        """The node's children, as many as its kind takes: none, one or more, exactly one."""
        if nt.kind == "behaviour":
            if "children" in raw or "child" in raw:
                key = "children" if "children" in raw else "child"
                raise TreeError(f"{nt.name} is a behaviour and takes no children", scope.file, raw.line_of(key))
            return []
        if nt.kind == "composite":
            return self._composite_children(raw, nt, scope)
        return self._decorator_child(raw, nt, scope)

    def _composite_children(self, raw: YMap, nt: NodeType, scope: Scope) -> list[TreeNode]:
        file = scope.file
        if "child" in raw:
            raise TreeError(f"{nt.name} is a composite: give its children as a list under 'children:', "
                            "not 'child:'", file, raw.line_of("child"))
        if "children" not in raw:
            raise TreeError(f"{nt.name} is a composite and needs 'children:' (a list of one or more nodes)",
                            file, raw.line)
        items = raw["children"]
        if not isinstance(items, YList):
            raise TreeError(f"{nt.name}: 'children' must be a list of nodes, got {kind_of(items)}", file,
                            raw.line_of("children", True))
        if not items:
            raise TreeError(f"{nt.name} is a composite and needs at least one child, got none", file,
                            raw.line_of("children"))
        return [self.node(item, scope, items.item_lines[i]) for i, item in enumerate(items)]

    def _decorator_child(self, raw: YMap, nt: NodeType, scope: Scope) -> list[TreeNode]:
        file = scope.file
        has_children, has_child = "children" in raw, "child" in raw
        if has_child and has_children:
            raise TreeError(f"{nt.name} is a decorator: give its one child as 'child:' only", file,
                            raw.line_of("children"))
        if not (has_child or has_children):
            raise TreeError(f"{nt.name} is a decorator and takes exactly one child ('child:'), got none", file,
                            raw.line)
        if has_child:
            item = raw["child"]
            if isinstance(item, YList):
                raise TreeError(f"{nt.name} is a decorator and takes exactly one child, got a list of {len(item)}",
                                file, raw.line_of("child"))
            return [self.node(item, scope, raw.line_of("child", True))]
        items = raw["children"]
        n = len(items) if isinstance(items, list) else None
        if n != 1:
            raise TreeError(f"{nt.name} is a decorator and takes exactly one child, got "
                            f"{n if n is not None else kind_of(items)}", file, raw.line_of("children"))
        return [self.node(items[0], scope, items.item_lines[0])]

    # -- sub-trees ----------------------------------------------------------------
    def subtree(self, raw: YMap, params: dict, name: str | None, scope: Scope, line: int) -> TreeNode:
        """The node a ``Subtree`` expands to: the sub-tree it names, its arguments filled."""
        file = scope.file
        use, other = params.get("use"), params.get("file")
        if use is None and other is None:
            raise TreeError("Subtree needs 'use' (a sub-tree name) or 'file' (another task file), or both", file, line)
        if isinstance(use, Unresolved) or isinstance(other, Unresolved):
            raise TreeError("Subtree 'use' and 'file' cannot be ${...} placeholders", file, line)
        target_file = self._subtree_file(raw, other, file)
        doc = self.document(target_file, (file, raw.line_of("file", True), other) if other is not None else None)
        label = f"{Path(target_file).name}:{use}" if use else f"{Path(target_file).name}:tree"
        if label in scope.stack:
            chain = " -> ".join((*scope.stack, label))
            raise TreeError(f"Subtree includes itself: {chain}", file, line)
        root_raw, arg_decl, root_line = self._subtree_root(raw, params, doc, target_file, file)
        values = self._subtree_args(raw, params, arg_decl, scope, line)
        inner = Scope(doc, target_file, values, tuple(arg_decl), (*scope.stack, label))
        node = self.node(root_raw, inner, root_line)
        if name is not None:
            node.name = name
        return node

    @staticmethod
    def _subtree_file(raw: YMap, other: str | None, file: str) -> str:
        """The file the sub-tree is in: this one, or ``other`` relative to it."""
        if other is None:
            return file
        target_file = str(Path(file).parent / other)
        if not Path(target_file).is_file():
            raise TreeError(f"Subtree file {other!r} not found (looked for {target_file})", file,
                            raw.line_of("file", True))
        return target_file

    @staticmethod
    def _subtree_root(raw: YMap, params: dict, doc: YMap, target_file: str,
                      file: str) -> tuple[Any, dict[str, Any], int]:
        """``(root node, declared arguments, its line)``: the sub-tree ``use`` of ``doc``, or its ``tree:``."""
        use, other, args = params.get("use"), params.get("file"), params.get("args") or {}
        if use is None:
            if "tree" not in doc:
                raise TreeError(f"{other} has no 'tree:' to include", file, raw.line_of("file", True))
            if args:
                raise TreeError("Subtree 'args' need 'use' (only named sub-trees take arguments)", file,
                                raw.line_of("args"))
            return doc["tree"], {}, doc.line_of("tree", True)
        subs = doc.get("subtrees") or {}
        if use not in subs:
            known = ", ".join(subs) or "none"
            raise TreeError(f"unknown sub-tree {use!r}{suggest(use, subs)} (sub-trees in "
                            f"{Path(target_file).name}: {known})", file, raw.line_of("use", True))
        root_raw, arg_decl = subtree_parts(subs, use, target_file)
        return root_raw, arg_decl, subs[use].line

    @staticmethod
    def _subtree_args(raw: YMap, params: dict, arg_decl: dict[str, Any], scope: Scope,
                      line: int) -> dict[str, Any] | None:
        """The sub-tree's argument values: given, else defaults (``None`` while checking a template)."""
        if scope.args is None:
            return None  # template check: keep placeholders
        file, use, args = scope.file, params.get("use"), params.get("args") or {}
        for a in args:
            if a not in arg_decl:
                raise TreeError(f"sub-tree {use!r} has no argument {a!r}{suggest(a, arg_decl)} "
                                f"(arguments: {', '.join(arg_decl) or 'none'})", file,
                                params["args"].line_of(a))
        values: dict[str, Any] = {}
        for a, default in arg_decl.items():
            if a in args:
                values[a] = args[a]
            elif default is REQUIRED:
                raise TreeError(f"sub-tree {use!r} needs argument {a!r} (arguments: {', '.join(arg_decl)})",
                                file, raw.line_of("args") if "args" in raw else line)
            else:
                values[a] = default
        return values
