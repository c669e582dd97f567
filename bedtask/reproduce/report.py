"""The reproduction report: what ``bedtask reproduce`` left in its output folder, beside the paper's numbers.

:func:`write_report` reads ``OUT/plan.json``, every run folder it names (``results.jsonl``, and where
present ``timing.jsonl`` and ``ticks.jsonl``) and the ``bedtask evaluate`` folder, and writes one Markdown
page (normally ``docs/reproduction.md``) with PNG plots beside it.  Each figure: the paper's number, ours,
the number of rollouts or frames, a 95 % bootstrap interval and a verdict (:mod:`.stats`); where ours
differs beyond the paper's spread, the measured cause from :data:`.paper.CAUSES`, or "cause unknown".

Runs made before wall times moved to ``timing.jsonl`` (``wall_time`` inside ``results.jsonl``, no
``wall`` in ``ticks.jsonl``) are read too.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..fileio import OutputError, why, write_atomic
from . import paper
from .stats import (
    CI_METHOD,
    N_RESAMPLES,
    Estimate,
    Verdict,
    counts_estimate,
    estimate,
    mann_whitney,
    paired_test,
    significant,
    verdict,
)

NOT_RUN = "not run in this reproduction"
CHECKS = ("net", "image")
CHECK_NAME = {"net": "success network", "image": "top-down image"}
ROBOT_NAME = {"hsr": "HSR", "fetch": "Fetch"}
#: the repository's root (for links to its documents and code)
ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- reading


def _read_jsonl(path: Path) -> tuple[list[dict], int]:
    """The JSON objects of a JSON-lines file, and how many lines were not one (a torn last line...)."""
    rows, bad = [], 0
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return [], 0
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            v = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if isinstance(v, dict):
            rows.append(v)
        else:
            bad += 1
    return rows, bad


@dataclass
class Run:
    """One experiment's run folder: its plan entry and what it left."""

    key: str
    spec: dict
    dir: Path
    records: list[dict] = field(default_factory=list)
    timing: list[dict] = field(default_factory=list)
    ticks: list[dict] = field(default_factory=list)
    bad_lines: int = 0
    problem: str | None = None

    @property
    def robot(self) -> str | None:
        return self.spec.get("robot") or (self.records[0].get("robot") if self.records else None)

    @property
    def strategy(self) -> str | None:
        return self.spec.get("strategy") or (self.records[0].get("strategy") if self.records else None)

    def values(self, key: str) -> list:
        return [r.get(key) for r in self.records]

    def by_seed(self, key: str) -> dict[int, Any]:
        return {int(r["seed"]): r.get(key) for r in self.records if isinstance(r.get("seed"), int)}

    def seeds(self) -> str:
        s = sorted(int(r["seed"]) for r in self.records if isinstance(r.get("seed"), int))
        if not s:
            return "—"
        return f"{s[0]}–{s[-1]}" if s == list(range(s[0], s[-1] + 1)) and len(s) > 1 else ", ".join(map(str, s))

    def timing_rows(self) -> list[dict]:
        """Per rollout ``{"rollout", "wall_time", "attempts": [{"wall_time", "strategy_ms", "check_ms"}]}``:
        from ``timing.jsonl``, else from the records themselves (runs made before the split)."""
        if self.timing:
            return self.timing
        out = []
        for r in self.records:
            atts = []
            for a in r.get("attempts") or []:
                si = a.get("strategy_info") if isinstance(a.get("strategy_info"), dict) else {}
                ck = a.get("check") if isinstance(a.get("check"), dict) else {}
                ci = ck.get("info") if isinstance(ck.get("info"), dict) else {}
                atts.append({"wall_time": a.get("wall_time"), "strategy_ms": si.get("ms"), "check_ms": ci.get("ms")})
            out.append({"rollout": r.get("rollout"), "wall_time": r.get("wall_time"), "attempts": atts})
        return out


def load_run(out: Path, key: str, spec: dict) -> Run:
    """The run folder of plan entry ``key``: its rows checked as ``run --resume`` checks them
    (:func:`bedtask.run.read_run`, against its run.json, or the plan's rollouts and seed for a folder without
    one); a bad row is a ConfigError (``file:line: why``), a torn last line is skipped and counted."""
    from ..run import read_run

    d = out / str(spec.get("dir") or key)
    run = Run(key, spec, d)
    res = d / "results.jsonl"
    if not res.is_file():
        run.problem = f"no results in `{_show(d, out)}`"
        return run
    torn: list[str] = []
    ints = {k: spec.get(k) if isinstance(spec.get(k), int) and not isinstance(spec.get(k), bool) else None
            for k in ("rollouts", "seed")}
    run.records, bad = read_run(d, warn=torn.append, **ints), len(torn)
    run.timing, bad_t = _read_jsonl(d / "timing.jsonl")
    run.ticks, bad_k = _read_jsonl(d / "ticks.jsonl")
    run.bad_lines = bad + bad_t + bad_k
    if not run.records:
        run.problem = f"no rollouts in `{_show(res, out)}`"
    return run


def _show(p: Path, base: Path) -> str:
    try:
        return str(p.relative_to(base))
    except ValueError:
        return str(p)


# ----------------------------------------------------------------------------- timing


def record_phases(records: list[dict]) -> dict[str, list[float]]:
    """Robot seconds per phase from the attempt records: ``grasp`` — each attempt that started a grasp
    (in the simulation perceiving, choosing and checking take no robot time); ``move`` — per rollout, from
    the end of the first side's last attempt to the start of the second side's first one."""
    out: dict[str, list[float]] = {"move": [], "grasp": []}
    for r in records:
        atts = [a for a in r.get("attempts") or [] if isinstance(a, dict)]
        for a in atts:
            if a.get("grasp_started") and a.get("status") != "cancelled" and _num(a.get("robot_time")):
                out["grasp"].append(float(a["robot_time"]))
        sides: list[str] = []
        for a in atts:
            if a.get("side") not in sides:
                sides.append(a.get("side"))
        if len(sides) >= 2:
            last = [a for a in atts if a.get("side") == sides[0]][-1]
            first = next(a for a in atts if a.get("side") == sides[1])
            if _num(last.get("robot_time_end")) and _num(first.get("robot_time_start")):
                out["move"].append(float(first["robot_time_start"]) - float(last["robot_time_end"]))
    return out


