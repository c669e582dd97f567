"""A reproduction's run folders as the report reads them: each plan entry's rows (``results.jsonl``, and
where present ``timing.jsonl`` and ``ticks.jsonl``), checked as ``run --resume`` checks them.

Runs made before wall times moved to ``timing.jsonl`` (``wall_time`` inside ``results.jsonl``) are read too.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def read_jsonl(path: Path) -> tuple[list[dict], int]:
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
        run.problem = f"no results in `{relative_name(d, out)}`"
        return run
    torn: list[str] = []
    ints = {k: spec.get(k) if isinstance(spec.get(k), int) and not isinstance(spec.get(k), bool) else None
            for k in ("rollouts", "seed")}
    run.records, bad = read_run(d, warn=torn.append, **ints), len(torn)
    run.timing, bad_t = read_jsonl(d / "timing.jsonl")
    run.ticks, bad_k = read_jsonl(d / "ticks.jsonl")
    run.bad_lines = bad + bad_t + bad_k
    if not run.records:
        run.problem = f"no rollouts in `{relative_name(res, out)}`"
    return run


def relative_name(p: Path, base: Path) -> str:
    """``p`` relative to ``base`` where it lies under it, else as given (for the report's text)."""
    try:
        return str(p.relative_to(base))
    except ValueError:
        return str(p)

