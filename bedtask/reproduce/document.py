"""The report being written: its lines, the figures judged against the paper and those that differ."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from .runs import Run
from .stats import Verdict

NOT_RUN = "not run in this reproduction"
#: the repository's root (for links to its documents and code)
ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Difference:
    """A figure of ours beyond the paper's spread (or a test with another conclusion), for the last section."""
    topic: str
    label: str
    paper: str
    ours: str
    verdict: str
    difference: float | None = None  # ours - paper, in the figure's own units (for a cause's bound)


@dataclass
class Report:
    """The report being written: the plan and runs it reads, its lines, what was judged and what differs."""
    out: Path
    doc: Path
    images: Path
    plan: dict
    runs: dict[str, Run]
    lines: list[str] = field(default_factory=list)
    diffs: list[Difference] = field(default_factory=list)
    judged: int = 0
    within: int = 0
    figures: dict[str, dict] = field(default_factory=dict)

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    def run(self, key: str) -> Run | None:
        r = self.runs.get(key)
        return r if r is not None and r.problem is None else None

    def missing(self, key: str) -> str:
        r = self.runs.get(key)
        return NOT_RUN if r is None else f"planned, but {r.problem}"

    def figure(self, name: str, text: str, **fields) -> None:
        """Keep figure ``name`` (its text as the report writes it, and its other fields) for the figures file
        that pages include (:mod:`.figures`)."""
        self.figures[name] = {"text": text, **fields}

    def judge(self, v: Verdict, topic: str, label: str, theirs: str, ours: str) -> str:
        if v.difference is not None:
            self.judged += 1
            if v.differs:
                self.diffs.append(Difference(topic, label, theirs, ours, v.text, v.difference))
            else:
                self.within += 1
        return v.text

    def link(self, target: Path | str, text: str | None = None) -> str:
        """A link relative to the report to ``target`` (a path in the repository); its name in backticks
        where there is no such file (an installed bedtask), or the text itself where it is no path."""
        if "/" not in str(target) and "." not in str(target):
            return str(target)
        path = Path(target)
        if not path.is_absolute():
            path = ROOT / path
        if not path.exists():
            return f"`{target}`" if "/" in str(target) else str(target)
        target = path
        rel = os.path.relpath(target, self.doc.parent.resolve())
        return f"[{text or target.name}]({Path(rel).as_posix()})"

    def image(self, name: str, alt: str) -> str:
        rel = os.path.relpath((self.images / name).resolve(), self.doc.parent.resolve())
        return f"![{alt}]({Path(rel).as_posix()})"