def tick_phases(lines: list[dict]) -> dict[str, dict[str, list[float]]]:
    """Seconds per phase from a ``ticks.jsonl``: ``{"robot": {"move": [...], "grasp": [...]}, "wall": ...}``.

    A phase is a ``MoveToSide`` (after the rollout's first, which goes to the side the robot starts at) or a
    ``GraspPull`` node from the tick before it turned RUNNING to the tick it ended.  The log holds only ticks
    in which something changed; when the node began in the tick where another node ended, it began after
    that node, so its start is that tick's end.  The end is the end of the tick it ended in, so a phase
    carries whatever else ran in that tick (a check, the next observation: tens of milliseconds of wall time).
    ``wall`` is empty for logs without ``wall`` times (runs made before they were logged)."""
    out = {"robot": {"move": [], "grasp": []}, "wall": {"move": [], "grasp": []}}
    kinds: dict[int, str] = {}
    open_: dict[int, tuple] = {}
    prev: tuple = (None, None)
    moves_seen = 0
    for line in lines:
        if line.get("event") == "rollout":
            kinds = {}
            for n in line.get("nodes") or []:
                if isinstance(n, dict) and n.get("type") in ("MoveToSide", "GraspPull"):
                    kinds[n.get("i")] = "move" if n["type"] == "MoveToSide" else "grasp"
            open_, prev, moves_seen = {}, (0.0, 0.0), 0
            continue
        if line.get("event") is not None or not isinstance(line.get("changes"), list):
            continue
        now = (line.get("robot_time"), line.get("wall"))
        ended_before = False
        for c in line["changes"]:
            if not (isinstance(c, list) and len(c) >= 3):
                continue
            i, old, new = c[0], c[1], c[2]
            kind = kinds.get(i)
            if kind is not None and new == "RUNNING" and old != "RUNNING":
                open_[i] = (kind, now if ended_before else prev)
            elif kind is not None and i in open_ and new in ("SUCCESS", "FAILURE", "INVALID"):
                k, start = open_.pop(i)
                if k == "move":
                    moves_seen += 1
                if new != "INVALID" and not (k == "move" and moves_seen == 1):
                    for j, what in ((0, "robot"), (1, "wall")):
                        if _num(now[j]) and _num(start[j]):
                            out[what][k].append(float(now[j]) - float(start[j]))
            if new in ("SUCCESS", "FAILURE"):
                ended_before = True
        prev = now
    return out


def _num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# ----------------------------------------------------------------------------- formatting


