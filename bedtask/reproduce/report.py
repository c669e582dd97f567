"""The reproduction report: what ``bedtask reproduce`` left in its output folder, beside the paper's numbers.

:func:`write_report` reads ``OUT/plan.json``, every run folder it names (:mod:`.runs`) and the ``bedtask
evaluate`` folder, and writes one Markdown page (normally ``docs/reference/reproduction.md``) with PNG plots beside it
(:mod:`.plots`).  Each figure: the paper's number, ours, the number of rollouts or frames, a 95 % bootstrap
interval and a verdict (:mod:`.stats`); where ours differs beyond the paper's spread, the measured cause from
:data:`.paper.CAUSES`, or "cause unknown" (:mod:`.differences`).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ConfigError
from ..fileio import OutputError, why, write_atomic
from .coverage_sections import section_main, section_method, section_transfer
from .differences import section_differences
from .document import NOT_RUN, Report
from .figures import headline_table, write_figures
from .learning_section import section_learning
from .phases import record_phases, tick_phases
from .runs import load_run
from .timing_section import section_timing

__all__ = ["NOT_RUN", "load_run", "record_phases", "tick_phases", "write_report"]


def write_report(out: Path, doc: Path, images: Path) -> str:
    """Read ``OUT/plan.json`` and the runs it names, write the report to ``doc`` and its PNGs into
    ``images`` (linked relative to ``doc``); return the Markdown.  The report and each plot are replaced
    whole or left as they were: a write that fails (a full disk) is an :class:`OutputError`, one line."""
    out, doc, images = Path(out), Path(doc), Path(images)
    try:
        plan = json.loads((out / "plan.json").read_text(encoding="utf-8"))
        if not isinstance(plan, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{out / 'plan.json'} cannot be read as a reproduction's plan: "
                          f"{exc.strerror if isinstance(exc, OSError) else exc}") from None
    runs = {key: load_run(out, key, spec if isinstance(spec, dict) else {})
            for key, spec in (plan.get("runs") or {}).items()}
    try:
        return _write_report(out, doc, images, plan, runs)
    except OSError as exc:
        raise OutputError(f"cannot write the report {doc} or its plots in {images}: {why(exc)}") from None


def figures_path(doc: Path) -> Path:
    """Where the report at ``doc`` keeps its figures: ``figures/<its name>.json`` beside it (for
    ``docs/reference/reproduction.md``, the ``docs/reference/figures/reproduction.json`` that pages include)."""
    return doc.parent / "figures" / f"{doc.stem}.json"


def _write_report(out: Path, doc: Path, images: Path, plan: dict, runs: dict) -> str:
    doc.parent.mkdir(parents=True, exist_ok=True)
    images.mkdir(parents=True, exist_ok=True)
    rep = Report(out, doc, images, plan, runs)
    section_method(rep)
    section_main(rep)
    section_transfer(rep)
    section_learning(rep)
    section_timing(rep)
    section_differences(rep)
    head = ["# Reproducing the paper in simulation", "",
            "Seita et al., *Deep Transfer Learning of Pick Points on Fabric for Robot Bed-Making*, rerun on the "
            "simulated HSR and Fetch by `bedtask reproduce`. Each figure shows the paper's number beside ours, "
            "with the number of rollouts or frames, a 95 % bootstrap interval and a verdict.", ""]
    if rep.judged or rep.diffs:
        tests = sum(1 for d in rep.diffs if d.topic.startswith(("mann_whitney", "transfer_mw")))
        other = len(rep.diffs) - tests - (rep.judged - rep.within)
        agree = f"{rep.within} of {rep.judged}"
        rep.figure("agree", agree, differ=rep.judged - rep.within, tests=tests)
        head += [f"**{agree} figures compared agree with the paper**; {rep.judged - rep.within} "
                 f"differ" + (f", {other} other(s) in direction" if other else "")
                 + (f", and {tests} significance test(s) reach another conclusion" if tests else "")
                 + " (see [the last section](#where-ours-differs-from-the-paper)).", ""]
    headline = headline_table(rep.figures)
    if headline:
        head += [*headline, "", "The sections below give every figure, how it was measured and where ours differs.",
                 ""]
    text = "\n".join(head + rep.lines).rstrip() + "\n"
    write_figures(figures_path(doc), rep.figures,
                  {"made_by": f"the report of `{plan.get('command') or 'bedtask reproduce'}`",
                   "size": plan.get("size"), "seed": plan.get("seed")})
    write_atomic(doc, text)
    return text
