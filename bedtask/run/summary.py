"""The summary table of a run's rollouts: :func:`summarise` groups them, :func:`format_summary` draws the table."""

from __future__ import annotations

import math


def _mean_std(xs: list[float]) -> tuple[float, float]:
    xs = [x for x in xs if x is not None]
    if not xs:
        return float("nan"), float("nan")
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, 0.0
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def summarise(records: list[dict]) -> list[dict]:
    """One row per (strategy, robot, blanket): rollouts, coverage start/end, grasps, times (mean and std)."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r.get("strategy"), r.get("robot"), r.get("blanket")), []).append(r)
    rows = []
    for (strategy, robot, blanket), rs in groups.items():
        row = {"strategy": strategy, "robot": robot, "blanket": blanket, "rollouts": len(rs)}
        for key in ("coverage_start", "coverage_end", "grasps", "robot_time", "wall_time"):
            row[key] = _mean_std([r.get(key) for r in rs])
        row["sides_covered"] = sum(sum(1 for s in r.get("sides", {}).values() if s.get("covered")) for r in rs)
        row["sides"] = sum(len(r.get("sides", {})) for r in rs)
        rows.append(row)
    return rows


def format_summary(rows: list[dict], title: str | None = None) -> str:
    """The summary rows as a Markdown table (readable as plain text)."""
    def pct(ms):
        m, s = ms
        return "n/a" if math.isnan(m) else f"{100 * m:.1f} ± {100 * s:.1f} %"

    def num(ms, unit=""):
        m, s = ms
        return "n/a" if math.isnan(m) else f"{m:.1f} ± {s:.1f}{unit}"

    head = ["strategy", "robot", "blanket", "rollouts", "coverage start", "coverage end", "grasps / rollout",
            "sides covered", "robot time / rollout", "wall time / rollout"]
    lines = []
    if title:
        lines += [f"# {title}", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [str(r["strategy"]), str(r["robot"]), str(r["blanket"] or "-"), str(r["rollouts"]),
                 pct(r["coverage_start"]), pct(r["coverage_end"]), num(r["grasps"]),
                 f"{r['sides_covered']}/{r['sides']}", num(r["robot_time"], " s"), num(r["wall_time"], " s")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
