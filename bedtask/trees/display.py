"""Showing trees and node types: text and Graphviz renderings of a built tree, and the tables of node types,
strategies and checkers with their declared parameters (``bedtask nodes``, ``bedtask nodes --markdown``)."""

from __future__ import annotations

import py_trees

from .nodetypes import NODE_TYPES


def ascii_or_unicode_tree(root: py_trees.behaviour.Behaviour, unicode: bool = True, show_status: bool = False) -> str:
    """The tree as indented text (py_trees' own rendering)."""
    if unicode:
        return py_trees.display.unicode_tree(root, show_status=show_status)
    return py_trees.display.ascii_tree(root, show_status=show_status)


def _dot_escape(s: str) -> str:
    return s.replace("\\", "\\\\").replace('"', '\\"')


def to_dot(root: py_trees.behaviour.Behaviour, name: str = "bedtask") -> str:
    """The tree as Graphviz dot text, in py_trees' visual style (no graphviz needed to produce it)."""
    lines = [f'digraph "{_dot_escape(name)}" {{', '  graph [fontname="helvetica", rankdir=TB, ordering=out];',
             '  node [fontname="helvetica", fontsize=11];']
    ids: dict[int, str] = {}

    def style(node) -> str:
        if isinstance(node, py_trees.composites.Sequence):
            return 'shape=box, style=filled, fillcolor=orange, label="→ {}"'
        if isinstance(node, py_trees.composites.Selector):
            return 'shape=octagon, style=filled, fillcolor=cyan, label="? {}"'
        if isinstance(node, py_trees.composites.Parallel):
            return 'shape=parallelogram, style=filled, fillcolor=gold, label="⇉ {}"'
        if isinstance(node, py_trees.decorators.Decorator):
            return 'shape=ellipse, style=filled, fillcolor=ghostwhite, label="{}"'
        return 'shape=ellipse, style=filled, fillcolor=gray85, label="{}"'

    for i, node in enumerate(root.iterate()):
        ids[id(node)] = f"n{i}"
    for node in root.iterate():
        label = _dot_escape(node.name)
        extra = ""
        if isinstance(node, py_trees.decorators.Retry):
            extra = f"\\n(max {node.num_failures} failures)"
        lines.append(f"  {ids[id(node)]} [{style(node).format(label + extra)}];")
    for node in root.iterate():
        for child in node.children:
            lines.append(f"  {ids[id(node)]} -> {ids[id(child)]};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def node_types_table() -> list[tuple[str, str, str]]:
    """``(name, kind, one-line doc)`` for every registered node type."""
    return [(n, NODE_TYPES.get(n).kind, NODE_TYPES.get(n).summary()) for n in NODE_TYPES.names()]


# --------------------------------------------------------------------------- Markdown tables of parameters

#: What ``bedtask nodes --markdown --section`` prints.
SECTIONS = ("node-types", "strategies", "checkers")
_KIND_ORDER = ("composite", "decorator", "behaviour", "subtree")
_CHILDREN = {"behaviour": "none", "composite": "`children:` (one or more)", "decorator": "`child:` (exactly one)",
             "subtree": "none (it is replaced by the sub-tree)"}


def _yaml_value(value) -> str:
    """``value`` as YAML writes it (``true``, ``null``, ``[1, 2]``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    return str(value)


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def params_table(params: dict) -> str:
    """The Markdown table of ``params`` (name -> :class:`~bedtask.nodespec.Param`): name, accepts, default, doc."""
    rows = ["| parameter | accepts | default | meaning |", "|---|---|---|---|"]
    for name, spec in params.items():
        default = "**required**" if spec.required else f"`{_cell(_yaml_value(spec.default))}`"
        rows.append(f"| `{name}` | {_cell(spec.accepted())} | {default} | {_cell(spec.doc)} |")
    return "\n".join(rows) + "\n"


def _ports(nt) -> str:
    def listed(ports: dict) -> str:
        return ", ".join(f"`{p}` (`{k}`)" for p, k in ports.items()) or "none"

    writes = {p: k for p, k in nt.writes.items() if p not in nt.clears}
    line = f"Ports — reads: {listed(nt.reads)}; writes: {listed(writes)}"
    if nt.clears:
        line += "; clears " + ", ".join(f"`{nt.writes[p]}`" for p in nt.clears)
    return line + "."


def _node_type_markdown(name: str) -> str:
    nt = NODE_TYPES.get(name)
    summary = nt.summary().replace("``", "`")
    parts = [f"#### `{name}` — {nt.kind}\n", f"{summary} Children: {_CHILDREN[nt.kind]}.\n"]
    if nt.params:
        parts.append(params_table(nt.params))
    if nt.ports:
        parts.append(_ports(nt) + "\n")
    return "\n".join(parts)


def node_types_markdown(names: list[str] | None = None) -> str:
    """Each node type (all, or ``names``): a heading, its summary and children, its parameters, its ports."""
    if names is None:
        names = sorted(usable(NODE_TYPES), key=lambda n: (_KIND_ORDER.index(NODE_TYPES.get(n).kind), n))
    return "\n".join(_node_type_markdown(n) for n in names)


def usable(registry) -> list[str]:
    """The names of ``registry`` that can be used (a broken plug-in is left out: ``bedtask nodes`` reports it)."""
    return [n for n in registry.names() if registry.problem(n) is None]


def _registry_markdown(registry, names: list[str] | None, heading: str) -> str:
    """Each entry of ``registry`` (all, or ``names``): its parameters' table (under a heading unless one)."""
    names = usable(registry) if names is None else names
    out = []
    for name in names:
        table = params_table(getattr(registry.get(name), "PARAMS", None) or {})
        out.append(table if len(names) == 1 else f"{heading} `{name}`\n\n{table}")
    return "\n".join(out)


def markdown(section: str | None = None, names: list[str] | None = None) -> str:
    """``bedtask nodes --markdown``: the parameter tables of node types, strategies and checkers (all, or one
    ``section`` of :data:`SECTIONS`, or only ``names`` of it)."""
    from ..checkers import CHECKERS
    from ..pickpoints import STRATEGIES

    parts = {"node-types": lambda: node_types_markdown(names),
             "strategies": lambda: _registry_markdown(STRATEGIES, names, "####"),
             "checkers": lambda: _registry_markdown(CHECKERS, names, "####")}
    if section is not None:
        return parts[section]()
    titles = {"node-types": "Node types", "strategies": "Pick-point strategies", "checkers": "Coverage checkers"}
    return "\n".join(f"## {titles[s]}\n\n{parts[s]()}" for s in SECTIONS)
