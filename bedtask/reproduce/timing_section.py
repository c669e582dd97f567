"""The report's timing section (the paper's Table 1): robot time per phase, the grasp network's pass, and
the wall time per rollout."""

from __future__ import annotations

from . import paper
from .document import NOT_RUN, Report
from .formatting import ROBOT_NAME, interval, is_number, mean_std, paper_value, table
from .phases import record_phases, tick_phases
from .runs import Run
from .stats import estimate, verdict


def section_timing(rep: Report) -> None:
    """The timing section: robot time per phase beside the paper's Table 1, the wall time per rollout."""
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
        phase_rows, missing_wall = _phase_rows(rep, robot, runs)
        no_wall = no_wall or missing_wall
        rows += phase_rows + [_forward_row(rep, robot, runs)]
    rep.add(*table(["robot", "phase", "paper", "ours", "n", "95 % CI", "verdict", "wall time in the simulation"],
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
        rep.figure("wall_per_rollout", mean_std(w, 1, " s", 1), n=w.n)
        rep.add(f"Wall time per rollout, all runs: {mean_std(w, 1, ' s', 1)} over {w.n} rollouts.", "")


def _phase_rows(rep: Report, robot: str, runs: list[Run]) -> tuple[list[list[str]], bool]:
    """The rows of moving to a side and grasp execution for one robot's runs, pooled; and whether a phase
    had no wall times."""
    robot_t: dict[str, list[float]] = {"move": [], "grasp": []}
    wall_t: dict[str, list[float]] = {"move": [], "grasp": []}
    for run in runs:
        rec = record_phases(run.records)
        tk = tick_phases(run.ticks)
        for ph in ("move", "grasp"):
            robot_t[ph] += rec[ph] if rec[ph] else tk["robot"][ph]
            wall_t[ph] += tk["wall"][ph]
    rows, no_wall = [], False
    for ph in ("move", "grasp"):
        pv = paper.TIMING[(robot, ph)]
        e = estimate(robot_t[ph])
        w = estimate(wall_t[ph])
        no_wall = no_wall or w.n == 0
        v = verdict(e, pv.mean, pv.std, unit=" s")
        theirs, ours = paper_value(pv, 1, " s", 0), mean_std(e, 1, " s", 1)
        text = rep.judge(v, f"timing:{ph}", f"{ROBOT_NAME[robot]} {paper.PHASES[ph]} (robot time)", theirs, ours)
        rep.figure(f"timing.{robot}.{ph}", ours, n=e.n, ci=interval(e, 1, 1), paper=theirs, verdict=text,
                   wall=mean_std(w, 1, " s", 2))
        rows.append([ROBOT_NAME[robot], paper.PHASES[ph], theirs, ours, str(e.n), interval(e, 1, 1), text,
                     mean_std(w, 1, " s", 2) + (f" (n {w.n})" if w.n else "")])
    return rows, no_wall


def _forward_row(rep: Report, robot: str, runs: list[Run]) -> list[str]:
    """The grasp network's pass per pick point (the learned runs' ``strategy_ms``) beside the paper's."""
    ms = []
    for run in runs:
        if run.strategy == "learned":
            ms += [a.get("strategy_ms") for t in run.timing_rows() for a in t.get("attempts") or []
                   if isinstance(a, dict)]
    f = estimate([m / 1000 if is_number(m) else None for m in ms])
    pv = paper.TIMING[(robot, "forward")]
    if not f.n:
        return [ROBOT_NAME[robot], paper.PHASES["forward"], paper_value(pv, 1, " s", 1), "no learned runs",
                "", "", "", ""]
    v = verdict(f, pv.mean, pv.std, unit=" s", digits=3)
    text = rep.judge(v, "forward", f"{ROBOT_NAME[robot]} grasp network pass", paper_value(pv, 1, " s", 1),
                     mean_std(f, 1, " s", 3))
    return [ROBOT_NAME[robot], paper.PHASES["forward"], paper_value(pv, 1, " s", 1) + " (Titan Xp GPU)",
            mean_std(f, 1, " s", 3) + " (wall, CPU)", str(f.n), interval(f, 1, 3), text, "—"]
