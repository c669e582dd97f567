"""YAML -> validated py_trees tree: the node-type registry, the file format, file:line errors.

A task file declares a behaviour tree and, optionally, how to run it::

    version: 1
    run:                      # optional: defaults for `bedtask run` (CLI options override)
      driver: sim-hsr
      strategy: oracle
      rollouts: 3
    subtrees:                 # optional: named, parameterised sub-trees
      side:
        args: [side]
        tree: {type: MoveToSide, side: "${side}"}
    tree:                     # the root node
      type: Sequence
      children:
        - {type: Subtree, use: side, args: {side: bottom}}

Every node is a mapping with ``type`` (a registered node type, see
:data:`NODE_TYPES`), an optional ``name``, the type's parameters, an optional
``blackboard`` mapping (port -> key) that moves a port to another key, and its
children: ``children: [...]`` for a composite, ``child: {...}`` for a decorator
(none for a behaviour).  ``Subtree`` nodes are expanded in place: ``use`` names
a sub-tree of this file (or of ``file``, a path relative to this one), ``args``
fill its ``${arg}`` placeholders.  The full reference is ``docs/yaml-format.md``.

Validation happens before anything is built and stops at the first problem,
reported as one :class:`TreeError` line ``file:line: message``: YAML syntax,
an unknown node type ("did you mean"), an unknown or missing parameter (with
the accepted ones), a value of the wrong type, a decorator without exactly one
child, a composite without children, a blackboard key that a node reads but no
node writes, an unknown run option.  Nothing is ever substituted silently.

Built trees get their resources at ``setup`` time (``BehaviourTree.setup(driver=...,
strategy=..., images=...)``, see :mod:`bedtask.behaviours`).
"""

from __future__ import annotations

import difflib
import inspect
import re
import reprlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees
import yaml

from . import behaviours as bh
from .errors import ConfigError
from .nodespec import REQUIRED, Param, at_least, declarations
from .registry import DRIVERS, Registry

# --------------------------------------------------------------------------- errors


class TreeError(ConfigError):
    """A problem in a tree or task file.  ``str()`` is one line: ``file:line: message``."""

    def __init__(self, message: str, file: str | Path | None = None, line: int | None = None) -> None:
        self.message = message
        self.file = str(file) if file is not None else None
        self.line = line
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.file or "<tree>"
        if self.line is not None:
            where += f":{self.line}"
        message = self.message if len(self.message) <= MAX_MESSAGE else self.message[:MAX_MESSAGE - 3] + "..."
        return _printable(f"{where}: {message}")


#: What a task file may hold.  Past a limit the file is refused (file:line) before it can use much memory
#: or time: aliases (``*name``) count as copies of their anchor's value, and ``Subtree`` expansions as copies
#: of the sub-tree.
MAX_FILE_BYTES = 1 << 20
MAX_YAML_VALUES = 20_000  # values (scalars, lists, mappings) of one file, aliases expanded
MAX_YAML_DEPTH = 100  # lists and mappings nested in one another
MAX_TREE_NODES = 10_000  # nodes expanded by one load: the tree and the sub-tree templates
MAX_TREE_DEPTH = 100  # nodes nested in one another, through sub-trees
MAX_COPIED_VALUES = 200_000  # parameter values copied while expanding sub-trees
MAX_MESSAGE = 1000  # characters of an error message


def _printable(text: str) -> str:
    """``text`` on one line: control characters (newlines included) and unpaired surrogates escaped."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxset, _REPR.maxdict = 2, 4, 4, 4, 4


def _short(value: Any) -> str:
    """``repr(value)``, cut short: error messages quote values, never a file's contents."""
    return _REPR.repr(value)


# --------------------------------------------------------------------------- YAML with line numbers


class YMap(dict):
    """A YAML mapping that remembers where it and each of its keys and values start (1-based lines)."""

    file: str = ""
    line: int = 0

    def __init__(self) -> None:
        super().__init__()
        self.key_lines: dict[Any, int] = {}
        self.value_lines: dict[Any, int] = {}

    def line_of(self, key: Any, value: bool = False) -> int:
        """Line of ``key`` (or of its value), falling back to the mapping's own line."""
        table = self.value_lines if value else self.key_lines
        return table.get(key, self.line)


