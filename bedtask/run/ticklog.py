"""The tick log: :class:`TickLog` writes every tick's status transitions to ``ticks.jsonl``; :func:`replay`
checks such a log and prints it as text."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import py_trees

from ..errors import ConfigError
from .output import LineFile, note, read_jsonl, torn_last
from .records import is_int, is_num


def _node_table(root: py_trees.behaviour.Behaviour) -> list[py_trees.behaviour.Behaviour]:
    """The nodes in pre-order (a parent before its children), as they are drawn."""
    out = [root]
    for child in root.children:
        out += _node_table(child)
    return out


class TickLog(py_trees.visitors.VisitorBase):
    """Writes the status transitions of every tick to ``ticks.jsonl`` (a py_trees visitor).

    Per rollout: a ``{"event": "rollout", ...}`` line listing the nodes in
    pre-order (index, name, type, parent index), then one ``{"tick": n,
    "robot_time": t, "changes": [[node, old, new, feedback], ...]}`` line per
    tick in which some node changed status or ran to an end again (``old ==
    new``: e.g. ``Perceive`` succeeding in the next attempt), in the order the
    nodes were ticked, and an ``{"event": "end", ...}`` line.
    """

    def __init__(self, path: Path | LineFile | MemoryLines, root: py_trees.behaviour.Behaviour) -> None:
        super().__init__(full=False)
        # appended to: the run truncates or filters it first (or lines kept in memory, a worker's)
        self.fh = path if isinstance(path, LineFile | MemoryLines) else LineFile(path)
        self.nodes = _node_table(root)
        self.index = {id(n): i for i, n in enumerate(self.nodes)}
        self.last: list[str] = []
        self.visited: list[int] = []

    def initialise(self) -> None:
        """py_trees calls this before every tick."""
        self.visited = []

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        """py_trees calls this for every node as it is ticked."""
        i = self.index.get(id(behaviour))
        if i is not None:
            self.visited.append(i)

    def start(self, rollout: int, seed: int) -> None:
        table = []
        for i, n in enumerate(self.nodes):
            parent = self.index.get(id(n.parent)) if n.parent is not None else None
            table.append({"i": i, "name": n.name, "type": type(n).__name__, "parent": parent})
        self._write({"event": "rollout", "rollout": rollout, "seed": seed, "nodes": table})
        # every rollout's section starts from INVALID (the statuses a previous rollout left are not its own), so
        # that a section reads the same whichever process ran the rollouts before it
        self.last = ["INVALID"] * len(self.nodes)
        self.visited = []

    def tick(self, tick: int, robot_time: float, wall: float | None = None) -> None:
        """Log this tick's transitions (call after ``BehaviourTree.tick``); ``wall``: seconds since the rollout
        started."""
        changes, seen = [], set()
        visited = set(self.visited)
        order = list(dict.fromkeys(self.visited)) + [i for i in range(len(self.nodes)) if i not in visited]
        for i in order:
            n = self.nodes[i]
            s = n.status.name
            ran_again = i in visited and s == self.last[i] and s in ("SUCCESS", "FAILURE")
            if (s != self.last[i] or ran_again) and i not in seen:
                seen.add(i)
                changes.append([i, self.last[i], s, n.feedback_message])
                self.last[i] = s
        self.visited = []
        if changes:
            line = {"tick": tick, "robot_time": round(robot_time, 3), "changes": changes}
            if wall is not None:
                line["wall"] = round(wall, 3)
            self._write(line)

    def end(self, rollout: int, status: str, ticks: int, robot_time: float, wall: float | None = None) -> None:
        self.tick(ticks, robot_time, wall)  # transitions made by a stop (pre-emption) after the last tick
        self._write({"event": "end", "rollout": rollout, "status": status, "ticks": ticks})
        self.fh.sync()

    def _write(self, obj: dict) -> None:
        self.fh.write(obj)

    def close(self) -> None:
        self.fh.close()


class MemoryLines:
    """Lines kept in memory instead of a file (a worker's, sent back to the run with the rollout): the
    :class:`LineFile` calls a :class:`TickLog` makes."""

    def __init__(self) -> None:
        self.lines: list = []

    def write(self, obj, sync: bool = False) -> None:
        self.lines.append(obj)

    def take(self) -> list:
        """The lines so far, and forget them."""
        lines, self.lines = self.lines, []
        return lines

    def sync(self) -> None:
        pass

    def close(self) -> None:
        pass


_STATUSES = ("SUCCESS", "FAILURE", "RUNNING", "INVALID")


def _tick_problem(rec: Any, nodes: list[dict] | None) -> str | None:
    """Why ``rec`` is not a tick-log line (``nodes``: the current rollout's node table), or ``None``."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not an object"
    event = rec.get("event")
    if event == "rollout":
        table = rec.get("nodes")
        if not is_int(rec.get("rollout")) or not isinstance(table, list):
            return "a rollout line needs an integer 'rollout' and a 'nodes' list"
        for k, n in enumerate(table):
            if not (isinstance(n, dict) and n.get("i") == k and isinstance(n.get("name"), str)
                    and (n.get("parent") is None or (is_int(n["parent"]) and 0 <= n["parent"] < k))):
                return f"node {k} of the rollout line is not {{i: {k}, name, parent (an earlier node or null)}}"
        return None
    if event == "end":
        if not (is_int(rec.get("rollout")) and isinstance(rec.get("status"), str) and is_int(rec.get("ticks"))):
            return "an end line needs an integer 'rollout', a 'status' and integer 'ticks'"
        return None
    if event is not None:
        return f"unknown event {event!r}"
    if nodes is None:
        if "attempts" in rec and "seed" in rec:
            return "a rollout's result, not a tick line (replay reads a run folder or its ticks.jsonl)"
        return "a tick line before any rollout line"
    if not (is_int(rec.get("tick")) and is_num(rec.get("robot_time")) and isinstance(rec.get("changes"), list)):
        return "a tick line needs an integer 'tick', a number 'robot_time' and a 'changes' list"
    for c in rec["changes"]:
        if not (isinstance(c, list) and len(c) == 4 and is_int(c[0]) and 0 <= c[0] < len(nodes)
                and c[1] in _STATUSES and c[2] in _STATUSES and (c[3] is None or isinstance(c[3], str))):
            return f"a change {json.dumps(c)[:60]} is not [node index, old status, new status, feedback]"
    return None


def _rollout_list(rollouts: list[int]) -> str:
    """``[0, 1, 2, 5]`` as ``0-2, 5``."""
    rs, parts, i = sorted(set(rollouts)), [], 0
    while i < len(rs):
        j = i
        while j + 1 < len(rs) and rs[j + 1] == rs[j] + 1:
            j += 1
        parts.append(str(rs[i]) if i == j else f"{rs[i]}-{rs[j]}")
        i = j + 1
    return ", ".join(parts) or "none"


def replay(path: str | Path, rollout: int | None = None, tree: bool = False, out: TextIO | None = None,
           warn: Callable[[str], None] | None = None) -> int:
    """Print a ``ticks.jsonl`` (or the one in run folder ``path``) as text; returns the number of ticks shown.
    Rollouts are numbered from 0, as in ``results.jsonl`` and on the console; each transition is shown with its
    tick and the robot time (the driver's clock, seconds since the rollout's reset).

    With ``tree``, the whole tree with each node's status is drawn after every tick that changed something.
    A line of the wrong shape, or not UTF-8 JSON, is a :class:`~bedtask.errors.ConfigError` naming it
    (``file:line``), except a torn last line (a crash mid-write), which is reported to ``warn`` (default:
    stderr) and skipped; so is a ``rollout`` that the log does not hold (the error lists those it holds).
    """
    out = out or sys.stdout
    p = Path(path)
    if p.is_dir():
        p = p / "ticks.jsonl"
    if not p.is_file():
        raise ConfigError(f"{p}: no such tick log (run `bedtask run` first)")
    lines = read_jsonl(p, "the tick log")
    torn = torn_last(lines)
    if torn is not None:
        lines = lines[:-1]
    records = _checked_ticks(p, lines)  # check every line first: an error prints nothing
    present = [rec["rollout"] for rec in records if rec.get("event") == "rollout"]
    if rollout is not None and rollout not in present:
        raise ConfigError(f"{p}: no rollout {rollout} in this tick log (rollouts: {_rollout_list(present)})")
    if torn is not None:
        note(warn, f"{p}:{torn.ln}: a torn last line (a crash mid-write?) skipped")
    return _print_ticks(records, rollout, tree, out)


def _checked_ticks(p: Path, lines: list) -> list[dict]:
    """The values of tick-log ``lines`` of ``p``; the first that is not a tick-log line is a ConfigError."""
    nodes: list[dict] | None = None
    for line in lines:
        if line.error is not None:
            raise ConfigError(f"{p}:{line.ln}: {line.error} (is this a bedtask tick log?)")
        problem = _tick_problem(line.value, nodes)
        if problem is not None:
            raise ConfigError(f"{p}:{line.ln}: not a bedtask tick-log line: {problem}")
        if line.value.get("event") == "rollout":
            nodes = line.value["nodes"]
    return [line.value for line in lines]


def _print_ticks(records: list[dict], rollout: int | None, tree: bool, out: TextIO) -> int:
    """Print checked tick-log ``records`` (those of ``rollout``, or all); returns the number of ticks shown."""
    status: list[str] = []
    nodes: list[dict] = []
    current = None
    shown = 0
    marks = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}
    if (getattr(out, "encoding", None) or "").lower().replace("-", "") not in ("utf8",):
        marks = {"SUCCESS": "+", "FAILURE": "x", "RUNNING": "*", "INVALID": "-"}
    for rec in records:
        if rec.get("event") == "rollout":
            current = rec["rollout"]
            nodes = rec["nodes"]
            status = ["INVALID"] * len(nodes)
            if rollout is None or current == rollout:
                print(f"== rollout {current} (seed {rec.get('seed')})", file=out)
            continue
        if rollout is not None and current != rollout:
            continue
        if rec.get("event") == "end":
            print(f"== rollout {rec['rollout']} ended {rec['status']} after {rec['ticks']} ticks", file=out)
            continue
        shown += 1
        for i, old, new, fb in rec["changes"]:
            status[i] = new
            msg = f"  [{fb}]" if fb else ""
            again = " (again)" if old == new else ""
            print(f"tick {rec['tick']:6d}  robot time {rec['robot_time']:8.1f} s  {nodes[i]['name']}: {old} -> {new}"
                  f"{again}{msg}", file=out)
        if tree:
            _print_tree(nodes, status, marks, out)
    return shown


def _print_tree(nodes: list[dict], status: list[str], marks: dict[str, str], out: TextIO) -> None:
    depth = {}
    for n in nodes:
        depth[n["i"]] = 0 if n["parent"] is None else depth[n["parent"]] + 1
        print(f"    {'    ' * depth[n['i']]}{marks.get(status[n['i']], '?')} {n['name']}", file=out)
