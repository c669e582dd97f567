"""The rollout record: what one rollout leaves on the blackboard, as the line ``results.jsonl`` holds for it."""

from __future__ import annotations

import math
from typing import Any

import py_trees
from py_trees.common import Status

from ..behaviours import FAULT_KEY, NAMESPACE, RecordAttempt, measure_top_coverage
from ..errors import DriverError
from ..trees import RunSpec

#: Where the tree leaves the coverage at the start and at the end of a rollout.
COVERAGE_START_KEY = f"{NAMESPACE}/coverage_start"
COVERAGE_END_KEY = f"{NAMESPACE}/coverage_end"
ATTEMPTS_KEY = f"{NAMESPACE}/attempts"
FAILURE_KEY = f"{NAMESPACE}/failure"
#: The bed's two long sides: a made bed has both covered.
LONG_SIDES = ("bottom", "top")


def _round(x: Any, nd: int = 6) -> Any:
    if isinstance(x, float):
        return round(x, nd) if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _round(v, nd) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_round(v, nd) for v in x]
    return x


def is_int(x: Any) -> bool:
    """Whether ``x`` is an integer (a JSON whole number; ``True`` and ``False`` are not)."""
    return isinstance(x, int) and not isinstance(x, bool)


def is_num(x: Any) -> bool:
    """Whether ``x`` is a number (an integer or a float; ``True`` and ``False`` are not)."""
    return isinstance(x, int | float) and not isinstance(x, bool)


def _get(key: str, default: Any = None) -> Any:
    return py_trees.blackboard.Blackboard.storage.get(key, default)


def rollout_record(r: int, seed: int, spec: RunSpec, driver, strategy, blanket, status: str, ticks: int,
                   wall: float) -> dict:
    """The record of rollout ``r`` (seed ``seed``) that ended with ``status`` after ``ticks`` ticks and ``wall``
    seconds, from what the tree left on the blackboard (the attempts, the coverage, a failure or fault) and the
    driver (the coverage at the end, if the tree did not measure it); floats rounded to 6 places."""
    attempts = list(_get(ATTEMPTS_KEY) or [])
    dry = bool(getattr(driver, "dry_run", False))
    if dry:
        attempts = [_dry_attempt(a) for a in attempts]
    cov_start = _get(COVERAGE_START_KEY)
    fault = _get(FAULT_KEY) if status == "fault" else None
    # after a fault the robot is not asked for anything more: the coverage at the end only if the tree measured it
    cov_end, end_by = (_get(COVERAGE_END_KEY), "tree") if fault else _coverage_end(driver)
    if cov_end is None:
        end_by = None
    failure = _get(FAILURE_KEY) if status != "success" else None
    rec = {
        "rollout": r, "seed": seed, "robot": driver.name, "driver": spec.driver, "strategy": strategy.name,
        "blanket": blanket, "status": status, **bed_verdict(attempts),
        "coverage_start": cov_start, "coverage_end": cov_end,
        "coverage_gain": None if cov_start is None or cov_end is None else cov_end - cov_start,
        "coverage_measure": "top-down image (bedtask.coverage.image_coverage)", "coverage_end_by": end_by,
        "grasps": sum(1 for a in attempts if a.get("grasp_started")), "attempts_total": len(attempts),
        "sides": _sides(attempts), "attempts": attempts,
        "robot_time": driver.robot_time, "wall_time": wall, "ticks": ticks,
    }
    if dry:
        rec.update(dry_run_counts(attempts))
    if failure:
        rec["failure"] = failure
    if fault:
        rec["fault"] = dict(fault)
    return _round(rec)


def covered_sides(attempts: list[dict]) -> dict[str, bool]:
    """Whether each long side of the bed (:data:`LONG_SIDES`) is covered at the end of a rollout with these
    attempts, as the tree last judged it: a side is covered when the last coverage check the tree made on it
    passed, i.e. the value its checker measured (the near side's coverage for the ``image`` and ``truth``
    checkers, the success network's P(covered) for ``learned``) was at least the threshold of its
    ``CheckCoverage`` node (the attempt's ``check.passed``).  A side the tree never checked (the rollout faulted
    or stopped before, no attempt reached the check, or the tree has no ``CheckCoverage``) is not covered."""
    last = {side: False for side in LONG_SIDES}
    for a in attempts:
        check = a.get("check") if isinstance(a, dict) else None
        if isinstance(check, dict) and a.get("side") in last:
            last[a["side"]] = check.get("passed") is True
    return last