class YList(list):
    """A YAML sequence that remembers where it and each of its items start."""

    file: str = ""
    line: int = 0

    def __init__(self) -> None:
        super().__init__()
        self.item_lines: list[int] = []


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, with line numbers kept and limits on what a file expands to.

    Composing counts every value, an alias as a copy of its anchor's value (:data:`MAX_YAML_VALUES`), and
    the nesting (:data:`MAX_YAML_DEPTH`), so an exponential shape (anchors of aliases of aliases, "billion
    laughs") or deep brackets are refused at the line that crosses the limit, before anything is copied.
    """

    filename = "<string>"

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.values = 0  # values composed so far, aliases expanded
        self.depth = 0
        self.sizes: dict[yaml.Node, int] = {}  # node -> the number of values it expands to

    def _count(self, n: int, mark) -> None:
        self.values += n
        if self.values > MAX_YAML_VALUES:
            raise TreeError(f"the file expands to more than {MAX_YAML_VALUES} values (an alias *name counts as a "
                            "copy of its anchor's value)", self.filename, mark.line + 1)

    def compose_node(self, parent, index):
        mark = self.peek_event().start_mark
        if self.check_event(yaml.AliasEvent):
            node = super().compose_node(parent, index)
            if node not in self.sizes:
                raise TreeError("an alias refers to the value it is inside of (a recursive value)", self.filename,
                                mark.line + 1)
            self._count(self.sizes[node], mark)
            return node
        self._count(1, mark)
        self.depth += 1
        if self.depth > MAX_YAML_DEPTH:
            raise TreeError(f"lists and mappings are nested deeper than {MAX_YAML_DEPTH} levels", self.filename,
                            mark.line + 1)
        try:
            node = super().compose_node(parent, index)
        finally:
            self.depth -= 1
        if isinstance(node, yaml.SequenceNode):
            self.sizes[node] = 1 + sum(self.sizes[c] for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            self.sizes[node] = 1 + sum(self.sizes[k] + self.sizes[v] for k, v in node.value)
        else:
            self.sizes[node] = 1
        return node

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep)
        except (TreeError, yaml.YAMLError):
            raise
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError, IndexError) as exc:
            # a scalar PyYAML resolves or is told (!!int, !!timestamp, ...) to read, that does not read so
            what = node.tag.rpartition(":")[2] or "value"
            why = f" ({_short(str(exc))[1:-1]})" if isinstance(exc, ValueError) and str(exc) else ""
            if what == "int" and "digits" in str(exc):
                why = " (too many digits)"
            value = _short(node.value) if isinstance(node, yaml.ScalarNode) else f"this {node.id}"
            raise TreeError(f"cannot read {value} as a YAML {what}{why}", self.filename,
                            node.start_mark.line + 1) from None


# YAML 1.1 (PyYAML) reads a float only with a dot and a signed exponent (1.0e+3); read 1e3, 1E-3, 2.5e3 and
# .5e3 as floats too, as YAML 1.2 and JSON do.
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> YMap:
    loader.flatten_mapping(node)
    m = YMap()
    m.file, m.line = loader.filename, node.start_mark.line + 1
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        kline = key_node.start_mark.line + 1
        if not isinstance(key, str | int | float | bool) or key is None:
            raise TreeError(f"mapping keys must be plain words, got {_kind_of(key)}", loader.filename, kline)
        if key in m:
            raise TreeError(f"duplicate key {_short(key)} (first given on line {m.key_lines[key]})", loader.filename,
                            kline)
        m[key] = loader.construct_object(value_node, deep=True)
        m.key_lines[key] = kline
        m.value_lines[key] = value_node.start_mark.line + 1
    return m


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> YList:
    seq = YList()
    seq.file, seq.line = loader.filename, node.start_mark.line + 1
    for item in node.value:
        seq.append(loader.construct_object(item, deep=True))
        seq.item_lines.append(item.start_mark.line + 1)
    return seq


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def _clip(text: str, n: int = 160) -> str:
    """PyYAML's problem text, cut short (it may quote the file: an anchor's or a tag's name)."""
    return text if len(text) <= n else text[:n - 3] + "..."


def load_yaml(path: str | Path, text: str | None = None) -> Any:
    """Parse a YAML file into :class:`YMap`/:class:`YList`/scalars, raising :class:`TreeError` for any problem."""
    path = Path(path)
    if text is None:
        try:
            with open(path, "rb") as f:
                raw = f.read(MAX_FILE_BYTES + 1)  # never more, whatever the file is (/dev/zero)
        except FileNotFoundError:
            raise TreeError("no such file", path) from None
        except IsADirectoryError:
            raise TreeError("is a directory, not a YAML file", path) from None
        except OSError as exc:
            raise TreeError(f"cannot read: {exc.strerror}", path) from None
        if len(raw) > MAX_FILE_BYTES:
            raise TreeError(f"the file is larger than {MAX_FILE_BYTES // 1024} KiB: not a task file", path,
                            raw.count(b"\n", 0, MAX_FILE_BYTES) + 1)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise TreeError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})", path,
                            raw.count(b"\n", 0, exc.start) + 1) from None
    elif len(text) > MAX_FILE_BYTES:
        raise TreeError(f"the text is longer than {MAX_FILE_BYTES // 1024} KiB: not a task file", path,
                        text.count("\n", 0, MAX_FILE_BYTES) + 1)
    try:
        loader = _Loader(text)
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow, anywhere in the text
        code = exc.character if isinstance(exc.character, int) else ord(exc.character)
        what = "control character" if code < 0x20 or 0x7F <= code <= 0x9F else "character"
        raise TreeError(f"{what} U+{code:04X} is not allowed in a YAML file (inside double quotes, write it as "
                        f"an escape: \"\\x{code:02X}\")" if code <= 0xFF else
                        f"{what} U+{code:04X} is not allowed in a YAML file", path,
                        text.count("\n", 0, exc.position) + 1) from None
    loader.filename = str(path)
    try:
        data = loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        what = _clip(exc.problem or exc.context or "invalid YAML")
        ctx = ""
        if exc.context and exc.problem:
            cline = exc.context_mark.line + 1 if exc.context_mark is not None else None
            ctx = f" ({_clip(exc.context)}" + (f" started on line {cline}" if cline and cline != line else "") + ")"
        raise TreeError(f"YAML syntax error: {what}{ctx}", path, line) from None
    except yaml.YAMLError as exc:
        raise TreeError(f"YAML error: {_clip(str(exc))}", path) from None
    except RecursionError:  # a safety net: MAX_YAML_DEPTH stops nesting long before the interpreter's limit
        raise TreeError(f"lists and mappings are nested too deeply (at most {MAX_YAML_DEPTH} levels)", path) \
            from None
    finally:
        loader.dispose()
    if data is None:
        raise TreeError("the file is empty", path, 1)
    return data


