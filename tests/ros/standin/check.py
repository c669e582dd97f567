"""The checker: the stand-in's record (JSONL) -> the violations, per kind, against the URDF's limits.

``check(record, robot, scale=1.0, stamp_tolerance=0.02, tip_tolerance=0.005)`` returns (and ``write`` stores as
JSON) ``{"position": [...], "velocity": [...], "velocity_field": [...], "unknown_joints": [...], "stamp": [...],
"fingertip": [...], "after_fault": [...], "rejected": [...], "fault": {...} | None, "goals": n}``.

- position: a point's position outside the URDF's [lower, upper];
- velocity: |Δposition| / Δtime between consecutive points, the first from the joint state on receipt to the first
  point (over the time from the trajectory's effective start), above ``scale`` × the URDF's velocity limit;
- velocity_field: a point's ``velocities`` entry above ``scale`` × the limit;
- stamp: a non-zero ``header.stamp`` more than ``stamp_tolerance`` s before the goal arrived;
- fingertip: the closed fingertips more than ``tip_tolerance`` below the bed top, over the bed;
- after_fault: any goal received after the fault took effect, except a gripper opening (cancels are not goals),
  the goal that carries the fault (the fault's ``goal_id``: a recorder may see it after the fault it caused),
  and those received within ``fault_grace`` s of it (a fault the driver cannot see at once, such as a
  killed master: goals already on their way);
- reaction_s: from the fault taking effect to the driver's first cancel (``None``: no cancel);
- running_at_fault / not_cancelled: the goals still running when the driver reacted (its first cancel after the
  fault), and those of them it never cancelled.
"""

from __future__ import annotations

import json
from pathlib import Path

from .model import URDFS, parse_urdf


def load(record: str | Path) -> list[dict]:
    return [json.loads(x) for x in Path(record).read_text().splitlines() if x.strip()]


def _is_opening(ev: dict, robot: str) -> bool:
    if ev.get("role") == "gripper_command":
        return bool(ev.get("opening"))
    if ev.get("role") == "hand":  # the HSR hand's trajectory: towards open, never closing further
        ps = [p["p"][0] for p in ev["points"]]
        return bool(ps) and ps[-1] > 0.5 and min(ps) >= min(ev["q0"][0], ps[-1]) - 1e-3
    if ev.get("role") == "grasp":
        return ev.get("effort", 0.0) > 0
    return False


def check(record, robot: str, scale: float = 1.0, stamp_tolerance: float = 0.02, tip_tolerance: float = 0.005,
          fault_grace: float = 0.0) -> dict:
    limits, _ = parse_urdf(URDFS[robot].read_text())
    events = load(record)
    out = {k: [] for k in ("position", "velocity", "velocity_field", "unknown_joints", "stamp", "fingertip",
                           "after_fault", "rejected")}
    faults = [e for e in events if e["type"] == "fault"]
    fault = min(faults, key=lambda e: e["t"]) if faults else None
    out["fault"] = fault
    goals = [e for e in events if e["type"] == "goal"]
    out["goals"] = len(goals)
    for g in goals:
        where = {"action": g["action"], "receipt": round(g["receipt"], 3)}
        if fault is not None and g["receipt"] > fault["t"] + fault_grace and not _is_opening(g, robot) \
                and g.get("id") != fault.get("goal_id", object()):
            out["after_fault"].append({**where, "role": g["role"], "after_s": round(g["receipt"] - fault["t"], 3)})
        if "points" not in g:
            continue
        if not g.get("accepted", True):
            out["rejected"].append({**where, "error_code": g["error_code"], "error_string": g["error_string"]})
        if g["stamp"] > 0 and g["stamp"] < g["receipt"] - stamp_tolerance:
            out["stamp"].append({**where, "late_s": round(g["receipt"] - g["stamp"], 4)})
        start = g["stamp"] if g["stamp"] > 0 else g["receipt"]
        begin = max(start, g["receipt"])
        for k, joint in enumerate(g["joints"]):
            lim = limits.get(joint)
            if lim is None:
                if joint not in ("odom_x", "odom_y", "odom_t"):
                    out["unknown_joints"].append({**where, "joint": joint})
                continue
            vmax = lim.velocity * scale
            prev_p, prev_t = g["q0"][k], begin
            for i, pt in enumerate(g["points"]):
                x = pt["p"][k]
                if lim.lower is not None and not lim.lower - 1e-6 <= x <= lim.upper + 1e-6:
                    out["position"].append({**where, "joint": joint, "point": i, "value": round(x, 4),
                                            "limits": [lim.lower, lim.upper]})
                t_abs = start + pt["t"]
                dt = t_abs - prev_t
                if t_abs >= g["receipt"]:
                    speed = abs(x - prev_p) / dt if dt > 1e-9 else (0.0 if abs(x - prev_p) < 1e-9 else float("inf"))
                    if speed > vmax * 1.001:
                        out["velocity"].append({**where, "joint": joint, "point": i, "speed": round(speed, 3),
                                                "limit": vmax, "from": round(prev_p, 4), "to": round(x, 4),
                                                "dt": round(dt, 4)})
                    prev_p, prev_t = x, t_abs
                if pt["v"] and abs(pt["v"][k]) > vmax * 1.001:
                    out["velocity_field"].append({**where, "joint": joint, "point": i,
                                                  "velocity": round(pt["v"][k], 3), "limit": vmax})
    # goals still running when the driver reacted to the fault (its first cancel after it: a silent controller is
    # noticed only after a timeout, and goals that ended by themselves before then need no cancel), and whether the
    # driver cancelled each of them
    out["running_at_fault"], out["not_cancelled"] = [], []
    if fault is not None:
        # a silent arm's fault is dated at its goal's planned end (when a result is overdue); a driver may see it
        # sooner (the joints not following), from the goal's receipt on
        since = min(fault["t"], fault.get("goal_receipt", fault["t"]))
        cancels = [e for e in events if e["type"] == "cancel" and e["t"] >= since - 0.5]
        react = min((e["t"] for e in cancels), default=float("inf"))
        out["reaction_s"] = round(react - since, 3) if cancels else None
        for action in sorted({g["action"] for g in goals if "points" in g or g["role"] == "move_base"}):
            before = [g for g in goals
                      if g["action"] == action and g["receipt"] <= react and g.get("accepted", True)
                      and not (g["receipt"] > fault["t"] and _is_opening(g, robot))]  # the safe opening runs on
            if not before:
                continue
            last = before[-1]["receipt"]
            ends = [e["t"] for e in events if e["type"] == "result" and e["action"] == action and e["t"] >= last]
            end = min(ends) if ends else float("inf")
            by_itself = [e["t"] for e in events if e["type"] == "result" and e["action"] == action
                         and e["t"] >= last and e["state"] != "canceled"]
            if by_itself and min(by_itself) <= react + 0.05:
                continue
            out["running_at_fault"].append(action)
            if not any(e["action"] == action and e["t"] <= end + 0.05 for e in cancels):
                out["not_cancelled"].append(action)
    for e in events:
        if e["type"] == "fingertip" and e["closed"] and e["clearance"] < -tip_tolerance:
            out["fingertip"].append({"t": round(e["t"], 3), "below_m": round(-e["clearance"], 4)})
    return out


def worst(violations: list[dict], key: str) -> dict:
    """Per joint (or action), the violation with the largest ``key``."""
    best: dict = {}
    for v in violations:
        name = v.get("joint", v.get("action"))
        if name not in best or v[key] > best[name][key]:
            best[name] = v
    return best


def write(violations: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(violations, indent=1))
