"""Robot and wall seconds per phase of the paper's Table 1 (moving to a side, grasp execution), from a
run's attempt records or its tick log."""

from __future__ import annotations

from .formatting import is_number


def record_phases(records: list[dict]) -> dict[str, list[float]]:
    """Robot seconds per phase from the attempt records: ``grasp`` — each attempt that started a grasp
    (in the simulation perceiving, choosing and checking take no robot time); ``move`` — per rollout, from
    the end of the first side's last attempt to the start of the second side's first one."""
    out: dict[str, list[float]] = {"move": [], "grasp": []}
    for r in records:
        atts = [a for a in r.get("attempts") or [] if isinstance(a, dict)]
        for a in atts:
            if a.get("grasp_started") and a.get("status") != "cancelled" and is_number(a.get("robot_time")):
                out["grasp"].append(float(a["robot_time"]))
        sides: list[str] = []
        for a in atts:
            if a.get("side") not in sides:
                sides.append(a.get("side"))
        if len(sides) >= 2:
            last = [a for a in atts if a.get("side") == sides[0]][-1]
            first = next(a for a in atts if a.get("side") == sides[1])
            if is_number(last.get("robot_time_end")) and is_number(first.get("robot_time_start")):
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
                        if is_number(now[j]) and is_number(start[j]):
                            out[what][k].append(float(now[j]) - float(start[j]))
            if new in ("SUCCESS", "FAILURE"):
                ended_before = True
        prev = now
    return out