# --------------------------------------------------------------------------- node types


@dataclass
class NodeType:
    """A node type usable from YAML.

    ``kind`` is ``"behaviour"`` (no children), ``"composite"`` (one or more) or
    ``"decorator"`` (exactly one).  ``build(name, params, keys, children)``
    makes the py_trees node.  ``reads``/``writes`` are the blackboard ports
    (port -> default key) used to check the wiring; ``clears`` are write ports
    that only reset a key (they do not count as writers).
    """

    name: str
    kind: str
    build: Callable[..., py_trees.behaviour.Behaviour]
    params: dict[str, Param] = field(default_factory=dict)
    reads: dict[str, str] = field(default_factory=dict)
    writes: dict[str, str] = field(default_factory=dict)
    clears: tuple[str, ...] = ()
    doc: str = ""

    @property
    def ports(self) -> dict[str, str]:
        """All blackboard ports, port -> default key."""
        return {**self.reads, **self.writes}

    def summary(self) -> str:
        """The first line of the documentation."""
        return (self.doc.strip().splitlines() or [""])[0]


#: Node types by name.  Register your own with :func:`register_behaviour` / :func:`register_node_type`.
NODE_TYPES = Registry("node type")


def register_node_type(node_type: NodeType) -> NodeType:
    """Add ``node_type`` to :data:`NODE_TYPES` (error if the name is taken by another)."""
    NODE_TYPES.register(node_type.name, node_type)
    return node_type


def _doc(cls: type) -> str:
    return inspect.getdoc(cls) or ""


def register_behaviour(cls: type, name: str | None = None) -> NodeType:
    """Register a leaf behaviour class that follows the :class:`~bedtask.behaviours.BedBehaviour` conventions:
    ``cls(name=..., keys=..., **params)`` with ``PARAMS``/``READS``/``WRITES`` declared."""
    decl = declarations(cls)
    writes = {**decl.writes, **getattr(cls, "COMMON_WRITES", {})}

    def build(name, params, keys, children):
        return cls(name=name, keys=keys or None, **params)

    return register_node_type(NodeType(name or cls.__name__, "behaviour", build, decl.params, decl.reads, writes,
                                       doc=_doc(cls)))


def _register_builtins() -> None:
    for cls in bh.BEHAVIOURS.values():
        register_behaviour(cls)

    ra = bh.RecordAttempt
    register_node_type(NodeType(
        "RecordAttempt", "decorator",
        lambda name, params, keys, children: ra(name=name, child=children[0], keys=keys or None, **params),
        dict(ra.PARAMS), {}, dict(ra.WRITES), clears=ra.CLEARS, doc=_doc(ra)))

    def composite(cls, memory_default):
        def build(name, params, keys, children):
            return cls(name=name, memory=params.get("memory", memory_default), children=children)
        return build

    register_node_type(NodeType(
        "Sequence", "composite", composite(py_trees.composites.Sequence, True),
        {"memory": Param("bool", True, "resume at the running child (true) or restart from the first (false)")},
        doc="Run the children in order; FAILURE at the first that fails, SUCCESS when all succeed."))
    register_node_type(NodeType(
        "Selector", "composite", composite(py_trees.composites.Selector, False),
        {"memory": Param("bool", False, "resume at the running child (true) or re-check higher priorities (false)")},
        doc="Try the children in order; SUCCESS at the first that succeeds, FAILURE when all fail."))

    def parallel(name, params, keys, children):
        policy = params.get("policy", "success_on_all")
        sync = params.get("synchronise", True)
        pol = (py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=sync) if policy == "success_on_all"
               else py_trees.common.ParallelPolicy.SuccessOnOne())
        return py_trees.composites.Parallel(name=name, policy=pol, children=children)

    register_node_type(NodeType(
        "Parallel", "composite", parallel,
        {"policy": Param("str", "success_on_all", "when the parallel succeeds",
                         choices=("success_on_all", "success_on_one")),
         "synchronise": Param("bool", True, "with success_on_all: do not re-tick children that succeeded")},
        doc="Tick all children every tick; FAILURE as soon as one fails, SUCCESS by its policy."))

    def decorator(cls, **fixed):
        def build(name, params, keys, children):
            return cls(name=name, child=children[0], **params, **fixed)
        return build

    register_node_type(NodeType(
        "Retry", "decorator", decorator(py_trees.decorators.Retry),
        {"num_failures": Param("int", doc="give up (FAILURE) at this many failures of the child", check=at_least(1))},
        doc="Re-run the child after it fails; FAILURE at the num_failures-th failure, SUCCESS when it succeeds."))
    register_node_type(NodeType(
        "Repeat", "decorator", decorator(py_trees.decorators.Repeat),
        {"num_success": Param("int", doc="SUCCESS after this many successes of the child (-1: forever)")},
        doc="Re-run the child after it succeeds, num_success times; FAILURE when it fails."))
    for nm, cls, doc in (
        ("FailureIsSuccess", py_trees.decorators.FailureIsSuccess, "Turn the child's FAILURE into SUCCESS."),
        ("SuccessIsFailure", py_trees.decorators.SuccessIsFailure, "Turn the child's SUCCESS into FAILURE."),
        ("Inverter", py_trees.decorators.Inverter, "Swap the child's SUCCESS and FAILURE."),
    ):
        register_node_type(NodeType(nm, "decorator", decorator(cls), {}, doc=doc))
    for nm, cls, doc in (
        ("Success", py_trees.behaviours.Success, "Always SUCCESS (a placeholder)."),
        ("Failure", py_trees.behaviours.Failure, "Always FAILURE (a placeholder)."),
        ("Running", py_trees.behaviours.Running, "Always RUNNING (a placeholder)."),
    ):
        register_node_type(NodeType(nm, "behaviour", lambda name, params, keys, children, c=cls: c(name=name),
                                    {}, doc=doc))
    register_node_type(NodeType(
        "Subtree", "subtree", lambda *a, **k: None,
        {"use": Param("str", None, "name of a sub-tree under 'subtrees:' (of this file, or of 'file')",
                      nullable=True),
         "file": Param("str", None, "another task file, relative to this one; without 'use', its 'tree:'",
                       nullable=True),
         "args": Param("mapping", None, "values for the sub-tree's ${arg} placeholders", nullable=True)},
        doc="Expand a named sub-tree (or another file's tree) here, filling its ${arg} placeholders."))