def bed_verdict(attempts: list[dict]) -> dict:
    """A rollout's ``sides_covered`` (how many of the 2 long sides are covered at the end, see
    :func:`covered_sides`) and ``bed_made`` (both are), beside the tree's ``status``: the tree of the paper gives
    a side up after its 4th attempt and still succeeds, so ``status: success`` alone does not say the bed was
    made."""
    n = sum(covered_sides(attempts).values())
    return {"bed_made": n == len(LONG_SIDES), "sides_covered": n}


def _dry_attempt(a: dict) -> dict:
    """An attempt of a dry run as it was: a grasp-pull that ran is ``planned`` (nothing was sent: no grasp
    started)."""
    if a.get("outcome") != "success":
        return a
    return {**a, "outcome": "planned", "grasp_started": False}


def dry_run_counts(attempts: list[dict]) -> dict:
    """A dry run's row: ``dry_run``, and of its attempts the grasps ``planned`` and those ``refused`` by reason
    (the grasp-pull failed: out of reach, an unsafe motion, ...); attempts without a pick point are neither."""
    refused: dict[str, int] = {}
    for a in attempts:
        if a.get("outcome") == "failure" and a.get("pick_xyz") is not None and a.get("status") != "cancelled":
            reason = str(a.get("failure_reason") or "unknown")
            refused[reason] = refused.get(reason, 0) + 1
    return {"dry_run": True, "planned": sum(1 for a in attempts if a.get("outcome") == "planned"),
            "refused": dict(sorted(refused.items()))}


def dry_run_text(planned: int, refused: dict[str, int]) -> str:
    """``8 grasp(s) planned, 2 refused (unreachable 2)``."""
    n = sum(refused.values())
    why = ", ".join(f"{k} {v}" for k, v in refused.items())
    return f"{planned} grasp(s) planned, {n} refused" + (f" ({why})" if why else "")


def split_timing(rec: dict) -> tuple[dict, dict]:
    """Split a rollout record into what the run did (``results.jsonl``: the same on any machine, with any
    number of workers) and what the machine took (``timing.jsonl``: the rollout's and each attempt's wall
    time, and the strategy's and the checker's own milliseconds).

    ``strategy_ms`` and ``check_ms`` are there only for an attempt whose strategy or checker timed itself: the
    learned ones (``learned``: the grasp network, its preprocessing included; the ``learned`` checker: the success
    network), whose time is the network's.  The others (``oracle``, ``analytic``, ``harris``, ``random``, ``human``,
    the ``image`` and ``truth`` checkers) report no time of their own: a geometric rule or a person's click, not a
    network's inference; the attempt's ``wall_time`` covers them."""
    out = {k: v for k, v in rec.items() if k != "wall_time"}
    timing = {"rollout": rec["rollout"], "seed": rec["seed"], "wall_time": rec.get("wall_time"), "attempts": []}
    attempts = []
    for a in rec.get("attempts", []):
        a = dict(a)
        strategy_info = a.get("strategy_info")
        check = a.get("check")
        check_info = check.get("info") if isinstance(check, dict) else None
        row = {"wall_time": a.pop("wall_time", None)}
        if isinstance(strategy_info, dict) and "ms" in strategy_info:
            row["strategy_ms"] = strategy_info["ms"]
        if isinstance(check_info, dict) and "ms" in check_info:
            row["check_ms"] = check_info["ms"]
        timing["attempts"].append(row)
        if isinstance(strategy_info, dict) and "ms" in strategy_info:
            a["strategy_info"] = {k: v for k, v in strategy_info.items() if k != "ms"}
        if isinstance(check_info, dict) and "ms" in check_info:
            a["check"] = {**check, "info": {k: v for k, v in check_info.items() if k != "ms"}}
        attempts.append(a)
    if "attempts" in rec:
        out["attempts"] = attempts
    return out, timing


def with_timing(records: list[dict], timing: list[dict]) -> list[dict]:
    """``records`` with each rollout's ``wall_time`` from its ``timing.jsonl`` row (records that carry their own,
    from runs made before the split, keep it)."""
    walls = {t.get("rollout"): t.get("wall_time") for t in timing if isinstance(t, dict)}
    return [rec if "wall_time" in rec else {**rec, "wall_time": walls.get(rec.get("rollout"))} for rec in records]


def _coverage_end(driver) -> tuple[float | None, str | None]:
    """The coverage at the end and who measured it: the tree, or (if it ended before its final measurement)
    the runner, now."""
    cov_end = _get(COVERAGE_END_KEY)
    if cov_end is not None:
        return cov_end, "tree"
    try:
        return round(float(measure_top_coverage(driver)[1].coverage), 6), "runner"
    except (DriverError, ValueError):
        return None, None


