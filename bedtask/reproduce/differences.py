"""The report's last section: where ours differs from the paper, grouped by topic, with the causes measured
(:data:`.paper.CAUSES`) or "cause unknown"."""

from __future__ import annotations

from . import paper
from .document import Difference, Report
from .formatting import method_name


def _topic_title(topic: str) -> str:
    family, _, sub = topic.partition(":")
    if family == "coverage":
        return f"End coverage, {method_name(sub)}"
    if family == "grasps":
        return f"Grasps per rollout, {method_name(sub)}"
    if family == "mann_whitney":
        a, _, b = sub.partition("-")
        return f"Mann-Whitney test, {a} vs {method_name(b)}"
    if family == "transfer":
        return f"Depth network on the {paper.BLANKET_NAME.get(sub, sub)} blanket"
    if family == "rgb":
        return f"RGB network on the {paper.BLANKET_NAME.get(sub, sub)} blanket"
    if family == "timing":
        return f"Robot time, {paper.PHASES.get(sub, sub)}"
    return {"transfer_mw": "Mann-Whitney tests between blankets", "pixel_error": "Grasp network pixel error",
            "harris_no_corner": "Harris corners: images without a corner", "harris_error": "Harris corners: error",
            "frozen_full": "Frozen extractor against training everything",
            "forward": "Grasp network pass"}.get(topic, topic)


def section_differences(rep: Report) -> None:
    """Where ours differs from the paper, grouped by topic, each with its causes or "cause unknown"."""
    rep.add("## Where ours differs from the paper", "")
    if not rep.diffs:
        rep.add("Every figure compared agrees with the paper." if rep.judged else "Nothing was compared.", "")
        return
    rep.add("The figures beyond the paper's standard deviation (or, where the paper gives none, with its value "
            "outside our 95 % interval), and the tests whose conclusion at p < 0.05 differs. A cause is named only "
            "where one was measured or is built into the simulation; known differences of set-up that nobody "
            "measured as a cause are listed apart.", "")
    groups: dict[str, list[Difference]] = {}
    for d in rep.diffs:
        groups.setdefault(d.topic, []).append(d)
    for topic, ds in groups.items():
        rep.add(f"### {_topic_title(topic)}", "")
        for d in ds:
            rep.add(f"- {d.label}: paper {d.paper}, ours {d.ours}; {d.verdict}.")
        rep.add("")
        causes = paper.causes_for(topic)
        real = [c for c in causes if c.is_cause]
        ctx = [c for c in causes if not c.is_cause]
        if real:
            for c in real:
                extra = ""
                if c.bound is not None and any(d.difference is not None and abs(d.difference) > c.bound
                                               for d in ds):
                    extra = f"; this accounts for at most {_bound(c.bound, topic)}, the rest: cause unknown"
                rep.add(f"Cause ({c.kind}): {c.text} ({rep.link(c.source)}){extra}.", "")
        else:
            rep.add("**Cause unknown.**", "")
        if ctx:
            rep.add("Known differences, not measured as causes:", "")
            rep.add(*(f"- {c.text} ({rep.link(c.source)})." for c in ctx), "")


def _bound(b: float, topic: str) -> str:
    if topic.split(":")[0] in ("coverage", "transfer", "rgb"):
        return f"{100 * b:.0f} pp"
    return f"{b:g}"

