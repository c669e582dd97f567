"""The learning pipeline's terminal output: :mod:`logging` for messages, :mod:`tqdm` for progress.

Every module logs to a child of the ``bedtask.learning`` logger; a library user configures logging as usual.
:func:`log_to_terminal` (what the ``bedtask train``, ``finetune`` and ``evaluate`` commands call) prints the
messages, one a line, on the ``sys.stderr`` of the moment, without breaking a progress bar."""

from __future__ import annotations

import logging
import sys

LOGGER = logging.getLogger("bedtask.learning")


class _TerminalHandler(logging.Handler):
    """Writes each record's message to whatever ``sys.stderr`` is when it writes, through ``tqdm.write`` so
    that a progress bar on the terminal is redrawn below it."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging must never raise
            self.handleError(record)


def log_to_terminal(level: int = logging.INFO) -> logging.Handler:
    """Print the ``bedtask.learning`` messages of ``level`` and above on stderr (once, however often called)."""
    for h in LOGGER.handlers:
        if isinstance(h, _TerminalHandler):
            return h
    handler = _TerminalHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    LOGGER.addHandler(handler)
    LOGGER.setLevel(level)
    return handler


def progress(iterable=None, total: int | None = None, desc: str = "", unit: str = "it"):
    """A :class:`tqdm.tqdm` progress bar on stderr, shown only on a terminal and while ``bedtask.learning``
    logs at INFO level (so a library caller who does not ask for the messages gets no bar either)."""
    from tqdm import tqdm

    quiet = not LOGGER.isEnabledFor(logging.INFO) or not LOGGER.hasHandlers()
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                disable=True if quiet else None, dynamic_ncols=True)
