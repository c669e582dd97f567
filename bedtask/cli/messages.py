"""What the ``bedtask`` commands say besides their output: an error line, a note."""

from __future__ import annotations

import sys


def fail(message: str, code: int = 2) -> int:
    """Print ``error: <message>`` on stderr and return the exit status ``code`` (2: a user error)."""
    print(f"error: {message}", file=sys.stderr)
    return code


def note(message: str) -> None:
    """A note on stderr, shown with ``--quiet`` too (it says what the command changed of what was asked)."""
    print(message, file=sys.stderr)
