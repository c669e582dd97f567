"""The summary table of a run's rollouts: :func:`summarise` groups them, :func:`format_summary` draws the table."""

from __future__ import annotations

import math

from .records import LONG_SIDES, bed_verdict, dry_run_text


class _Stat:
    """Mean and sample standard deviation of numbers added one at a time (Welford's method: constant memory,
    as a run of any length needs); ``None`` is skipped."""

    __slots__ = ("n", "mean", "m2")

    def __init__(self) -> None:
        self.n, self.mean, self.m2 = 0, 0.0, 0.0

    def add(self, x: float | None) -> None:
        if x is None:
            return
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self.m2 += d * (x - self.mean)

    def value(self) -> tuple[float, float]:
        if self.n == 0:
            return float("nan"), float("nan")
        return self.mean, (math.sqrt(max(self.m2, 0.0) / (self.n - 1)) if self.n > 1 else 0.0)


#: the record fields the summary gives a mean and standard deviation of
STAT_KEYS = ("coverage_start", "coverage_end", "grasps", "robot_time", "wall_time")


def picked_by(rec: dict) -> str:
    """What picked a rollout's pick points: the strategies its attempts record (those that chose a point; else
    those asked), joined by ``+`` in sorted order (``analytic+oracle`` for a tree whose nodes set their own
    strategy); the row's ``strategy`` (the run's) if no attempt names one."""
    attempts = [a for a in rec.get("attempts") or () if isinstance(a, dict) and isinstance(a.get("strategy"), str)]
    chosen = {a["strategy"] for a in attempts if a.get("pick_px") is not None} or {a["strategy"] for a in attempts}
    return "+".join(sorted(chosen)) if chosen else rec.get("strategy")


class Summary:
    """The summary of rollout records added one at a time (:meth:`add`), in constant memory per group:
    a run of a million rollouts keeps no record to summarise them.  :meth:`rows` gives what
    :func:`summarise` does.  Rollouts are grouped by what picked them (:func:`picked_by`), robot and blanket.
    ``beds_made`` and ``sides_covered`` count over all the group's rollouts (``sides``: 2 per rollout; see
    :func:`~bedtask.run.records.bed_verdict`).  A rollout the robot faulted in (status ``fault``) counts there and
    in ``rollouts`` and ``faults``, but it is no ordinary end: its coverage, grasps and times are not averaged in."""

    def __init__(self) -> None:
        self.groups: dict[tuple, dict] = {}
        #: a dry run's rows (``dry_run``): how many, their grasps planned and refused (by reason)
        self.dry = {"rollouts": 0, "planned": 0, "refused": {}}

    def add(self, r: dict) -> None:
        if r.get("dry_run"):
            self.dry["rollouts"] += 1
            self.dry["planned"] += int(r.get("planned") or 0)
            for k, v in (r.get("refused") or {}).items():
                self.dry["refused"][k] = self.dry["refused"].get(k, 0) + int(v)
        key = (picked_by(r), r.get("robot"), r.get("blanket"))
        g = self.groups.get(key)
        if g is None:
            g = self.groups[key] = {"rollouts": 0, "faults": 0, "beds_made": 0, "sides_covered": 0, "sides": 0,
                                    **{k: _Stat() for k in STAT_KEYS}}
        g["rollouts"] += 1
        verdict = r if "sides_covered" in r else bed_verdict(r.get("attempts") or [])  # (rows of older runs)
        g["beds_made"] += int(bool(verdict.get("bed_made")))
        g["sides_covered"] += int(verdict.get("sides_covered") or 0)
        g["sides"] += len(LONG_SIDES)
        if r.get("status") == "fault":
            g["faults"] += 1
            return
        for k in STAT_KEYS:
            g[k].add(r.get(k))

    def dry_run_line(self) -> str | None:
        """``dry run: nothing was sent to the robot; ...`` for dry-run rows, else ``None``."""
        if not self.dry["rollouts"]:
            return None

        return ("dry run: nothing was sent to the robot (the bed is as it was; grasps and coverage gains are "
                f"none); {dry_run_text(self.dry['planned'], dict(sorted(self.dry['refused'].items())))}")

    def rows(self) -> list[dict]:
        return [{"strategy": strategy, "robot": robot, "blanket": blanket, "rollouts": g["rollouts"],
                 "faults": g["faults"], **{k: g[k].value() for k in STAT_KEYS}, "beds_made": g["beds_made"],
                 "sides_covered": g["sides_covered"], "sides": g["sides"]}
                for (strategy, robot, blanket), g in self.groups.items()]


def summarise(records) -> list[dict]:
    """One row per (what picked, robot, blanket): rollouts, faults, beds made, sides covered (of 2 per rollout),
    coverage start/end, grasps, times (mean and sample standard deviation, of the rollouts that did not fault)."""
    summary = Summary()
    for r in records:
        summary.add(r)
    return summary.rows()


#: What the summary table's columns mean, printed under it.
LEGEND = ("strategy: what picked the pick points; beds made: rollouts that ended with both long sides covered "
          "(bed_made), of all; sides covered: long sides covered at the end (sides_covered), of 2 per rollout; "
          "a ± b: the mean and the sample standard deviation over the rollouts that did not fault.")


def format_summary(rows: list[dict], title: str | None = None) -> str:
    """The summary rows as a Markdown table (readable as plain text), with :data:`LEGEND` under it."""
    def pct(ms):
        m, s = ms
        return "n/a" if math.isnan(m) else f"{100 * m:.1f} ± {100 * s:.1f} %"

    def num(ms, unit=""):
        m, s = ms
        return "n/a" if math.isnan(m) else f"{m:.1f} ± {s:.1f}{unit}"

    head = ["strategy", "robot", "blanket", "rollouts", "faults", "beds made", "sides covered", "coverage start",
            "coverage end", "grasps / rollout", "robot time / rollout", "wall time / rollout"]
    lines = []
    if title:
        lines += [f"# {title}", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [str(r["strategy"]), str(r["robot"]), str(r["blanket"] or "-"), str(r["rollouts"]),
                 str(r.get("faults", 0)), f"{r.get('beds_made', 0)}/{r['rollouts']}",
                 f"{r['sides_covered']}/{r['sides']}", pct(r["coverage_start"]), pct(r["coverage_end"]),
                 num(r["grasps"]), num(r["robot_time"], " s"), num(r["wall_time"], " s")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines + ["", LEGEND]) + "\n"
