"""YAML with line numbers, and the limits on what a task file may expand to.

:func:`load_yaml` reads a file (or text) with PyYAML's safe loader into :class:`YMap` / :class:`YList` /
scalars that remember the line of every key, value and item, so that every later check can say ``file:line``.
Whatever the file holds (too large, not UTF-8, an exponential shape of aliases, deep brackets, a value PyYAML
cannot read) becomes one :class:`~bedtask.trees.TreeError` line, never an exception from PyYAML.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from .errors import TreeError, kind_of, short

#: What a task file may hold.  Past a limit the file is refused (file:line) before it can use much memory
#: or time: aliases (``*name``) count as copies of their anchor's value (the sub-tree limits are in
#: :mod:`bedtask.trees.parser`).
MAX_FILE_BYTES = 1 << 20
MAX_YAML_VALUES = 20_000  # values (scalars, lists, mappings) of one file, aliases expanded
MAX_YAML_DEPTH = 100  # lists and mappings nested in one another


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
            why = f" ({short(str(exc))[1:-1]})" if isinstance(exc, ValueError) and str(exc) else ""
            if what == "int" and "digits" in str(exc):
                why = " (too many digits)"
            value = short(node.value) if isinstance(node, yaml.ScalarNode) else f"this {node.id}"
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
            raise TreeError(f"mapping keys must be plain words, got {kind_of(key)}", loader.filename, kline)
        if key in m:
            raise TreeError(f"duplicate key {short(key)} (first given on line {m.key_lines[key]})", loader.filename,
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


def _read(path: Path) -> str:
    """The file's text: at most :data:`MAX_FILE_BYTES`, UTF-8."""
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
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TreeError(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})", path,
                        raw.count(b"\n", 0, exc.start) + 1) from None


def _loader(path: Path, text: str) -> _Loader:
    """A loader for ``text`` (refusing a character YAML does not allow, anywhere in it)."""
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
    return loader


def _syntax_error(exc: yaml.MarkedYAMLError, path: Path) -> TreeError:
    """PyYAML's syntax error as one line, at the problem's line (and the context's, when another)."""
    mark = exc.problem_mark or exc.context_mark
    line = mark.line + 1 if mark is not None else None
    what = _clip(exc.problem or exc.context or "invalid YAML")
    ctx = ""
    if exc.context and exc.problem:
        cline = exc.context_mark.line + 1 if exc.context_mark is not None else None
        ctx = f" ({_clip(exc.context)}" + (f" started on line {cline}" if cline and cline != line else "") + ")"
    return TreeError(f"YAML syntax error: {what}{ctx}", path, line)


def load_yaml(path: str | Path, text: str | None = None) -> Any:
    """Parse a YAML file into :class:`YMap`/:class:`YList`/scalars, raising :class:`TreeError` for any problem."""
    path = Path(path)
    if text is None:
        text = _read(path)
    elif len(text) > MAX_FILE_BYTES:
        raise TreeError(f"the text is longer than {MAX_FILE_BYTES // 1024} KiB: not a task file", path,
                        text.count("\n", 0, MAX_FILE_BYTES) + 1)
    loader = _loader(path, text)
    try:
        data = loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        raise _syntax_error(exc, path) from None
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