def _sides(attempts: list[dict]) -> dict[str, dict]:
    sides: dict[str, dict] = {}
    for a in attempts:
        s = sides.setdefault(a["side"] or "none", {"attempts": 0, "grasps": 0, "covered": False})
        s["attempts"] += 1
        s["grasps"] += int(bool(a.get("grasp_started")))
        s["covered"] = s["covered"] or bool(a.get("covered"))
    return sides


def record_problem(rec: Any) -> str | None:
    """Why ``rec`` is not a rollout record that :func:`summarise` can use, or ``None``."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not an object"
    if not is_int(rec.get("rollout")) or not is_int(rec.get("seed")):
        return "no integer 'rollout' and 'seed'"
    for key in ("strategy", "robot", "blanket", "status"):
        if rec.get(key) is not None and not isinstance(rec[key], str):
            return f"'{key}' is not text"
    for key in ("coverage_start", "coverage_end", "grasps", "robot_time", "wall_time", "ticks"):
        if rec.get(key) is not None and not is_num(rec[key]):
            return f"'{key}' is not a number"
    sides = rec.get("sides", {})
    if not isinstance(sides, dict) or not all(isinstance(v, dict) for v in sides.values()):
        return "'sides' is not a mapping of side records"
    if not isinstance(rec.get("attempts", []), list):
        return "'attempts' is not a list"
    fault = rec.get("fault")
    if rec.get("status") == "fault" and not isinstance(fault, dict):
        return "status 'fault' without a 'fault' record"
    if fault is not None:
        if not isinstance(fault, dict):
            return "'fault' is not a mapping"
        for key in ("type", "reason", "message"):
            if not isinstance(fault.get(key), str):
                return f"'fault' has no text '{key}'"
    return None


def fault_reason(fault: dict) -> str:
    """A fault record (a row's ``fault``) in one line: ``DriverTimeout in GraspPull: <message>``."""
    where = "the reset" if fault.get("during") == "reset" else fault.get("node") or "the tree"
    return f"{fault.get('type')} in {where}: {fault.get('message')}"


def rollout_line(rec: dict, done: int, total: int, wall: float | None = None) -> str:
    """A finished rollout's line on the console, from its record: its number (``rollout``, as in
    ``results.jsonl`` and ``bedtask replay``, from 0) and seed, ``done`` of ``total`` rollouts finished, whether
    the bed was made and the sides covered, the tree's status, the coverage, grasps and times (``wall``: its wall
    seconds, if known)::

        rollout 0 (seed 0; 1/2 done): bed not made, sides covered 1/2 (bottom covered after 2 attempts, top not
        covered after 4), tree success; coverage 60.0% -> 80.0%, 6 grasps, robot 140 s, wall 0.1 s
    """
    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f}%"
    verdict = rec if "sides_covered" in rec else bed_verdict(rec.get("attempts") or [])
    covered = covered_sides(rec.get("attempts") or [])
    sides = ", ".join(f"{k} {'covered' if covered.get(k) else 'not covered'} after {v['attempts']}"
                      + (" attempt(s)" if i == 0 else "") for i, (k, v) in enumerate(rec["sides"].items()))
    return (f"rollout {rec['rollout']} (seed {rec['seed']}; {done}/{total} done): "
            f"bed {'made' if verdict['bed_made'] else 'not made'}, sides covered {verdict['sides_covered']}/"
            f"{len(LONG_SIDES)}" + (f" ({sides})" if sides else "") + f", tree {rec['status']}"
            + (f" ({fault_reason(rec['fault'])})" if isinstance(rec.get("fault"), dict) else "")
            + f"; coverage {pct(rec['coverage_start'])} -> {pct(rec['coverage_end'])}, {rec['grasps']} grasps"
            + (f", dry run: {dry_run_text(rec.get('planned', 0), rec.get('refused') or {})}"
               if rec.get("dry_run") else "")
            + f", robot {rec['robot_time']:.0f} s" + (f", wall {wall:.1f} s" if wall is not None else ""))


def running_attempt(root: py_trees.behaviour.Behaviour, side: str | None) -> int | None:
    """The attempt in progress, else the last one recorded on ``side``."""
    for node in root.iterate():
        if isinstance(node, RecordAttempt) and node.status == Status.RUNNING and node.record is not None:
            return node.record.get("attempt")
    done = [a for a in (_get(ATTEMPTS_KEY) or []) if a.get("side") == side]
    return done[-1]["attempt"] if done else None
