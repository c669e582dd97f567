"""The one error a tree or task file can raise (:class:`TreeError`, ``file:line: message``) and the wording
helpers its messages share: values quoted short, kinds of values in words, "did you mean"."""

from __future__ import annotations

import difflib
import reprlib
from pathlib import Path
from typing import Any

from ..errors import ConfigError

MAX_MESSAGE = 1000  # characters of an error message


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
        return printable(f"{where}: {message}")


def printable(text: str) -> str:
    """``text`` on one line: control characters (newlines included) and unpaired surrogates escaped."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxset, _REPR.maxdict = 2, 4, 4, 4, 4


def short(value: Any) -> str:
    """``repr(value)``, cut short: error messages quote values, never a file's contents."""
    return _REPR.repr(value)


def kind_of(value: Any) -> str:
    """What ``value`` is, in words, quoting a scalar short (``"a mapping"``, ``"int 3"``)."""
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "nothing (null)"
    return f"{type(value).__name__} {short(value)}"


def type_of(value: Any) -> str:
    """What ``value`` is, in words, without quoting it (for another file's contents)."""
    if isinstance(value, dict | list) or value is None:
        return kind_of(value)
    return {str: "a string", int: "an integer", float: "a number", bool: "true or false"}.get(
        type(value), f"a {type(value).__name__}")


def joined(problem: str) -> str:
    """`` must be ...`` problems read on after the parameter's name; others after a colon."""
    return f" {problem}" if problem.startswith("must") else f": {problem}"


def suggest(word: str, options) -> str:
    """``"; did you mean 'x'?"`` for the option closest to ``word``, or ``""``."""
    if len(str(word)) > 100:
        return ""
    close = difflib.get_close_matches(str(word), list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""
