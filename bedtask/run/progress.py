"""The progress display of a run: on a terminal a tqdm bar over the rollouts (rate and ETA) whose postfix
shows the side, the attempt and the running action; plain lines otherwise; nothing with ``quiet``."""

from __future__ import annotations

import sys
from typing import TextIO

from tqdm import tqdm


class _Bar(tqdm):
    """A tqdm bar without tqdm's monitor thread (the runner refreshes it at every tick)."""

    monitor_interval = 0


class Progress:
    """The progress display: a tqdm bar on a terminal, plain lines otherwise (or nothing, ``quiet``)."""

    #: the bar: rollouts done of all, rate and ETA over rollouts, then the side, attempt and action
    BAR_FORMAT = "{n_fmt}/{total_fmt} rollouts |{bar:12}| {elapsed}<{remaining}, {rate_fmt}{postfix}"

    def __init__(self, stream: TextIO | None = None, quiet: bool = False, tty: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = self.stream.isatty() if tty is None else tty
        self._last_key: tuple | None = None
        self._bar: tqdm | None = None

    def update(self, rollout: int | None, total: int, side: str | None, attempt: int | None, action: str,
               eta: float | None, done: int | None = None) -> None:
        """Rollout ``rollout`` (numbered from 0, as ``results.jsonl`` and ``bedtask replay`` number them; ``None``:
        rollouts on several workers) of ``total`` is on ``side`` in ``attempt`` doing ``action``; ``done`` rollouts
        (default ``rollout``) are finished, and ``eta`` seconds are left (the plain lines' estimate; the bar makes
        its own from the rollouts' rate)."""
        if self.quiet:
            return
        where = f"{side} side" if side else "moving"
        att = f"attempt {attempt}" if attempt else "-"
        done = (rollout or 0) if done is None else done
        if self.tty:
            self._show(total, done, f"{where} | {att} | {action}")
            return
        key = (rollout, side, attempt, action.split(":")[0])
        if key != self._last_key:
            self._last_key = key
            eta_s = "--" if eta is None else _hms(eta)
            which = "rollouts" if rollout is None else f"rollout {rollout}"
            self.stream.write(f"{which} ({done}/{total} done) | {where} | {att} | {action} | ETA {eta_s}\n")
            self.stream.flush()

    def _show(self, total: int, done: int, postfix: str) -> None:
        if self._bar is None or self._bar.total != total:
            self.close()
            self._bar = _Bar(total=total, initial=done, file=self.stream, bar_format=self.BAR_FORMAT,
                             unit="rollout", dynamic_ncols=True, miniters=0, mininterval=0.1, smoothing=0)
        self._bar.set_postfix_str(postfix, refresh=False)
        self._bar.update(done - self._bar.n)  # redrawn at most every 0.1 s

    def message(self, text: str) -> None:
        """A line that stays (e.g. a rollout's result), printed above the bar."""
        if self.quiet:
            return
        tqdm.write(text, file=self.stream)
        self.stream.flush()

    def close(self, done: int | None = None) -> None:
        """End the bar, at ``done`` rollouts finished if given (it stays on the screen)."""
        if self._bar is not None:
            if done is not None:
                self._bar.n = done
            self._bar.close()
            self._bar = None


def _hms(seconds: float) -> str:
    s = int(round(max(0.0, seconds)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def eta_seconds(mean: float | None, total: int, r: int, elapsed: float) -> float | None:
    """Seconds left: the rollout running for ``elapsed`` s and ``total - r - 1`` more, each of ``mean`` wall
    seconds (``None``: none has finished yet)."""
    if mean is None:
        return None
    return max(0.0, mean - elapsed) + mean * (total - r - 1)