def _pct(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{100 * x:.{digits}f} %"


def _ms(e: Estimate, scale: float = 100.0, unit: str = " %", digits: int = 1) -> str:
    if e.mean is None:
        return "—"
    s = f"{scale * e.mean:.{digits}f}"
    if e.std is not None:
        s += f" ± {scale * e.std:.{digits}f}"
    return s + unit


def _ci(e: Estimate, scale: float = 100.0, digits: int = 1) -> str:
    if not e.has_ci:
        return "—"
    return f"[{scale * e.low:.{digits}f}, {scale * e.high:.{digits}f}]"


def _n(e: Estimate) -> str:
    return str(e.n) + (f" ({e.missing} unmeasured)" if e.missing else "")


def _paper(pv: paper.PaperValue | None, scale: float = 100.0, unit: str = " %", digits: int = 0) -> str:
    if pv is None:
        return "—"
    s = f"{scale * pv.mean:.{digits}f}"
    if pv.std is not None:
        s += f" ± {scale * pv.std:.{digits}f}"
    s += unit
    return s + (f" (n {pv.n})" if pv.n else "")


def _p(p: float | None) -> str:
    if p is None:
        return "—"
    return f"{p:.2g}" if p >= 0.001 else f"{p:.1e}"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"] + \
        ["| " + " | ".join(r) + " |" for r in rows]


def _method(strategy: str) -> str:
    return {"oracle": "oracle (paper: human)", "analytic": "analytic", "learned": "learned"}.get(strategy, strategy)


@dataclass
class _Difference:
    topic: str
    label: str
    paper: str
    ours: str
    verdict: str
    difference: float | None = None  # ours - paper, in the figure's own units (for a cause's bound)


@dataclass
class _Report:
    out: Path
    doc: Path
    images: Path
    plan: dict
    runs: dict[str, Run]
    lines: list[str] = field(default_factory=list)
    diffs: list[_Difference] = field(default_factory=list)
    judged: int = 0
    within: int = 0

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    def run(self, key: str) -> Run | None:
        r = self.runs.get(key)
        return r if r is not None and r.problem is None else None

    def missing(self, key: str) -> str:
        r = self.runs.get(key)
        return NOT_RUN if r is None else f"planned, but {r.problem}"

    def judge(self, v: Verdict, topic: str, label: str, theirs: str, ours: str) -> str:
        if v.difference is not None:
            self.judged += 1
            if v.differs:
                self.diffs.append(_Difference(topic, label, theirs, ours, v.text, v.difference))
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


# ----------------------------------------------------------------------------- sections


def _section_method(rep: _Report) -> None:
    plan = rep.plan
    rep.add("## How it was made", "",
            f"Command: `{plan.get('command') or 'bedtask reproduce'}`; size `{plan.get('size', '?')}`, "
            f"seed {plan.get('seed', '?')}.", "")
    rows = []
    for key, spec in sorted(plan.get("runs", {}).items()):
        run = rep.runs[key]
        done = len(run.records)
        rows.append([f"`{key}`", str(spec.get("robot", "—")), str(spec.get("strategy", "—")),
                     str(spec.get("check", "—")), paper.BLANKET_NAME.get(spec.get("blanket"), str(spec.get("blanket"))),
                     f"{done}/{spec.get('rollouts', '?')}", run.seeds(),
                     (f"`{spec.get('model')}`" if spec.get("model") else "shipped" if spec.get("strategy") == "learned"
                      else "—")])
    if rows:
        rep.add(*_table(["experiment", "robot", "strategy", "check", "blanket", "rollouts done", "seeds",
                         "grasp network"], rows), "")
    else:
        rep.add("No rollouts were planned.", "")
    learn = plan.get("learning") or {}
    if any(learn.get(k) for k in ("data", "evaluate", "rgb_model", "rgb_train")):
        bits = []
        if learn.get("data"):
            bits.append(f"dataset `{learn['data']}`" + (f" ({learn['frames']} frames)" if learn.get("frames") else ""))
        if learn.get("evaluate"):
            bits.append(f"evaluation in `{learn['evaluate']}`")
        if learn.get("rgb_model"):
            bits.append(f"RGB grasp network `{learn['rgb_model']}`"
                        + (f" (trained in `{learn['rgb_train']}`)" if learn.get("rgb_train") else ""))
        rep.add("Learning: " + "; ".join(bits) + ".", "")
    wall = plan.get("wall_s") or {}
    if wall:
        rep.add(*_table(["stage", "wall time"], [[str(k), _duration(v)] for k, v in wall.items()]
                        + [["total", _duration(sum(v for v in wall.values() if _num(v)))]]), "")
    bad = sum(r.bad_lines for r in rep.runs.values())
    rep.add("- **The oracle stands in for the paper's human supervisor**: it picks the simulator's true nearest "
            f"free corner ({rep.link('docs/strategies.md')}); the paper's human clicked on the depth image.",
            "- `net` runs decide whether a side is covered with the success network, as the paper did for every "
            "method; `image` runs with the top-down image check (a side passes at 90 %).",
            "- The same seed tosses the same blanket for every strategy and both robots, so runs on the same "
            "seeds are compared pair by pair as well.",
            "- Coverage is the paper's top-down image metric; it agrees with the simulator's cloth mesh to within "
            f"2 percentage points ({rep.link('docs/simulation.md')}).",
            "- What the rollouts did (`results.jsonl`) is the same on any machine and with any number of workers, "
            "except that learned runs vary slightly with the CPU (about ±1–2 pp). Robot time is simulated; wall "
            "times (`timing.jsonl`, the tick log) are this machine's.",
            f"- Intervals: 95 % {CI_METHOD} bootstrap of the mean over rollouts or frames ({N_RESAMPLES} "
            "resamples, seeded). A verdict is *within the paper's error* when our mean is within one of the "
            "paper's standard deviations of its mean; where the paper gives no spread, we say whether its value "
            "lies in our interval.")
    if bad:
        rep.add(f"- {bad} line(s) of the run files were not JSON (a torn last line?) and were skipped.")
    rep.add("", "To rerun it: the command above. To scale it: `--rollouts N` (rollouts per experiment), "
            "`--quick` (a small, fast version), `--workers N` (rollouts in parallel on this machine), "
            "`--ray-address ADDRESS` (spread over a Ray cluster).", "")


def _duration(s) -> str:
    if not _num(s):
        return "—"
    s = float(s)
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"


def _section_main(rep: _Report) -> dict:
    rep.add("## Main result: coverage on the white blanket (paper Sec. 5.3, Fig. 9)", "")
    keys = [f"main/{r}/{m}/{c}" for c in CHECKS for r in paper.ROBOTS for m in paper.METHODS]
    if not any(k in rep.runs for k in keys):
        rep.add(f"The main result was {NOT_RUN}.", "")
        return {}
    rep.add("End coverage of the bed top after both sides (at most 4 attempts per side). The paper's *human "
            "supervisor* row is compared with our `oracle`.", "")
    rows, grows, plotted, absent = [], [], {}, []
    for c in CHECKS:
        if not any(f"main/{r}/{m}/{c}" in rep.runs for r in paper.ROBOTS for m in paper.METHODS):
            absent.append(f"The `{c}` variant ({CHECK_NAME[c]} check) was {NOT_RUN}.")
            continue
        for r in paper.ROBOTS:
            if not any(f"main/{r}/{m}/{c}" in rep.runs for m in paper.METHODS):
                rows.append([ROBOT_NAME[r], "all three", c, NOT_RUN, "", "", "", ""])
                continue
            for m in paper.METHODS:
                key = f"main/{r}/{m}/{c}"
                run = rep.run(key)
                pv, gv = paper.COVERAGE[(r, m)], paper.GRASPS[(r, m)]
                label = f"{ROBOT_NAME[r]} {_method(m)}, {c} check"
                if run is None:
                    rows.append([ROBOT_NAME[r], _method(m), c, rep.missing(key), "", "", _paper(pv), ""])
                    continue
                start, end = estimate(run.values("coverage_start")), estimate(run.values("coverage_end"))
                plotted[(r, m, c)] = (start, end)
                v = verdict(end, pv.mean, pv.std, scale=100, unit=" pp")
                text = rep.judge(v, f"coverage:{m}", f"{label}: end coverage", _paper(pv), _ms(end))
                rows.append([ROBOT_NAME[r], _method(m), c, _n(end), _ms(start), f"**{_ms(end)}** {_ci(end)}",
                             _paper(pv), text])
                g = estimate(run.values("grasps"))
                gvd = verdict(g, gv.mean, gv.std, digits=1)
                gtext = rep.judge(gvd, f"grasps:{m}", f"{label}: grasps per rollout", _paper(gv, 1, "", 1),
                                  _ms(g, 1, "", 1))
                grows.append([ROBOT_NAME[r], _method(m), c, str(g.n), f"{_ms(g, 1, '', 1)} {_ci(g, 1, 1)}",
                              _paper(gv, 1, "", 1), gtext])
    start_note = f"The start coverage has no paper figure: {paper.COVERAGE_START_NOTE}."
    rep.add(*_table(["robot", "method", "check", "rollouts", "start", "end (95 % CI)", "paper, end", "verdict"],
                    rows), "", " ".join(absent + [start_note]), "")
    if plotted:
        _plot_main(rep.images / "main_coverage.png", plotted)
        rep.add(rep.image("main_coverage.png", "End coverage per method with 95 % bootstrap intervals, and the "
                          "paper's mean ± std"), "")
    if grows:
        rep.add("Grasps per rollout (Sec. 5.3.6; the paper gives means only):", "",
                *_table(["robot", "method", "check", "rollouts", "grasps (95 % CI)", "paper", "verdict"], grows), "")
    _significance(rep)
    return plotted


def _significance(rep: _Report) -> None:
    rows = []
    for c in CHECKS:
        for r in paper.ROBOTS:
            for a, b in (("analytic", "learned"), ("learned", "oracle")):
                ra, rb = rep.run(f"main/{r}/{a}/{c}"), rep.run(f"main/{r}/{b}/{c}")
                if ra is None or rb is None:
                    continue
                pv = paper.MANN_WHITNEY.get((r, a, b))
                mw = mann_whitney(ra.values("coverage_end"), rb.values("coverage_end"))
                same = "—"
                if pv is not None and mw.p is not None:
                    agree = significant(pv.mean) == significant(mw.p)
                    same = "yes" if agree else "**no**"
                    if not agree:
                        rep.diffs.append(_Difference(
                            f"mann_whitney:{a}-{b}", f"{ROBOT_NAME[r]} {a} vs {_method(b)}, {c} check: Mann-Whitney p",
                            _p(pv.mean), _p(mw.p), "the paper's conclusion at p < 0.05 does not hold here"
                            if significant(pv.mean) else "significant here, not in the paper"))
                # paired: learned minus the other, on the same seeds
                hi, lo = (rb, ra) if a == "analytic" else (ra, rb)
                pr = paired_test(hi.by_seed("coverage_end"), lo.by_seed("coverage_end"))
                diff = "—" if pr.mean is None else (f"{pr.mean:+.1f}" + (f" ± {pr.se:.1f}" if pr.se is not None
                                                                       else "")).replace("-", "−")
                rows.append([ROBOT_NAME[r], c, f"learned − {_method(lo.strategy or '')}",
                             _p(pv.mean) if pv else "—", f"{_p(mw.p)} ({mw.n_a}, {mw.n_b})", same,
                             f"{diff} pp", f"{pr.wins}/{pr.n}", _p(pr.p)])
    if not rows:
        return
    rep.add("Significance (end coverage). The paper used the two-sided Mann-Whitney U test (HSR only); beside it, "
            "the paired test on the same seeds: mean ± standard error of the per-seed difference, the seeds on "
            "which learned was higher, and the two-sided Wilcoxon signed-rank p.", "",
            *_table(["robot", "check", "comparison", "paper p", "ours p (n, n)", "same conclusion at 0.05",
                   "paired difference", "learned higher on", "Wilcoxon p"], rows), "")


def _section_transfer(rep: _Report) -> dict:
    rep.add("## Other blankets (paper Sec. 5.3.7–5.3.8, Fig. 11)", "")
    tkeys = [f"transfer/hsr/{b}" for b in ("yb", "teal")]
    rkeys = [f"rgb/hsr/{b}" for b in paper.BLANKETS]
    if not any(k in rep.runs for k in tkeys + rkeys):
        rep.add(f"The blanket experiments were {NOT_RUN}.", "")
        return {}
    check = next((rep.runs[k].spec.get("check") for k in tkeys if k in rep.runs), None) or "net"
    depth_keys = {"white": f"main/hsr/learned/{check}", "yb": tkeys[0], "teal": tkeys[1]}
    plotted: dict = {}
    rep.add(f"The shipped depth grasp network (trained on the white blanket) on the HSR, `{check}` check; the "
            f"white row is the main result's `{depth_keys['white']}`.", "")
    rows, depth_runs = [], {}
    for b in paper.BLANKETS:
        pv = paper.TRANSFER[b]
        run = rep.run(depth_keys[b]) if depth_keys[b] in rep.runs else None
        if run is None:
            rows.append([paper.BLANKET_NAME[b], rep.missing(depth_keys[b]), "", _paper(pv), ""])
            continue
        depth_runs[b] = run
        e = estimate(run.values("coverage_end"))
        plotted[("depth", b)] = e
        v = verdict(e, pv.mean, pv.std, scale=100, unit=" pp")
        rows.append([paper.BLANKET_NAME[b], _n(e), f"**{_ms(e)}** {_ci(e)}", _paper(pv),
                     rep.judge(v, f"transfer:{b}", f"depth network on the {paper.BLANKET_NAME[b]} blanket",
                               _paper(pv), _ms(e))])
    rep.add(*_table(["blanket", "rollouts", "end coverage (95 % CI)", "paper", "verdict"], rows), "")
    mrows = []
    for (a, b), pv in paper.TRANSFER_MANN_WHITNEY.items():
        if a in depth_runs and b in depth_runs:
            mw = mann_whitney(depth_runs[a].values("coverage_end"), depth_runs[b].values("coverage_end"))
            agree = significant(pv.mean) == significant(mw.p) if mw.p is not None else None
            if agree is False:
                rep.diffs.append(_Difference(
                    "transfer_mw", f"{paper.BLANKET_NAME[a]} vs {paper.BLANKET_NAME[b]}: Mann-Whitney p",
                    _p(pv.mean), _p(mw.p), "significant here, not in the paper"))
            mrows.append([f"{paper.BLANKET_NAME[a]} vs {paper.BLANKET_NAME[b]}", _p(pv.mean),
                          f"{_p(mw.p)} ({mw.n_a}, {mw.n_b})", "—" if agree is None else "yes" if agree else "**no**"])
    if mrows:
        rep.add("Mann-Whitney U between blankets (the paper found no significant difference):", "",
                *_table(["blankets", "paper p", "ours p (n, n)", "same conclusion at 0.05"], mrows), "")
    if not any(k in rep.runs for k in rkeys):
        rep.add(f"The RGB-trained grasp network (the paper's 86 ± 8 % on Y&B and teal) was {NOT_RUN}.", "")
    else:
        rep.add("The RGB-trained grasp network on the HSR (the paper reports it on Y&B and teal only). "
                + _rgb_training(rep), "")
        _rgb_table(rep, depth_runs, plotted)
    if plotted:
        _plot_transfer(rep.images / "blankets.png", plotted)
        rep.add(rep.image("blankets.png", "End coverage per blanket, depth and RGB networks, with the paper's "
                          "mean ± std"), "")
    return plotted


#: settings that do not make two grasp networks trained differently (the input is the point of the comparison)
_SAME_RECIPE_IGNORES = ("threads", "input")


def _checkpoint(path: Path) -> dict | None:
    """A grasp checkpoint's record (no weights needed), or None where it cannot be read."""
    try:
        import torch

        rec = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - a missing torch or an unreadable file: the report says less, not fails
        return None
    return rec if isinstance(rec, dict) else None


def _rgb_training(rep: _Report) -> str:
    """One sentence: how the RGB network was trained, next to the depth network it is compared with."""
    learn = rep.plan.get("learning") or {}
    rel = learn.get("rgb_model")
    if not rel:
        return ""
    rgb_path = next((p for p in (Path(rel), rep.out / rel, rep.out / "rgb-train" / "grasp.pt") if p.is_file()),
                    Path(rel))
    depth_path = (rep.out / "depth-train" / "grasp.pt" if learn.get("evaluated") == "trained"
                  else ROOT / "bedtask" / "models" / "grasp.pt")
    rgb, depth = _checkpoint(rgb_path), _checkpoint(depth_path)
    if rgb is None or depth is None:
        return f"Its training could not be compared with the depth network's (`{_show(rgb_path, rep.out)}`)."

    def rollouts(rec: dict) -> int:
        split = rec.get("split") or {}
        return len(split.get("train") or []) + len(split.get("test") or [])

    a, b = dict(rgb.get("config") or {}), dict(depth.get("config") or {})
    differ = sorted(k for k in set(a) | set(b) if k not in _SAME_RECIPE_IGNORES and a.get(k) != b.get(k))
    recipe = ("with the same training settings as the depth network" if not differ
              else "with training settings that differ from the depth network's in " + ", ".join(differ))
    return (f"It was trained {recipe}, on a dataset of {rollouts(rgb)} rollouts (the depth network: "
            f"{rollouts(depth)}).")


def _rgb_table(rep: _Report, depth_runs: dict, plotted: dict) -> None:
    rows = []
    for b in paper.BLANKETS:
        pv = paper.RGB.get(b)
        key = f"rgb/hsr/{b}"
        run = rep.run(key)
        if run is None:
            rows.append([paper.BLANKET_NAME[b], rep.missing(key), "", _paper(pv), "", ""])
            continue
        e = estimate(run.values("coverage_end"))
        plotted[("rgb", b)] = e
        text = "no paper figure"
        if pv is not None:
            text = rep.judge(verdict(e, pv.mean, pv.std, scale=100, unit=" pp"), f"rgb:{b}",
                             f"RGB network on the {paper.BLANKET_NAME[b]} blanket", _paper(pv), _ms(e))
        vs = "—"
        if b in depth_runs:
            mw = mann_whitney(depth_runs[b].values("coverage_end"), run.values("coverage_end"))
            vs = _p(mw.p)
        rows.append([paper.BLANKET_NAME[b], _n(e), f"**{_ms(e)}** {_ci(e)}", _paper(pv), text, vs])
    rep.add(*_table(["blanket", "rollouts", "end coverage (95 % CI)", "paper", "verdict",
                     "depth vs RGB, Mann-Whitney p"], rows), "")


def _read_per_image(path: Path) -> list[dict] | None:
    if not path.is_file():
        return None
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    except (OSError, csv.Error, UnicodeDecodeError):
        return None


def _float(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _section_learning(rep: _Report) -> None:
    rep.add("## The networks (paper Sec. 3.2, 5.1, 5.2; Fig. 6, 7)", "")
    rel = (rep.plan.get("learning") or {}).get("evaluate")
    ev_dir = rep.out / rel if rel else None
    ev_file = ev_dir / "evaluation.json" if ev_dir else None
    if ev_file is None or not ev_file.is_file():
        rep.add(f"The network evaluation was {NOT_RUN}"
                + (f" (no `{_show(ev_file, rep.out)}`)" if ev_file is not None else "") + ".", "")
        return
    try:
        ev = json.loads(ev_file.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        rep.add(f"The network evaluation could not be read ({_show(ev_file, rep.out)}: {exc}).", "")
        return
    per = _read_per_image(ev_dir / "per_image.csv")
    if (rep.plan.get("learning") or {}).get("evaluated") == "trained":
        rep.add("The dataset of this reproduction is smaller than the shipped networks' and holds none of their "
                "held-out rollouts, so the networks evaluated are a depth pair trained on it here, with the RGB "
                "network's settings (`depth-train/`), on their own held-out rollouts.", "")
    what = ev.get("frames", "held-out")
    if ev.get("grasp_input", "depth") != "depth":
        what += f" ({str(ev['grasp_input']).upper()} input)"
    rep.add(f"`bedtask evaluate` on {ev.get('test_frames', '?')} {what} frames of {ev.get('test_rollouts', '?')} "
            f"rollouts" + (f" (`{ev['command']}`)" if ev.get("command") else "") + ". Pixel errors are L2 at "
                         "640 × 480, against the labels (the red mark seen in RGB), as the paper measures.", "")
    rows = []
    g = (ev.get("grasp") or {}).get("all") or {}
    ge = g.get("grasp_error_px") or {}
    if per is not None:
        err = estimate([_float(r.get("error_px")) for r in per])
        ci, n = _ci(err, 1), _n(err)
    else:
        err = Estimate(int(ge.get("n") or 0), 0, ge.get("mean"), ge.get("std"), median=ge.get("median"))
        ci, n = "not available (no per_image.csv)", str(ge.get("n", "—"))
    ours = _px(ge.get("mean"), ge.get("std"), ge.get("median"))
    for pv, label in ((paper.PIXEL_HELD_OUT, "grasp network, held-out error"),
                      (paper.PIXEL_CONVERGED, "grasp network vs the converged validation error")):
        v = verdict(err, pv.mean, pv.std, unit=" px")
        rows.append([label, f"{pv.mean:.0f} px ({pv.where}; {pv.note})", ours, n, ci,
                     rep.judge(v, "pixel_error", label, f"{pv.mean:.0f} px", ours)])
    for robot in paper.ROBOTS:
        gr = ((ev.get("grasp") or {}).get(robot) or {}).get("grasp_error_px")
        if gr and gr.get("n"):
            rr = [_float(r.get("error_px")) for r in per if r.get("robot") == robot] if per is not None else None
            e = estimate(rr) if rr is not None else None
            rows.append([f"… {ROBOT_NAME[robot]} frames", "—", _px(gr.get("mean"), gr.get("std"), gr.get("median")),
                         str(gr.get("n")), _ci(e, 1) if e is not None else "not available", "no paper figure"])
    gt = g.get("grasp_error_vs_truth_px") or {}
    if gt.get("n"):
        rows.append(["… against the simulator's true corner", "—", _px(gt.get("mean"), gt.get("std"),
                                                                          gt.get("median")),
                     str(gt.get("n")), "—", "no paper counterpart"])
    # Harris
    nc = g.get("harris_no_corner")
    if isinstance(nc, str) and "/" in nc:
        k, n_all = (int(x) for x in nc.split("/"))
        e = counts_estimate(k, n_all)
        pv = paper.HARRIS_NO_CORNER
        v = verdict(e, pv.mean, pv.std, scale=100, unit=" pp")
        rows.append(["Harris corners: no corner found", f"10 % ({pv.note}; {pv.where})", f"{_pct(e.mean)} ({nc})",
                     str(n_all), _ci(e), rep.judge(v, "harris_no_corner", "Harris: images without a corner",
                                                   "10 %", _pct(e.mean))])
    he = g.get("harris_error_px") or {}
    if he.get("n"):
        pv = paper.HARRIS_ERROR
        if per is not None:
            e = estimate([_float(r.get("harris_error_px")) for r in per if r.get("harris_status") == "found"])
            ci = _ci(e, 1)
        else:
            e = Estimate(int(he["n"]), 0, he.get("mean"), he.get("std"))
            ci = "not available (no per_image.csv)"
        ours_h = _px(he.get("mean"), he.get("std"), he.get("median"))
        rows.append(["Harris corners: error when found", f"175 px ({pv.where})", ours_h, str(he["n"]), ci,
                     rep.judge(verdict(e, pv.mean, pv.std, unit=" px"), "harris_error", "Harris: error when found",
                               "175 px", ours_h)])
    fz = ev.get("ablation_frozen")
    if isinstance(fz, dict) and _num((fz.get("frozen") or {}).get("error_px_mean")) \
            and _num((fz.get("full") or {}).get("error_px_mean")):
        f_err, u_err = fz["frozen"]["error_px_mean"], fz["full"]["error_px_mean"]
        ratio = u_err / f_err if f_err > 0 else None
        pv = paper.FULL_OVER_FROZEN
        ours_f = f"{ratio:.2f} × ({u_err:.1f} / {f_err:.1f} px)" if ratio is not None else "—"
        v = verdict(ratio, pv.mean, pv.std, digits=2, unit=" ×")
        text = v.text
        if ratio is not None and ratio < 1:  # the paper's direction reversed: training everything did better
            text += "; training everything did better here, worse in the paper"
            rep.diffs.append(_Difference("frozen_full", "training everything over the frozen extractor, pixel error",
                                       "about 2 × (worse)", ours_f, "the opposite direction", v.difference))
        rows.append(["training everything / extractor frozen (error ratio)", f"about 2 × ({pv.where})", ours_f,
                     f"{fz.get('steps', '?')} steps each", "not available (one training run each)", text])
    s = (ev.get("success") or {}).get("all")
    if isinstance(s, dict) and s.get("frames"):
        k = round(s["accuracy"] * s["frames"])
        e = counts_estimate(k, s["frames"])
        rows.append(["success network accuracy", "not given", f"{_pct(s['accuracy'])} (false 'covered' "
                     f"{_pct(s.get('false_covered_rate'))}, missed {_pct(s.get('missed_covered_rate'))})",
                     str(s["frames"]), _ci(e), paper.SUCCESS_NOTE])
    rep.add(*_table(["figure", "paper", "ours", "frames", "95 % CI", "verdict"], rows), "")
    if per is not None:
        rep.add(f"Intervals: bootstrap over the frames of `{_show(ev_dir / 'per_image.csv', rep.out)}`; rates from "
                "their counts.", "")
    size = ev.get("ablation_size")
    rep.add("### Training-set size (Fig. 7)", "")
    if isinstance(size, list) and size:
        srows = [[str(r.get("fraction")), str(r.get("rollouts")), str(r.get("frames")),
                  _px(r.get("error_px_mean"), r.get("error_px_std"))] for r in size]
        rep.add(*_table(["fraction of the training rollouts", "rollouts", "frames", "held-out error"], srows), "",
                f"The paper: {paper.DATA_SIZE_NOTE}. Ours can be compared by its shape only.", "")
        _plot_size(rep.images / "data_size.png", size)
        rep.add(rep.image("data_size.png", "Held-out pixel error against the fraction of the training set"), "")
    else:
        rep.add(f"The data-size ablation was {NOT_RUN} (`bedtask evaluate` ran without it).", "")


def _px(mean, std=None, median=None) -> str:
    if not _num(mean):
        return "—"
    s = f"{mean:.1f}" + (f" ± {std:.1f}" if _num(std) else "") + " px"
    return s + (f" (median {median:.1f})" if _num(median) else "")


def _section_timing(rep: _Report) -> None:
    rep.add("## Timing (paper Sec. 5.4, Table 1)", "")
    by_robot: dict[str, list[Run]] = {}
    for run in rep.runs.values():
        if run.problem is None and run.robot in paper.ROBOTS:
            by_robot.setdefault(run.robot, []).append(run)
    if not by_robot:
        rep.add(f"Timing: no rollouts, {NOT_RUN}.", "")
        return
    rep.add("As in the paper, every run of a robot is pooled. *Moving to a side* is the move between the two "
            "sides (once per rollout); *grasp execution* is the `GraspPull` behaviour, every grasp started. Robot "
            "time is the simulated robot's clock; the wall column is what the simulation took on this machine for "
            "the same phase (from the tick log, to within one tick). The grasp network pass is the learned "
            "strategy's time per pick point, preprocessing included.", "")
    rows = []
    no_wall = False
    for robot in paper.ROBOTS:
        runs = by_robot.get(robot)
        if not runs:
            rows.append([ROBOT_NAME[robot], "all phases", NOT_RUN, "", "", "", "", ""])
            continue
        robot_t: dict[str, list[float]] = {"move": [], "grasp": []}
        wall_t: dict[str, list[float]] = {"move": [], "grasp": []}
        for run in runs:
            rec = record_phases(run.records)
            tk = tick_phases(run.ticks)
            for ph in ("move", "grasp"):
                robot_t[ph] += rec[ph] if rec[ph] else tk["robot"][ph]
                wall_t[ph] += tk["wall"][ph]
        for ph in ("move", "grasp"):
            pv = paper.TIMING[(robot, ph)]
            e = estimate(robot_t[ph])
            w = estimate(wall_t[ph])
            no_wall = no_wall or w.n == 0
            v = verdict(e, pv.mean, pv.std, unit=" s")
            text = rep.judge(v, f"timing:{ph}", f"{ROBOT_NAME[robot]} {paper.PHASES[ph]} (robot time)",
                             _paper(pv, 1, " s", 0), _ms(e, 1, " s", 1))
            rows.append([ROBOT_NAME[robot], paper.PHASES[ph], _paper(pv, 1, " s", 0), _ms(e, 1, " s", 1), str(e.n),
                         _ci(e, 1, 1), text, _ms(w, 1, " s", 2) + (f" (n {w.n})" if w.n else "")])
        ms = []
        for run in runs:
            if run.strategy == "learned":
                ms += [a.get("strategy_ms") for t in run.timing_rows() for a in t.get("attempts") or []
                       if isinstance(a, dict)]
        f = estimate([m / 1000 if _num(m) else None for m in ms])
        pv = paper.TIMING[(robot, "forward")]
        if f.n:
            v = verdict(f, pv.mean, pv.std, unit=" s", digits=3)
            text = rep.judge(v, "forward", f"{ROBOT_NAME[robot]} grasp network pass", _paper(pv, 1, " s", 1),
                             _ms(f, 1, " s", 3))
            rows.append([ROBOT_NAME[robot], paper.PHASES["forward"], _paper(pv, 1, " s", 1) + " (Titan Xp GPU)",
                         _ms(f, 1, " s", 3) + " (wall, CPU)", str(f.n), _ci(f, 1, 3), text, "—"])
        else:
            rows.append([ROBOT_NAME[robot], paper.PHASES["forward"], _paper(pv, 1, " s", 1), "no learned runs",
                         "", "", "", ""])
    rep.add(*_table(["robot", "phase", "paper", "ours", "n", "95 % CI", "verdict", "wall time in the simulation"],
                    rows), "")
    rep.add(f"The simulated robots draw these robot times from the paper's Table 1 itself "
            f"({rep.link('drivers/sim/robots.py')}): agreement checks the bookkeeping, not a robot. "
            "The paper's text gives the network pass as 0.1 ± 0.02 s, its table 0.1 ± 0.2 s (the table is used).", "")
    if no_wall:
        rep.add("Wall time per phase is missing where a run's tick log has no wall times (runs made before they "
                "were logged).", "")
    walls = []
    for run in rep.runs.values():
        if run.problem is None:
            walls += [t.get("wall_time") for t in run.timing_rows()]
    w = estimate(walls)
    if w.n:
        rep.add(f"Wall time per rollout, all runs: {_ms(w, 1, ' s', 1)} over {w.n} rollouts.", "")


def _topic_title(topic: str) -> str:
    family, _, sub = topic.partition(":")
    if family == "coverage":
        return f"End coverage, {_method(sub)}"
    if family == "grasps":
        return f"Grasps per rollout, {_method(sub)}"
    if family == "mann_whitney":
        a, _, b = sub.partition("-")
        return f"Mann-Whitney test, {a} vs {_method(b)}"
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


def _section_differences(rep: _Report) -> None:
    rep.add("## Where ours differs from the paper", "")
    if not rep.diffs:
        rep.add("Every figure compared agrees with the paper." if rep.judged else "Nothing was compared.", "")
        return
    rep.add("The figures beyond the paper's standard deviation (or, where the paper gives none, with its value "
            "outside our 95 % interval), and the tests whose conclusion at p < 0.05 differs. A cause is named only "
            "where one was measured or is built into the simulation; known differences of set-up that nobody "
            "measured as a cause are listed apart.", "")
    groups: dict[str, list[_Difference]] = {}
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


# ----------------------------------------------------------------------------- plots


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(e: Estimate) -> tuple[float, float]:
    if not e.has_ci:
        return 0.0, 0.0
    return 100 * (e.mean - e.low), 100 * (e.high - e.mean)


def _plot_main(path: Path, plotted: dict) -> None:
    """Bars of our end coverage per method (one per check, with the 95 % interval and the start coverage
    as a dashed line), and beside them the paper's mean ± std."""
    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    checks = [c for c in CHECKS if any(k[2] == c for k in plotted)]
    slots = len(checks) + 1
    width = 0.8 / slots
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.3), sharey=True, dpi=100)
    colors = {"net": "#4c72b0", "image": "#55a868"}
    for ax, robot in zip(axes, paper.ROBOTS, strict=True):
        for j, c in enumerate(checks):
            xs, ys, lo, hi, st = [], [], [], [], []
            for i, m in enumerate(paper.METHODS):
                if (robot, m, c) not in plotted:
                    continue
                start, end = plotted[(robot, m, c)]
                if end.mean is None:
                    continue
                xs.append(i - 0.4 + width * (j + 0.5))
                ys.append(100 * end.mean)
                a, b = _err(end)
                lo.append(a)
                hi.append(b)
                st.append(None if start.mean is None else 100 * start.mean)
            if xs:
                ax.bar(xs, ys, width * 0.9, yerr=[lo, hi], capsize=4, color=colors[c],
                       label=f"ours, {c} check: end (95 % CI)")
                for x, s in zip(xs, st, strict=True):
                    if s is not None:
                        ax.plot([x - width * 0.45, x + width * 0.45], [s, s], color="0.25", lw=1.5, ls="--")
        for i, m in enumerate(paper.METHODS):
            pv = paper.COVERAGE[(robot, m)]
            ax.errorbar(i - 0.4 + width * (slots - 0.5), 100 * pv.mean, yerr=100 * pv.std, fmt="D",
                        color="#c44e52", ms=6, capsize=4, label="paper: end (mean ± std)" if i == 0 else None)
        ax.plot([], [], color="0.25", lw=1.5, ls="--", label="ours: start")
        ax.set_xticks(range(len(paper.METHODS)), ["analytic", "oracle\n(paper: human)", "learned"])
        ax.set_title(f"{ROBOT_NAME[robot]}, white blanket")
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("coverage of the bed top (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    _save(fig, path)
    plt.close(fig)


def _plot_transfer(path: Path, plotted: dict) -> None:
    """Per blanket: our depth network's bar and the paper's mean ± std beside it, then the RGB network's."""
    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.3), dpi=100)
    w = 0.2
    for j, (net, name, color, pcolor) in enumerate((("depth", "depth", "#4c72b0", "#c44e52"),
                                                    ("rgb", "RGB", "#dd8452", "#8c1c13"))):
        xs, ys, lo, hi = [], [], [], []
        for i, b in enumerate(paper.BLANKETS):
            e = plotted.get((net, b))
            if e is not None and e.mean is not None:
                xs.append(i - 0.3 + 2 * w * j)
                ys.append(100 * e.mean)
                a, c = _err(e)
                lo.append(a)
                hi.append(c)
        if xs:
            ax.bar(xs, ys, w * 0.9, yerr=[lo, hi], capsize=4, color=color, label=f"ours, {name} network (95 % CI)")
        table = paper.TRANSFER if net == "depth" else paper.RGB
        first = True
        for i, b in enumerate(paper.BLANKETS):
            pv = table.get(b)
            if pv is not None:
                ax.errorbar(i - 0.3 + 2 * w * j + w, 100 * pv.mean, yerr=100 * pv.std, fmt="D" if j == 0 else "s",
                            color=pcolor, ms=6, capsize=4, label=f"paper, {name} network (mean ± std)" if first
                            else None)
                first = False
    ax.set_xticks(range(len(paper.BLANKETS)), [paper.BLANKET_NAME[b] for b in paper.BLANKETS])
    ax.set_ylabel("end coverage (%)")
    ax.set_title("HSR: the grasp networks on three blankets")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    _save(fig, path)
    plt.close(fig)