_register_builtins()

#: Keys every node accepts besides its parameters.
RESERVED = ("type", "name", "children", "child", "blackboard", "doc")


# --------------------------------------------------------------------------- the parsed tree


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


_PLACEHOLDER = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


@dataclass
class _Scope:
    """Where we are while parsing: the file's document, sub-tree arguments, and the include stack."""

    doc: YMap
    file: str
    args: dict[str, Any] | None  # None: checking a sub-tree template without arguments
    arg_names: tuple[str, ...] = ()
    stack: tuple[str, ...] = ()


class _Unresolved(str):
    """A value still holding a ``${arg}`` placeholder (sub-tree template check): its type is not checked."""


class _Budget:
    """How many parameter values one load has copied, against :data:`MAX_COPIED_VALUES`."""

    def __init__(self) -> None:
        self.copied = 0

    def spend(self, file: str, line: int) -> None:
        self.copied += 1
        if self.copied > MAX_COPIED_VALUES:
            raise TreeError(f"expanding the sub-trees copies more than {MAX_COPIED_VALUES} parameter values "
                            "(each Subtree copies its sub-tree's)", file, line)


def _substitute(budget: _Budget, value: Any, scope: _Scope, file: str, line: int) -> Any:
    budget.spend(file, line)
    if not isinstance(value, str) or "${" not in value:
        if isinstance(value, YMap):
            out = YMap()
            out.file, out.line = value.file, value.line
            out.key_lines, out.value_lines = value.key_lines, value.value_lines
            for k, v in value.items():
                out[k] = _substitute(budget, v, scope, file, value.line_of(k, True))
            return out
        if isinstance(value, YList):
            out_l = YList()
            out_l.file, out_l.line, out_l.item_lines = value.file, value.line, value.item_lines
            for i, v in enumerate(value):
                out_l.append(_substitute(budget, v, scope, file, value.item_lines[i]))
            return out_l
        return value
    names = _PLACEHOLDER.findall(value)
    if not names or _PLACEHOLDER.sub("", value).count("${"):
        raise TreeError(f"malformed placeholder in {value!r}: write ${{name}}", file, line)
    for n in names:
        if n not in scope.arg_names:
            takes = ", ".join(scope.arg_names) or "none"
            where = f"sub-tree '{scope.stack[-1]}'" if scope.stack else "the main tree"
            raise TreeError(f"unknown placeholder ${{{n}}}: {where} takes arguments: {takes}", file, line)
    if scope.args is None:
        return _Unresolved(value)
    m = _PLACEHOLDER.fullmatch(value)
    if m:
        return scope.args[m.group(1)]
    return _PLACEHOLDER.sub(lambda mm: str(scope.args[mm.group(1)]), value)