def _fraction(s) -> float | None:
    try:
        a, b = str(s).split("/")
        return int(a) / int(b)
    except (ValueError, ZeroDivisionError):
        return None


def _plot_size(path: Path, size: list[dict]) -> None:
    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    pts = [(_fraction(r.get("fraction")), r.get("error_px_mean"), r.get("error_px_std")) for r in size]
    pts = [(f, m, s if _num(s) else 0.0) for f, m, s in pts if f is not None and _num(m)]
    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=100)
    if pts:
        ax.errorbar([p[0] for p in pts], [p[1] for p in pts], yerr=[p[2] for p in pts], marker="o", capsize=3,
                    label="ours (mean ± std over held-out frames)")
    ax.plot([1.0], [paper.PIXEL_HELD_OUT.mean], "D", color="#c44e52", label="paper: about 30 px with all images")
    ax.axvline(6 / 9, color="0.5", ls=":", lw=1, label="paper: diminishing returns from about 2/3")
    ax.set_xticks([_fraction(f) for f in paper.DATA_SIZE_FRACTIONS], list(paper.DATA_SIZE_FRACTIONS))
    ax.set_xlabel("fraction of the training set")
    ax.set_ylabel("held-out L2 error (px, 640×480)")
    ax.set_ylim(bottom=0)
    ax.set_title("grasp network: error against training-set size")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