def _kind_of(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "nothing (null)"
    return f"{type(value).__name__} {_short(value)}"


def _type_of(value: Any) -> str:
    """What ``value`` is, in words, without quoting it (for another file's contents)."""
    if isinstance(value, dict | list) or value is None:
        return _kind_of(value)
    return {str: "a string", int: "an integer", float: "a number", bool: "true or false"}.get(
        type(value), f"a {type(value).__name__}")


def _joined(problem: str) -> str:
    """`` must be ...`` problems read on after the parameter's name; others after a colon."""
    return f" {problem}" if problem.startswith("must") else f": {problem}"


def _suggest(word: str, options) -> str:
    if len(str(word)) > 100:
        return ""
    close = difflib.get_close_matches(str(word), list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


class _Parser:
    """Turns YAML documents into :class:`TreeNode` trees, checking everything on the way."""

    def __init__(self) -> None:
        self.docs: dict[str, YMap] = {}
        #: file -> YAML text given instead of the file's contents (``load(path, text=...)``)
        self.texts: dict[str, str] = {}
        self.nodes = 0  # nodes expanded, against MAX_TREE_NODES
        self.depth = 0
        self.budget = _Budget()

    def document(self, path: str | Path, included_from: tuple[str, int, str] | None = None) -> YMap:
        """The parsed file ``path``; ``included_from`` is ``(file, line, as written)`` of a ``Subtree file:``."""
        path = str(Path(path))
        if path not in self.docs:
            data = load_yaml(path, self.texts.get(path))
            if not isinstance(data, YMap):
                if included_from is not None:  # say what it is, never what it holds
                    file, line, other = included_from
                    raise TreeError(f"Subtree file {other!r} is not a task file: it holds {_type_of(data)}, not a "
                                    "mapping with 'tree:' or 'subtrees:'", file, line)
                raise TreeError(f"a task file must be a mapping with 'tree:' (and optionally 'run:', 'subtrees:'), "
                                f"got {_kind_of(data)}", path, getattr(data, "line", 1) or 1)
            check_top_level(data, path)
            self.docs[path] = data
        return self.docs[path]

    # -- nodes ----------------------------------------------------------------
    def node(self, raw: Any, scope: _Scope, line: int) -> TreeNode:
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

    def _node(self, raw: Any, scope: _Scope, line: int) -> TreeNode:
        file = scope.file
        if not isinstance(raw, YMap):
            hint = ""
            if isinstance(raw, str) and raw in NODE_TYPES:
                hint = f" (write `type: {raw}`)"
            raise TreeError(f"a tree node must be a mapping with a 'type' key, got {_kind_of(raw)}{hint}", file, line)
        line = raw.line
        if "type" not in raw:
            single = [k for k in raw if k in NODE_TYPES]
            hint = f" (write `type: {single[0]}` and its parameters beside it)" if single else ""
            raise TreeError(f"tree node has no 'type' key{hint}", file, line)
        tname = _substitute(self.budget, raw["type"], scope, file, raw.line_of("type", True))
        tline = raw.line_of("type", True)
        if not isinstance(tname, str) or isinstance(tname, _Unresolved):
            raise TreeError(f"'type' must be a node type name, got {_kind_of(tname)}", file, tline)
        if tname not in NODE_TYPES:
            raise TreeError(str(NODE_TYPES.unknown(tname)), file, tline)
        nt: NodeType = NODE_TYPES.get(tname)

        # parameters and reserved keys
        accepted = list(nt.params) + ["name", "blackboard", "doc"] + (
            ["children"] if nt.kind == "composite" else ["child"] if nt.kind == "decorator" else [])
        for key in raw:
            if key in ("type", "name", "blackboard", "doc") or key in nt.params:
                continue
            if key in ("children", "child"):
                continue  # checked with the children below
            raise TreeError(f"{tname} has no parameter {key!r}{_suggest(key, accepted)} "
                            f"(accepted: {', '.join(accepted)})", file, raw.line_of(key))
        params: dict[str, Any] = {}
        for pname, spec in nt.params.items():
            if pname not in raw:
                if spec.required:
                    raise TreeError(f"{tname} needs parameter {pname!r}: {spec.doc} (accepted: "
                                    f"{', '.join(accepted)})", file, line)
                continue
            vline = raw.line_of(pname, True)
            value = _substitute(self.budget, raw[pname], scope, file, vline)
            if not isinstance(value, _Unresolved):
                problem = spec.problem(value)
                if problem:
                    raise TreeError(f"{tname}: parameter {pname!r}{_joined(problem)}", file, vline)
            params[pname] = value
        name = tname
        if "name" in raw:
            name = _substitute(self.budget, raw["name"], scope, file, raw.line_of("name", True))
            if not isinstance(name, str) or not name.strip():
                raise TreeError(f"'name' must be a non-empty string, got {_kind_of(name)}", file,
                                raw.line_of("name", True))
        keys = self.blackboard(raw, nt, scope) if nt.kind != "subtree" else {}

        if nt.kind == "subtree":
            for key in ("children", "child", "blackboard"):
                if key in raw:
                    raise TreeError(f"Subtree takes no {key!r}: the sub-tree it names is expanded here",
                                    file, raw.line_of(key))
            return self.subtree(raw, params, name if "name" in raw else None, scope, line)

        children = self.children(raw, nt, scope)
        return TreeNode(nt, str(name), params, keys, children, file, line)

    def blackboard(self, raw: YMap, nt: NodeType, scope: _Scope) -> dict[str, str]:
        keys = dict(nt.ports)
        if "blackboard" not in raw:
            return keys
        bb = raw["blackboard"]
        bline = raw.line_of("blackboard", True)
        if not isinstance(bb, YMap):
            raise TreeError(f"{nt.name}: 'blackboard' must map port names to keys, got {_kind_of(bb)}",
                            scope.file, bline)
        for port, key in bb.items():
            kline = bb.line_of(port)
            if port not in nt.ports:
                ports = ", ".join(sorted(nt.ports)) or "none"
                raise TreeError(f"{nt.name} has no blackboard port {port!r}{_suggest(port, nt.ports)} "
                                f"(ports: {ports})", scope.file, kline)
            key = _substitute(self.budget, key, scope, scope.file, bb.line_of(port, True))
            if isinstance(key, _Unresolved):
                keys[port] = str(key)
                continue
            problem = Param("key").problem(key)
            if problem:
                raise TreeError(f"{nt.name}: blackboard port {port!r} {problem}", scope.file, bb.line_of(port, True))
            keys[port] = key
        return keys

    def children(self, raw: YMap, nt: NodeType, scope: _Scope) -> list[TreeNode]:
        file = scope.file
        has_children, has_child = "children" in raw, "child" in raw
        if nt.kind == "behaviour":
            if has_children or has_child:
                key = "children" if has_children else "child"
                raise TreeError(f"{nt.name} is a behaviour and takes no children", file, raw.line_of(key))
            return []
        if nt.kind == "composite":
            if has_child:
                raise TreeError(f"{nt.name} is a composite: give its children as a list under 'children:', "
                                "not 'child:'", file, raw.line_of("child"))
            if not has_children:
                raise TreeError(f"{nt.name} is a composite and needs 'children:' (a list of one or more nodes)",
                                file, raw.line)
            items = raw["children"]
            if not isinstance(items, YList):
                raise TreeError(f"{nt.name}: 'children' must be a list of nodes, got {_kind_of(items)}", file,
                                raw.line_of("children", True))
            if not items:
                raise TreeError(f"{nt.name} is a composite and needs at least one child, got none", file,
                                raw.line_of("children"))
            return [self.node(item, scope, items.item_lines[i]) for i, item in enumerate(items)]
        # decorator: exactly one child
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
                            f"{n if n is not None else _kind_of(items)}", file, raw.line_of("children"))
        return [self.node(items[0], scope, items.item_lines[0])]

    # -- sub-trees ----------------------------------------------------------------
    def subtree(self, raw: YMap, params: dict, name: str | None, scope: _Scope, line: int) -> TreeNode:
        file = scope.file
        use, other, args = params.get("use"), params.get("file"), params.get("args") or {}
        if use is None and other is None:
            raise TreeError("Subtree needs 'use' (a sub-tree name) or 'file' (another task file), or both", file, line)
        if isinstance(use, _Unresolved) or isinstance(other, _Unresolved):
            raise TreeError("Subtree 'use' and 'file' cannot be ${...} placeholders", file, line)
        target_file = file
        if other is not None:
            target_file = str(Path(file).parent / other)
            if not Path(target_file).is_file():
                raise TreeError(f"Subtree file {other!r} not found (looked for {target_file})", file,
                                raw.line_of("file", True))
        doc = self.document(target_file, (file, raw.line_of("file", True), other) if other is not None else None)
        label = f"{Path(target_file).name}:{use}" if use else f"{Path(target_file).name}:tree"
        if label in scope.stack:
            chain = " -> ".join((*scope.stack, label))
            raise TreeError(f"Subtree includes itself: {chain}", file, line)
        if use is None:
            if "tree" not in doc:
                raise TreeError(f"{other} has no 'tree:' to include", file, raw.line_of("file", True))
            if args:
                raise TreeError("Subtree 'args' need 'use' (only named sub-trees take arguments)", file,
                                raw.line_of("args"))
            root_raw, arg_decl = doc["tree"], {}
            root_line = doc.line_of("tree", True)
        else:
            subs = doc.get("subtrees") or {}
            if use not in subs:
                known = ", ".join(subs) or "none"
                raise TreeError(f"unknown sub-tree {use!r}{_suggest(use, subs)} (sub-trees in "
                                f"{Path(target_file).name}: {known})", file, raw.line_of("use", True))
            root_raw, arg_decl = subtree_parts(subs, use, target_file)
            root_line = subs[use].line
        values: dict[str, Any] = {}
        if scope.args is None:
            values = None  # template check: keep placeholders
        else:
            for a in args:
                if a not in arg_decl:
                    raise TreeError(f"sub-tree {use!r} has no argument {a!r}{_suggest(a, arg_decl)} "
                                    f"(arguments: {', '.join(arg_decl) or 'none'})", file,
                                    params["args"].line_of(a))
            for a, default in arg_decl.items():
                if a in args:
                    values[a] = args[a]
                elif default is REQUIRED:
                    raise TreeError(f"sub-tree {use!r} needs argument {a!r} (arguments: {', '.join(arg_decl)})",
                                    file, raw.line_of("args") if "args" in raw else line)
                else:
                    values[a] = default
        inner = _Scope(doc, target_file, values, tuple(arg_decl), (*scope.stack, label))
        node = self.node(root_raw, inner, root_line)
        if name is not None:
            node.name = name
        return node


def subtree_parts(subs: YMap, use: str, file: str) -> tuple[Any, dict[str, Any]]:
    """The root node and the arguments (name -> default or REQUIRED) of sub-tree ``use``."""
    entry = subs[use]
    if not isinstance(entry, YMap):
        raise TreeError(f"sub-tree {use!r} must be a mapping with 'tree:' (and optionally 'args:'), got "
                        f"{_kind_of(entry)}", file, subs.line_of(use, True))
    for k in entry:
        if k not in ("tree", "args", "doc"):
            raise TreeError(f"sub-tree {use!r} has no key {k!r}{_suggest(k, ('tree', 'args', 'doc'))} "
                            "(accepted: tree, args, doc)", file, entry.line_of(k))
    if "tree" not in entry:
        raise TreeError(f"sub-tree {use!r} has no 'tree:'", file, entry.line)
    decl = entry.get("args")
    out: dict[str, Any] = {}
    if isinstance(decl, YList):
        for i, a in enumerate(decl):
            default = REQUIRED
            if isinstance(a, YMap) and len(a) == 1:  # - {name: default}
                (a, default), = a.items()
            if not isinstance(a, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", a):
                raise TreeError(f"sub-tree arguments are names (required) or {{name: default}} mappings, got "
                                f"{_kind_of(a)}", file, decl.item_lines[i])
            if a in out:
                raise TreeError(f"sub-tree {use!r} declares argument {a!r} twice", file, decl.item_lines[i])
            out[a] = default
    elif isinstance(decl, YMap):
        for a, default in decl.items():
            if not isinstance(a, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", a):
                raise TreeError(f"sub-tree argument names must be identifiers, got {a!r}", file, decl.line_of(a))
            out[a] = default
    elif decl is not None:
        raise TreeError(f"sub-tree {use!r}: 'args' must be a list of names or a mapping of names to defaults, "
                        f"got {_kind_of(decl)}", file, entry.line_of("args", True))
    return entry["tree"], out


# --------------------------------------------------------------------------- the run section


@dataclass
class RunSpec:
    """The ``run:`` section: how ``bedtask run`` runs the tree (every field has a default).

    ``drivers`` / ``strategies`` hold per-name parameters, used when that driver
    or strategy is the one chosen (so ``--strategy`` on the command line picks up
    the right ones).  ``lines`` maps each given field to its line, for errors.
    """

    driver: str = "sim-hsr"
    strategy: str = "oracle"
    blanket: str = "white"
    rollouts: int = 1
    seed: int = 0
    out: str | None = None
    max_ticks: int = 100_000
    tick_period: float | None = None
    max_wall: float | None = None
    images: bool = False
    drivers: dict[str, dict] = field(default_factory=dict)
    strategies: dict[str, dict] = field(default_factory=dict)
    file: str | None = None
    lines: dict[str, int] = field(default_factory=dict)

    def line(self, name: str) -> int | None:
        """The line of field ``name`` in the file, if it was given there."""
        return self.lines.get(name)


RUN_FIELDS: dict[str, Param] = {
    "driver": Param("str", "sim-hsr", "the driver (robot) to run on: sim-hsr, sim-fetch, stub, ..."),
    "strategy": Param("str", "oracle", "the pick-point strategy"),
    "blanket": Param("str", "white", "the blanket preset, for simulated drivers (white, yb, teal)"),
    "rollouts": Param("int", 1, "how many rollouts", check=at_least(1)),
    "seed": Param("int", 0, "rollout r is reset with seed + r", check=at_least(0)),
    "out": Param("str", None, "output folder (default: runs/<file name>)", nullable=True),
    "max_ticks": Param("int", 100_000, "give a rollout up after this many ticks", check=at_least(1)),
    "tick_period": Param("float", None, "seconds per tick: each tick is padded to it (null: the driver's, and a "
                         "tick waiting for a pick point is padded to bedtask.run.WAIT_TICK_PERIOD)", nullable=True,
                         check=lambda v: None if 0 <= v < float("inf") else f"must be >= 0 seconds, got {v}"),
    "max_wall": Param("float", None, "give a rollout up after this many wall seconds (null: no limit)",
                      nullable=True, check=lambda v: None if v > 0 else f"must be > 0 seconds, got {v}"),
    "images": Param("bool", False, "save images of every attempt"),
    "drivers": Param("mapping", None, "parameters per driver name", nullable=True),
    "strategies": Param("mapping", None, "parameters per strategy name", nullable=True),
}

TOP_LEVEL = ("version", "description", "run", "tree", "subtrees")


def check_top_level(doc: YMap, file: str) -> None:
    """Check the file's top-level keys and ``version``."""
    for k in doc:
        if k not in TOP_LEVEL:
            raise TreeError(f"unknown top-level key {k!r}{_suggest(k, TOP_LEVEL)} (accepted: {', '.join(TOP_LEVEL)})",
                            file, doc.line_of(k))
    if "version" in doc and doc["version"] != 1:
        raise TreeError(f"unsupported version {doc['version']!r} (this bedtask reads version 1)", file,
                        doc.line_of("version", True))
    if "tree" not in doc and "subtrees" not in doc:
        raise TreeError("the file has neither 'tree:' nor 'subtrees:'", file, doc.line)
    if "subtrees" in doc and not isinstance(doc["subtrees"], YMap):
        raise TreeError(f"'subtrees' must map names to sub-trees, got {_kind_of(doc['subtrees'])}", file,
                        doc.line_of("subtrees", True))


def parse_run(doc: YMap, file: str) -> RunSpec:
    """The validated ``run:`` section of ``doc`` (defaults where absent)."""
    spec = RunSpec(file=file)
    if "run" not in doc:
        return spec
    raw = doc["run"]
    if not isinstance(raw, YMap):
        raise TreeError(f"'run' must be a mapping of run options, got {_kind_of(raw)}", file, doc.line_of("run", True))
    for key, value in raw.items():
        if key not in RUN_FIELDS:
            raise TreeError(f"unknown run option {key!r}{_suggest(key, RUN_FIELDS)} "
                            f"(accepted: {', '.join(RUN_FIELDS)})", file, raw.line_of(key))
        problem = RUN_FIELDS[key].problem(value)
        if problem:
            raise TreeError(f"run option {key!r}{_joined(problem)}", file, raw.line_of(key, True))
        spec.lines[key] = raw.line_of(key, True)
        if key in ("drivers", "strategies"):
            table = {}
            for name, params in (value or {}).items():
                if not isinstance(params, dict):
                    raise TreeError(f"run option {key!r}: parameters of {name!r} must be a mapping, got "
                                    f"{_kind_of(params)}", file, value.line_of(name, True))
                table[str(name)] = dict(params)
            setattr(spec, key, table)
        else:
            setattr(spec, key, value)
    if spec.driver not in DRIVERS:
        raise TreeError(str(DRIVERS.unknown(spec.driver)), file, spec.line("driver"))
    for name in spec.drivers:
        if name not in DRIVERS:
            raise TreeError(f"run option 'drivers': {DRIVERS.unknown(name)}", file, raw["drivers"].line_of(name))
    for name, params in (raw.get("drivers") or {}).items():
        if params:
            check_params("driver", DRIVERS, str(name), params, file, raw["drivers"].line_of(name))
    check_strategy(spec, spec.strategy)
    for name, params in (raw.get("strategies") or {}).items():
        check_strategy(spec, str(name), params, raw["strategies"].line_of(name), build=True)
    return spec


def check_strategy(spec: RunSpec, name: str, params: dict | None = None, line: int | None = None, *,
                   build: bool = False) -> None:
    """Check that strategy ``name`` exists and takes ``params``, as :func:`check_params` does."""
    from .pickpoints import STRATEGIES

    if name not in STRATEGIES:
        raise TreeError(str(STRATEGIES.unknown(name)), spec.file, line or spec.line("strategy"))
    check_params("strategy", STRATEGIES, name, params, spec.file, line, build=build)


def check_params(kind: str, registry: Registry, name: str, params: dict | None, file: str | None,
                 line: int | None, *, build: bool = False) -> None:
    """Check that the ``kind`` (``"strategy"``, ``"driver"``) registered in ``registry`` as ``name`` takes
    ``params``, as building it would, and raise :class:`TreeError` at the offending line (of each value, when
    ``params`` is a YAML mapping; else ``line``).

    The names are checked against the class's declared ``PARAMS`` (:class:`~bedtask.nodespec.Param` specs)
    or, without them, its signature; the values against the ``PARAMS``.  With ``build`` (strategies only), a
    strategy whose ``validate_by_building`` allows it is then built once, for a combination of values its
    constructor refuses.
    """
    if not params:
        return
    try:
        factory = registry.get(name)
    except ConfigError as exc:  # e.g. it needs a package that is not installed: run would refuse it too
        raise TreeError(str(exc), file, line) from None
    declared = getattr(factory, "PARAMS", None)
    if not isinstance(declared, dict):
        declared = None
    accepted = list(declared) if declared is not None else _signature_params(factory)

    def where(p: Any, value: bool) -> int | None:
        return params.line_of(p, value) if isinstance(params, YMap) else line

    for p in params:
        if accepted is not None and p not in accepted:
            raise TreeError(f"{kind} {name!r} has no parameter {_short(p)}{_suggest(p, accepted)} "
                            f"(accepted: {', '.join(accepted) or 'none'})", file, where(p, False))
    for p, value in params.items():
        problem = declared[p].problem(value) if declared is not None else None
        if problem:
            raise TreeError(f"{kind} {name!r}: parameter {p!r}{_joined(problem)}", file, where(p, True))
    if build and kind == "strategy" and getattr(factory, "validate_by_building", True):
        from .pickpoints import make_strategy

        try:
            make_strategy(name, dict(params))
        except ConfigError as exc:
            raise TreeError(str(exc), file, line) from None


def _signature_params(factory: Callable) -> list[str] | None:
    """The keyword arguments ``factory`` takes, or ``None`` if it takes any (``**kwargs``) or cannot tell."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    return [p for p in sig.parameters if p not in ("self", "args", "kwargs")]


def check_node_strategies(tree: TreeNode) -> None:
    """Check the ``strategy`` and ``params`` of every ``SelectPickPoint`` that names its own strategy."""
    for node in tree.walk():
        name = node.params.get("strategy") if node.type.name == "SelectPickPoint" else None
        if isinstance(name, str):
            params = node.params.get("params")
            check_params("strategy", _strategies(), name, params if isinstance(params, dict) else None,
                         getattr(params, "file", None) or node.file, node.line, build=True)


def _strategies() -> Registry:
    from .pickpoints import STRATEGIES

    return STRATEGIES


# --------------------------------------------------------------------------- the task file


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


def load(path: str | Path, text: str | None = None) -> TaskFile:
    """Read and validate a task file; raises :class:`TreeError` (one line, with file:line) on any problem.

    With ``text``, that YAML is read as the file ``path`` (which need not exist; includes start at its folder).
    """
    parser = _Parser()
    file = str(Path(path))
    if text is not None:
        parser.texts[file] = text
    doc = parser.document(file)
    run = parse_run(doc, file)
    tree = None
    if "tree" in doc:
        tree = parser.node(doc["tree"], _Scope(doc, file, {}, ()), doc.line_of("tree", True))
        check_wiring(tree)
        check_node_strategies(tree)
        # constructors may still refuse a combination of values: build once to find out, with file:line
        _build_check(tree)
    subs = doc.get("subtrees") or {}
    for name in subs:
        root_raw, arg_decl = subtree_parts(subs, name, file)
        parser.node(root_raw, _Scope(doc, file, None, tuple(arg_decl), (f"{Path(file).name}:{name}",)),
                    subs[name].line)
    return TaskFile(file, tree, run, list(subs))


def _build_check(tree: TreeNode) -> None:
    root = tree.build()
    for node in root.iterate():
        bb = getattr(node, "blackboard", None)
        if bb is not None:
            bb.unregister(clear=False)


def validate(path: str | Path) -> TaskFile:
    """Alias of :func:`load`: validate ``path`` and return the parsed file."""
    return load(path)


# --------------------------------------------------------------------------- display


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