# ----------------------------------------------------------------------------- the report


def _save(fig, path: Path) -> None:
    """``fig`` as a PNG at ``path``, atomically (a full disk leaves the previous plot whole)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fig.savefig(tmp, format="png")
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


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


def _write_report(out: Path, doc: Path, images: Path, plan: dict, runs: dict) -> str:
    doc.parent.mkdir(parents=True, exist_ok=True)
    images.mkdir(parents=True, exist_ok=True)
    rep = _Report(out, doc, images, plan, runs)
    _section_method(rep)
    _section_main(rep)
    _section_transfer(rep)
    _section_learning(rep)
    _section_timing(rep)
    _section_differences(rep)
    head = ["# Reproducing the paper in simulation", "",
            "Seita et al., *Deep Transfer Learning of Pick Points on Fabric for Robot Bed-Making*, rerun on the "
            "simulated HSR and Fetch by `bedtask reproduce`. Each figure shows the paper's number beside ours, "
            "with the number of rollouts or frames, a 95 % bootstrap interval and a verdict.", ""]
    if rep.judged or rep.diffs:
        tests = sum(1 for d in rep.diffs if d.topic.startswith(("mann_whitney", "transfer_mw")))
        other = len(rep.diffs) - tests - (rep.judged - rep.within)
        head += [f"**{rep.within} of {rep.judged} figures compared agree with the paper**; {rep.judged - rep.within} "
                 f"differ" + (f", {other} other(s) in direction" if other else "")
                 + (f", and {tests} significance test(s) reach another conclusion" if tests else "")
                 + " (see [the last section](#where-ours-differs-from-the-paper)).", ""]
    text = "\n".join(head + rep.lines).rstrip() + "\n"
    write_atomic(doc, text)
    return text
