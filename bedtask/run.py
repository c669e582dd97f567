"""A task run: driver + strategy + tree from a task file, ticked rollout after rollout, logged and summarised.

:func:`run_task` is what ``bedtask run`` calls:

1. resolve the run options (the file's ``run:`` section, then command-line overrides);
2. build the driver (:func:`bedtask.registry.make_driver`; simulated drivers get
   ``blanket=``), the pick-point strategy and the tree, and ``setup`` the tree
   with them;
3. for each rollout ``r``: clear the task's blackboard keys, ``driver.reset(seed=seed + r,
   side=bottom)``, ``strategy.reset(seed + r)``, then tick the tree until it
   ends (or ``max_ticks``, or ``max_wall`` wall seconds), logging every status
   transition; a tick is padded to the tick period (:func:`tick_periods`);
4. append the rollout's record to ``results.jsonl`` (one whole line, synced to
   disk at once, so an interrupted run keeps every finished rollout), and at
   the end write the summary table (``summary.md``) and print it.

A folder that holds results is not run into again unless asked: ``existing="resume"``
(``--resume``) continues an interrupted run with the same configuration,
skipping the rollouts already recorded; ``existing="overwrite"`` (``--overwrite``)
starts again.  Every write is whole or absent: a results line is one
``os.write``, cut back off if it fails (a full disk); ``run.json`` and
``summary.md`` are replaced atomically; a failure is one :class:`OutputError`.

The output folder holds ``run.json`` (the resolved options), ``results.jsonl``,
``ticks.jsonl`` (the status transitions; ``bedtask replay`` prints them),
``summary.md`` and, with ``images``, ``images/*.png``.

Ctrl-C (SIGINT) stops the run cleanly between ticks: the running behaviour is
pre-empted (its driver action cancelled), the unfinished rollout is dropped,
and the summary of the finished ones is written.  A second Ctrl-C aborts at once.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

import py_trees
from py_trees.common import Status

from . import __version__
from .behaviours import NAMESPACE, RecordAttempt, SelectPickPoint, measure_top_coverage
from .errors import BedtaskError, ConfigError, DriverError
from .fileio import OutputError, write_atomic
from .fileio import why as _why
from .manipulator import BLANKET_PRESETS
from .media import ImageSink
from .pickpoints import make_strategy
from .registry import DRIVERS, driver_capabilities, make_driver
from .trees import RUN_FIELDS, RunSpec, TaskFile, TreeError
from .types import Side

#: Where the tree leaves the coverage at the start and at the end of a rollout.
COVERAGE_START_KEY = f"{NAMESPACE}/coverage_start"
COVERAGE_END_KEY = f"{NAMESPACE}/coverage_end"
ATTEMPTS_KEY = f"{NAMESPACE}/attempts"
FAILURE_KEY = f"{NAMESPACE}/failure"

#: Seconds a tick that waits for a pick point (a strategy answering ``pending``: a person clicking) is padded
#: to when the run's ``tick_period`` is automatic and the strategy declares no ``tick_period`` of its own.
WAIT_TICK_PERIOD = 0.05

#: What ``existing=`` may say about an output folder that already holds results.
EXISTING = ("refuse", "resume", "overwrite")


def _round(x: Any, nd: int = 6) -> Any:
    if isinstance(x, float):
        return round(x, nd) if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _round(v, nd) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_round(v, nd) for v in x]
    return x


# --------------------------------------------------------------------------- options


@dataclass
class Overrides:
    """Command-line overrides of the ``run:`` section (``None``: keep the file's value)."""

    driver: str | None = None
    strategy: str | None = None
    blanket: str | None = None
    rollouts: int | None = None
    seed: int | None = None
    out: str | None = None
    images: bool | None = None
    max_ticks: int | None = None
    tick_period: float | None = None
    max_wall: float | None = None
    #: parameters of the run's strategy (``--param KEY=VALUE``), over the file's ``strategies:`` entry
    params: dict | None = None


def source_version() -> dict:
    """The git commit of the bedtask source that runs, and whether it has uncommitted changes (``None``
    values outside a git checkout or without git): recorded in ``run.json`` so a result names its code."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": commit or None, "git_dirty": bool(dirty)}


def resolve(task: TaskFile, overrides: Overrides | None = None) -> RunSpec:
    """The run options: the file's, with ``overrides`` applied and checked.

    An overridden field loses its file line (errors then name the option, not the file).
    """
    spec = replace(task.run, lines=dict(task.run.lines))
    overrides = overrides or Overrides()
    for key, value in asdict(overrides).items():
        if value is None or key == "params":
            continue
        problem = RUN_FIELDS[key].problem(value)
        if problem:
            raise ConfigError(f"--{key.replace('_', '-')} {problem}")
        setattr(spec, key, value)
        spec.lines.pop(key, None)
    if spec.driver not in DRIVERS:
        raise _option_error(spec, "driver", str(DRIVERS.unknown(spec.driver)))
    from .pickpoints import STRATEGIES

    if spec.strategy not in STRATEGIES:
        raise _option_error(spec, "strategy", str(STRATEGIES.unknown(spec.strategy)))
    if overrides.params:
        from .trees import check_strategy

        try:
            check_strategy(spec, spec.strategy, overrides.params)
        except TreeError as exc:
            raise ConfigError(f"--param: {exc.message}") from None
        spec.strategies = {**spec.strategies,
                           spec.strategy: {**spec.strategies.get(spec.strategy, {}), **overrides.params}}
    if spec.out is None:
        spec.out = str(Path("runs") / Path(task.path).stem)
    return spec


def _option_error(spec: RunSpec, key: str, message: str) -> ConfigError:
    line = spec.line(key)
    if line is not None:
        return TreeError(message, spec.file, line)
    return ConfigError(f"--{key}: {message}")


def takes_blanket(driver: str) -> bool:
    """Whether ``driver`` declares blanket presets (takes ``blanket=``: the simulated robots)."""
    return BLANKET_PRESETS in driver_capabilities(driver)


def build_driver(spec: RunSpec):
    """The driver of ``spec``, with its parameters (and the blanket for a simulated one)."""
    params = dict(spec.drivers.get(spec.driver, {}))
    if takes_blanket(spec.driver):
        params.setdefault("blanket", spec.blanket)
    try:
        return make_driver(spec.driver, **params)
    except ConfigError as exc:
        key = "blanket" if "blanket" in str(exc) else "driver"
        raise _option_error(spec, key, str(exc)) from None


# --------------------------------------------------------------------------- output files


class LineFile:
    """A JSON-lines file appended to whole lines at a time.

    Each line is one ``os.write`` of the whole encoded line (so a killed
    process leaves no half line); a write that fails or comes up short (a
    full disk) is cut back off to the last whole line and raises
    :class:`OutputError`.  ``sync`` makes a line durable (``fsync``) before
    :meth:`write` returns.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {_why(exc)}") from None
        self.size = os.fstat(self.fd).st_size

    def write(self, obj: Any, sync: bool = False) -> None:
        data = (json.dumps(obj) + "\n").encode("utf-8")
        try:
            n = os.write(self.fd, data)
            if n != len(data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            if sync:
                os.fsync(self.fd)
        except OSError as exc:
            try:
                os.ftruncate(self.fd, self.size)
            except OSError:
                pass
            raise OutputError(f"cannot write {self.path}: {_why(exc)}") from None
        self.size += n

    def sync(self) -> None:
        try:
            os.fsync(self.fd)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {_why(exc)}") from None

    def close(self) -> None:
        if self.fd >= 0:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = -1


@dataclass
class _Line:
    """One line of a JSON-lines file: its number, byte span and value (``error`` if it is not JSON)."""

    ln: int
    start: int
    end: int  # past its newline (or the end of the file)
    value: Any = None
    error: str | None = None
    terminated: bool = True


def _read_jsonl(p: Path, what: str) -> list[_Line]:
    """The non-blank lines of JSON-lines file ``p``, each parsed or with the reason it is not a JSON line."""
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what}: {_why(exc)}") from None
    out, pos, ln = [], 0, 0
    while pos < len(data):
        ln += 1
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        raw = data[pos:end]
        if raw.strip():
            line = _Line(ln, pos, end, terminated=nl >= 0)
            try:
                line.value = json.loads(raw.decode("utf-8"))
            except UnicodeDecodeError:
                line.error = "not UTF-8 text"
            except json.JSONDecodeError:
                line.error = "not a JSON line"
            out.append(line)
        pos = end
    return out


def _torn_last(lines: list[_Line]) -> _Line | None:
    """The last line if a crash tore it (not UTF-8 or not JSON), else ``None``."""
    if lines and lines[-1].error is not None:
        return lines[-1]
    return None


def _note(warn: Callable[[str], None] | None, text: str) -> None:
    if warn is None:
        print(f"note: {text}", file=sys.stderr)
    else:
        warn(text)


# --------------------------------------------------------------------------- the tick log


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

    def __init__(self, path: Path, root: py_trees.behaviour.Behaviour) -> None:
        super().__init__(full=False)
        self.fh = LineFile(path)  # appended to: the run truncates or filters it first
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
        self.last = [n.status.name for n in self.nodes]
        self.visited = []

    def tick(self, tick: int, robot_time: float) -> None:
        """Log this tick's transitions (call after ``BehaviourTree.tick``)."""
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
            self._write({"tick": tick, "robot_time": round(robot_time, 3), "changes": changes})

    def end(self, rollout: int, status: str, ticks: int, robot_time: float) -> None:
        self.tick(ticks, robot_time)  # transitions made by a stop (pre-emption) after the last tick
        self._write({"event": "end", "rollout": rollout, "status": status, "ticks": ticks})
        self.fh.sync()

    def _write(self, obj: dict) -> None:
        self.fh.write(obj)

    def close(self) -> None:
        self.fh.close()


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


_STATUSES = ("SUCCESS", "FAILURE", "RUNNING", "INVALID")


def _tick_problem(rec: Any, nodes: list[dict] | None) -> str | None:
    """Why ``rec`` is not a tick-log line (``nodes``: the current rollout's node table), or ``None``."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not an object"
    event = rec.get("event")
    if event == "rollout":
        table = rec.get("nodes")
        if not _is_int(rec.get("rollout")) or not isinstance(table, list):
            return "a rollout line needs an integer 'rollout' and a 'nodes' list"
        for k, n in enumerate(table):
            if not (isinstance(n, dict) and n.get("i") == k and isinstance(n.get("name"), str)
                    and (n.get("parent") is None or (_is_int(n["parent"]) and 0 <= n["parent"] < k))):
                return f"node {k} of the rollout line is not {{i: {k}, name, parent (an earlier node or null)}}"
        return None
    if event == "end":
        if not (_is_int(rec.get("rollout")) and isinstance(rec.get("status"), str) and _is_int(rec.get("ticks"))):
            return "an end line needs an integer 'rollout', a 'status' and integer 'ticks'"
        return None
    if event is not None:
        return f"unknown event {event!r}"
    if nodes is None:
        if "attempts" in rec and "seed" in rec:
            return "a rollout's result, not a tick line (replay reads a run folder or its ticks.jsonl)"
        return "a tick line before any rollout line"
    if not (_is_int(rec.get("tick")) and _is_num(rec.get("robot_time")) and isinstance(rec.get("changes"), list)):
        return "a tick line needs an integer 'tick', a number 'robot_time' and a 'changes' list"
    for c in rec["changes"]:
        if not (isinstance(c, list) and len(c) == 4 and _is_int(c[0]) and 0 <= c[0] < len(nodes)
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
    lines = _read_jsonl(p, "the tick log")
    torn = _torn_last(lines)
    if torn is not None:
        lines = lines[:-1]
    nodes: list[dict] | None = None
    current = None
    for line in lines:  # check every line first: an error prints nothing
        if line.error is not None:
            raise ConfigError(f"{p}:{line.ln}: {line.error} (is this a bedtask tick log?)")
        problem = _tick_problem(line.value, nodes)
        if problem is not None:
            raise ConfigError(f"{p}:{line.ln}: not a bedtask tick-log line: {problem}")
        if line.value.get("event") == "rollout":
            nodes = line.value["nodes"]
    present = [ln.value["rollout"] for ln in lines if ln.value.get("event") == "rollout"]
    if rollout is not None and rollout not in present:
        raise ConfigError(f"{p}: no rollout {rollout} in this tick log (rollouts: {_rollout_list(present)})")
    if torn is not None:
        _note(warn, f"{p}:{torn.ln}: a torn last line (a crash mid-write?) skipped")
    status: list[str] = []
    nodes = []
    shown = 0
    marks = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}
    if (getattr(out, "encoding", None) or "").lower().replace("-", "") not in ("utf8",):
        marks = {"SUCCESS": "+", "FAILURE": "x", "RUNNING": "*", "INVALID": "-"}
    for line in lines:
        rec = line.value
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
            print(f"tick {rec['tick']:6d}  t={rec['robot_time']:8.1f}s  {nodes[i]['name']}: {old} -> {new}{again}{msg}",
                  file=out)
        if tree:
            depth = {}
            for n in nodes:
                depth[n["i"]] = 0 if n["parent"] is None else depth[n["parent"]] + 1
                print(f"    {'    ' * depth[n['i']]}{marks.get(status[n['i']], '?')} {n['name']}", file=out)
    return shown


# --------------------------------------------------------------------------- progress


class Progress:
    """The progress display: one refreshed line on a terminal, plain lines otherwise (or nothing, ``quiet``)."""

    def __init__(self, stream: TextIO | None = None, quiet: bool = False, tty: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = self.stream.isatty() if tty is None else tty
        self._last_key: tuple | None = None
        self._last_time = 0.0
        self._width = 0

    def update(self, rollout: int, total: int, side: str | None, attempt: int | None, action: str,
               eta: float | None) -> None:
        if self.quiet:
            return
        eta_s = "--" if eta is None else _hms(eta)
        where = f"{side} side" if side else "moving"
        att = f"attempt {attempt}" if attempt else "-"
        line = f"rollout {rollout + 1}/{total} | {where} | {att} | {action} | ETA {eta_s}"
        if self.tty:
            now = time.monotonic()
            if now - self._last_time < 0.1:
                return
            self._last_time = now
            try:
                cols = os.get_terminal_size(self.stream.fileno()).columns
            except (OSError, ValueError, AttributeError):
                cols = 0
            cols = cols if cols >= 40 else 120  # unknown width (e.g. a pseudo-terminal without a size)
            line = line[: max(20, cols - 1)]
            self.stream.write("\r" + line.ljust(self._width))
            self._width = len(line)
            self.stream.flush()
        else:
            key = (rollout, side, attempt, action.split(":")[0])
            if key != self._last_key:
                self._last_key = key
                self.stream.write(line + "\n")
                self.stream.flush()

    def message(self, text: str) -> None:
        """A line that stays (e.g. a rollout's result)."""
        if self.quiet:
            return
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self._width = 0
        self.stream.write(text + "\n")
        self.stream.flush()


def _hms(seconds: float) -> str:
    s = int(round(max(0.0, seconds)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


# --------------------------------------------------------------------------- summary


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


def record_problem(rec: Any) -> str | None:
    """Why ``rec`` is not a rollout record that :func:`summarise` can use, or ``None``."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not an object"
    if not _is_int(rec.get("rollout")) or not _is_int(rec.get("seed")):
        return "no integer 'rollout' and 'seed'"
    for key in ("strategy", "robot", "blanket", "status"):
        if rec.get(key) is not None and not isinstance(rec[key], str):
            return f"'{key}' is not text"
    for key in ("coverage_start", "coverage_end", "grasps", "robot_time", "wall_time", "ticks"):
        if rec.get(key) is not None and not _is_num(rec[key]):
            return f"'{key}' is not a number"
    sides = rec.get("sides", {})
    if not isinstance(sides, dict) or not all(isinstance(v, dict) for v in sides.values()):
        return "'sides' is not a mapping of side records"
    if not isinstance(rec.get("attempts", []), list):
        return "'attempts' is not a list"
    return None


def _scan_results(p: Path, warn: Callable[[str], None] | None = None) -> tuple[list[dict], list[_Line]]:
    """The records of results file ``p`` and their lines; a torn last line is reported and skipped, any other
    bad line is a ConfigError naming it."""
    lines = _read_jsonl(p, "results")
    torn = _torn_last(lines)
    if torn is not None:
        lines = lines[:-1]
        _note(warn, f"{p}:{torn.ln}: a torn last line (a crash mid-write?) skipped")
    for line in lines:
        if line.error is not None:
            raise ConfigError(f"{p}:{line.ln}: {line.error} (is this a bedtask results file?)")
        problem = record_problem(line.value)
        if problem is not None:
            raise ConfigError(f"{p}:{line.ln}: not a rollout record: {problem}")
    return [ln.value for ln in lines], lines


def results_path(path: str | Path) -> Path:
    """The ``results.jsonl`` of run folder ``path``, or ``path`` itself."""
    p = Path(path)
    return p / "results.jsonl" if p.is_dir() else p


def read_results(path: str | Path, warn: Callable[[str], None] | None = None) -> list[dict]:
    """The rollout records of a ``results.jsonl`` (or of the one in run folder ``path``).

    A torn last line (a crash in mid-write) is reported to ``warn`` (default: stderr) and skipped; a line
    elsewhere that is not UTF-8 JSON, or not a rollout record, is a ConfigError naming it (``file:line``).
    """
    p = results_path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such results file")
    return _scan_results(p, warn)[0]


# --------------------------------------------------------------------------- the run


@dataclass
class RunResult:
    """What :func:`run_task` did: the rollouts' records (with ``--resume``, those found too), the output
    folder, whether it was interrupted, and how many rollouts a resumed run found already done."""

    records: list[dict]
    out: Path
    interrupted: bool = False
    summary: str = ""
    files: dict[str, Path] = field(default_factory=dict)
    resumed: int = 0


class _Interrupt:
    """SIGINT -> a flag checked between ticks; a second SIGINT raises KeyboardInterrupt at once."""

    def __init__(self) -> None:
        self.requested = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def clear_blackboard(keys: list[str] | tuple[str, ...] = ()) -> None:
    """Remove ``keys`` and every key of the task's namespace (``/bed/...``) from py_trees' global blackboard."""
    storage = py_trees.blackboard.Blackboard.storage
    for k in list(storage):
        if k in keys or k.startswith(NAMESPACE + "/"):
            del storage[k]


def start_rollout(driver, strategy, seed: int, keys: list[str] | tuple[str, ...] = ()) -> None:
    """Begin a rollout as every run does: clear the task's blackboard ``keys``, reset the driver at the
    bottom side with ``seed`` and re-seed the strategy."""
    clear_blackboard(keys)
    driver.reset(seed=seed, side=Side.BOTTOM)
    strategy.reset(seed)


def stop_rollout(root: py_trees.behaviour.Behaviour, driver) -> None:
    """End a rollout that did not end by itself (a limit, Ctrl-C): pre-empt the tree, so that running
    behaviours cancel their driver actions, and open the gripper."""
    root.stop(Status.INVALID)
    driver.release()


def _get(key: str, default: Any = None) -> Any:
    return py_trees.blackboard.Blackboard.storage.get(key, default)


def _running_attempt(root: py_trees.behaviour.Behaviour, side: str | None) -> int | None:
    """The attempt in progress, else the last one recorded on ``side``."""
    for node in root.iterate():
        if isinstance(node, RecordAttempt) and node.status == Status.RUNNING and node.record is not None:
            return node.record.get("attempt")
    done = [a for a in (_get(ATTEMPTS_KEY) or []) if a.get("side") == side]
    return done[-1]["attempt"] if done else None


def describe(spec: RunSpec, path: str) -> str:
    """One line saying what a run will do."""
    blanket = f" ({spec.blanket} blanket)" if takes_blanket(spec.driver) else ""
    return (f"running {path}: {spec.rollouts} rollout(s) on {spec.driver}{blanket}, strategy {spec.strategy}, "
            f"seeds {spec.seed}..{spec.seed + spec.rollouts - 1} -> {spec.out}")


def tick_periods(spec: RunSpec, driver, strategy) -> tuple[float, float]:
    """``(period, waiting period)``: every tick is padded to ``period`` seconds, and a tick in which the tree
    waits for a pick point (its running node a :class:`~bedtask.behaviours.SelectPickPoint` whose strategy
    answered ``pending``: a person clicking) to ``waiting period``; 0 is no padding.

    An explicit ``tick_period`` is both.  Automatic (``None``): the driver's own ``tick_period`` attribute
    (a robot whose controller is polled at its rate; none for the simulated and the stub drivers, which run
    as fast as they compute), and for a waiting tick at least the strategy's ``tick_period`` attribute, or
    :data:`WAIT_TICK_PERIOD` if it declares none.
    """
    if spec.tick_period is not None:
        return float(spec.tick_period), float(spec.tick_period)
    base = float(getattr(driver, "tick_period", 0.0) or 0.0)
    wait = getattr(strategy, "tick_period", None)
    wait = WAIT_TICK_PERIOD if wait is None else float(wait)
    return base, max(base, wait)


def _waiting(tip) -> bool:
    return isinstance(tip, SelectPickPoint) and tip.status == Status.RUNNING


#: The run.json entries a resumed run must match, and the option that sets each (for the refusal).
CONFIG_KEYS = {
    "file_sha256": "the task file", "tree": "the tree", "driver": "--driver", "strategy": "--strategy",
    "blanket": "--blanket", "rollouts": "--rollouts", "seed": "--seed", "max_ticks": "--max-ticks",
    "max_wall": "--max-wall", "tick_period": "--tick-period", "images": "--images",
    "driver_params": "the file's drivers: entry", "strategy_params": "--param or the file's strategies: entry",
}


def _tree_digest(task: TaskFile) -> str | None:
    """A digest of the validated tree (every node's type, name, parameters, keys; sub-trees included)."""
    if task.tree is None:
        return None
    shape = [[n.type.name, n.name, n.params, n.keys, len(n.children)] for n in task.tree.walk()]
    return hashlib.sha256(json.dumps(shape, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def _file_digest(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def run_config(task: TaskFile, spec: RunSpec) -> dict:
    """What makes a run's rollouts what they are (recorded in run.json; a resumed run must match it)."""
    cfg = {
        "file": task.path, "file_sha256": _file_digest(task.path), "tree": _tree_digest(task),
        "driver": spec.driver, "strategy": spec.strategy,
        "blanket": spec.blanket if takes_blanket(spec.driver) else None,
        "rollouts": spec.rollouts, "seed": spec.seed, "max_ticks": spec.max_ticks, "max_wall": spec.max_wall,
        "tick_period": spec.tick_period, "images": spec.images,
        "driver_params": spec.drivers.get(spec.driver, {}), "strategy_params": spec.strategies.get(spec.strategy, {}),
    }
    return json.loads(json.dumps(cfg))  # as it reads back from run.json


def _config_mismatch(old: dict, new: dict) -> str | None:
    for key, option in CONFIG_KEYS.items():
        if key in old and old.get(key) != new.get(key):
            if key == "file_sha256":
                return f"the task file {new['file']} has changed since"
            if key == "tree":
                return "the tree has changed since (a sub-tree's file?)"
            return f"{option} was {json.dumps(old.get(key))}, now {json.dumps(new.get(key))}"
    return None


@dataclass
class _Prior:
    """What an output folder already holds that the run keeps, and what must change in it when the run
    starts (nothing is deleted or cut before the driver, the strategy and the tree are all set up)."""

    records: list[dict] = field(default_factory=list)
    started: str | None = None
    resumes: list[str] = field(default_factory=list)
    #: a new run (--overwrite, or a folder without results): the old results, tick log, summary and images go
    fresh: bool = True
    #: --resume: cut results.jsonl back to this many bytes (a torn last line), ending it with a newline
    results_size: int | None = None
    terminate: bool = False
    #: --resume: the rollouts whose tick-log sections stay
    ticks_kept: set[int] = field(default_factory=set)


def _prepare_out(out: Path, files: dict[str, Path], config: dict, existing: str, progress: Progress) -> _Prior:
    """Check ``existing`` against what ``out`` holds; with ``resume``, keep the whole rollouts of a run of the
    same configuration (a torn last results line is cut off, the tick log is cut back to those rollouts)."""
    if existing not in EXISTING:
        raise ValueError(f"existing must be one of {EXISTING}, got {existing!r}")
    res = files["results"]
    has_results = res.is_file() and res.stat().st_size > 0
    if existing == "refuse" and has_results:
        raise ConfigError(f"{out} already holds the results of a run: add --resume to continue it, or "
                          "--overwrite to delete them and start again")
    if existing != "resume" or not has_results:  # a new run: nothing finished is deleted unless asked
        return _Prior()
    try:
        old = json.loads(files["run"].read_text(encoding="utf-8"))
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--resume: {files['run']} cannot be read ({exc}); the results in {out} cannot be "
                          "matched to a configuration (--overwrite starts again)") from None
    why = _config_mismatch(old, config)
    if why is not None:
        raise ConfigError(f"--resume: {out} holds a run of another configuration: {why}; resume with the same "
                          "options, or start again with --overwrite")
    records, lines = _scan_results(res, warn=progress.message)
    seen: set[int] = set()
    for rec, line in zip(records, lines, strict=True):
        r = rec["rollout"]
        if not 0 <= r < config["rollouts"] or rec["seed"] != config["seed"] + r or r in seen:
            raise ConfigError(f"{res}:{line.ln}: rollout {r} with seed {rec['seed']} does not belong to this run "
                              f"(rollouts 0..{config['rollouts'] - 1}, seeds from {config['seed']}, each once)")
        seen.add(r)
    good = lines[-1].end if lines else 0
    return _Prior(records, old.get("started"), list(old.get("resumed") or []), fresh=False, results_size=good,
                  terminate=bool(lines) and not lines[-1].terminated, ticks_kept=seen)


def _start_out(out: Path, files: dict[str, Path], prior: _Prior) -> None:
    """Make the output folder what the run starts from (see :class:`_Prior`): called once everything is set up."""
    res = files["results"]
    try:
        if prior.fresh:
            for key in ("results", "ticks", "summary"):
                files[key].unlink(missing_ok=True)
            if (out / "images").is_dir():
                shutil.rmtree(out / "images")
            return
        if res.stat().st_size != prior.results_size:
            os.truncate(res, prior.results_size)  # the torn last line
        if prior.terminate:
            with res.open("ab") as fh:
                fh.write(b"\n")
    except OSError as exc:
        raise OutputError(f"cannot prepare {out}: {_why(exc)}") from None
    _keep_ticks(files["ticks"], prior.ticks_kept)


def _keep_ticks(path: Path, done: set[int]) -> None:
    """Cut the tick log back to the sections of the rollouts in ``done`` that ended (each once)."""
    if not path.is_file():
        return
    lines = _read_jsonl(path, "the tick log")
    data = path.read_bytes()
    kept: list[bytes] = []
    section: list[bytes] | None = None
    current, have = None, set()
    for line in lines:
        rec = line.value if line.error is None else None
        if not isinstance(rec, dict):
            continue
        raw = data[line.start:line.end]
        raw = raw if raw.endswith(b"\n") else raw + b"\n"
        if rec.get("event") == "rollout":
            current = rec.get("rollout")
            section = [raw] if current in done and current not in have else None
        elif section is not None:
            section.append(raw)
            if rec.get("event") == "end":
                if rec.get("status") != "interrupted":
                    kept += section
                    have.add(current)
                section = None
    text = b"".join(kept).decode("utf-8")
    write_atomic(path, text)


def run_task(task: TaskFile, spec: RunSpec, progress: Progress | None = None, driver=None,
             on_rollout: Callable[[dict], None] | None = None, existing: str = "refuse") -> RunResult:
    """Run ``spec.rollouts`` rollouts of ``task``'s tree; see the module docstring.

    ``driver`` may be given (already built) instead of being built from ``spec``.  ``existing`` says what
    to do with an output folder that holds results: ``refuse`` (a ConfigError), ``resume`` (keep the
    rollouts recorded there, refusing another configuration, and run the rest), ``overwrite`` (delete them).
    Raises :class:`~bedtask.errors.ConfigError` for bad options, :class:`OutputError` when an output file
    cannot be written, and :class:`~bedtask.errors.DriverError` if the driver fails outside an action
    (e.g. a reset); finished rollouts are on disk either way.
    """
    progress = progress or Progress(quiet=True)
    out = Path(spec.out)
    files = {"run": out / "run.json", "results": out / "results.jsonl", "ticks": out / "ticks.jsonl",
             "summary": out / "summary.md"}
    config = run_config(task, spec)
    # refuse (or check a resumed run) before the driver is built
    prior = _prepare_out(out, files, config, existing, progress) if out.is_dir() else _Prior()
    own_driver = driver is None
    driver = driver or build_driver(spec)  # a bad driver or blanket name fails before anything is written
    progress.message(describe(spec, task.path))
    try:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create output folder {out}: {_why(exc)}") from None
        return _run(task, spec, progress, driver, out, files, config, prior, on_rollout)
    finally:
        if own_driver:
            driver.close()


def _run(task, spec, progress, driver, out, files, config, prior: _Prior, on_rollout) -> RunResult:
    strategy_params = spec.strategies.get(spec.strategy, {})
    try:
        strategy = make_strategy(spec.strategy, strategy_params, bed=driver.bed,
                                 robot_reach=driver.reach_beyond_centre)
    except ConfigError as exc:
        raise _option_error(spec, "strategy", str(exc)) from None
    root = task.build()
    tree = py_trees.trees.BehaviourTree(root)
    images = ImageSink(out / "images") if spec.images else None
    tree.setup(driver=driver, strategy=strategy, images=images)
    _start_out(out, files, prior)  # the run can start: only now is anything deleted or cut
    blanket = spec.blanket if takes_blanket(spec.driver) else None
    period, wait_period = tick_periods(spec, driver, strategy)
    done = {rec["rollout"] for rec in prior.records}
    if done:
        progress.message(f"resuming: {len(done)} of {spec.rollouts} rollout(s) already in {files['results']}")
    now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    write_atomic(files["run"], json.dumps({
        **config, "robot": driver.name, "tick_periods_s": {"every": period, "waiting": wait_period},
        "bedtask_version": __version__, "py_trees_version": py_trees.version.__version__,
        "started": prior.started or now, "resumed": [*prior.resumes, now] if prior.started else [],
        "argv": sys.argv, **source_version(),
    }, indent=2) + "\n")
    wiring_keys = list(task.wiring())
    records: list[dict] = []
    interrupted = False
    results = LineFile(files["results"])
    try:
        log = TickLog(files["ticks"], root)
    except OutputError:
        results.close()
        raise
    tree.visitors.append(log)
    walls: list[float] = []
    try:
        with _Interrupt() as stop:
            for r in range(spec.rollouts):
                if r in done:
                    continue
                if stop.requested:
                    interrupted = True
                    break
                seed = spec.seed + r
                if images is not None:
                    images.prefix = f"r{r:03d}"
                progress.update(r, spec.rollouts, None, None, "resetting (tossing the blanket)",
                                _eta(walls, spec.rollouts - len(done), len(walls), 0.0))
                wall0 = time.perf_counter()
                start_rollout(driver, strategy, seed, wiring_keys)
                log.start(r, seed)
                ticks, status = 0, "running"
                while True:
                    if stop.requested:
                        stop_rollout(root, driver)
                        interrupted = True
                        break
                    t_tick = time.monotonic()
                    tree.tick()
                    ticks += 1
                    log.tick(ticks, driver.robot_time)
                    tip = tree.tip()
                    action = f"{tip.name}: {tip.feedback_message}" if tip is not None else ""
                    side = driver.side.value if driver.side is not None else None
                    progress.update(r, spec.rollouts, side, _running_attempt(root, side), action,
                                    _eta(walls, spec.rollouts - len(done), len(walls),
                                         time.perf_counter() - wall0))
                    if root.status in (Status.SUCCESS, Status.FAILURE):
                        status = root.status.name.lower()
                        break
                    limit = ("max_ticks" if ticks >= spec.max_ticks else
                             "max_wall" if spec.max_wall is not None and time.perf_counter() - wall0 >= spec.max_wall
                             else None)
                    if limit is not None:
                        stop_rollout(root, driver)
                        status = limit
                        break
                    pad = wait_period if _waiting(tip) else period
                    if pad > 0:
                        rest = pad - (time.monotonic() - t_tick)
                        if rest > 0:
                            time.sleep(rest)
                log.end(r, "interrupted" if interrupted else status, ticks, driver.robot_time)
                if interrupted:
                    break
                wall = time.perf_counter() - wall0
                walls.append(wall)
                record = _record(r, seed, spec, driver, strategy, blanket, status, ticks, wall)
                results.write(record, sync=True)
                records.append(record)
                progress.message(_rollout_line(record, spec.rollouts))
                if on_rollout is not None:
                    on_rollout(record)
    except KeyboardInterrupt:
        interrupted = True
        _stop(root, driver)
    except OutputError as exc:
        _stop(root, driver)
        kept = len(prior.records) + len(records)
        raise OutputError(f"{exc}; the run stopped, {kept} finished rollout(s) kept in {files['results']} "
                          "(continue with --resume)") from None
    finally:
        results.close()
        log.close()
        tree.shutdown()
        close = getattr(strategy, "close", None)  # e.g. the human strategy's click server
        if callable(close):
            try:
                close()
            except Exception:  # noqa: BLE001 - closing must not hide how the run ended
                pass
    everything = sorted(prior.records + records, key=lambda rec: rec["rollout"])
    title = f"{Path(task.path).name}: {len(everything)} rollout(s)" + (" (interrupted)" if interrupted else "")
    summary = format_summary(summarise(everything), title)
    write_atomic(files["summary"], summary)
    return RunResult(everything, out, interrupted, summary, files, resumed=len(done))


def _stop(root, driver) -> None:
    """:func:`stop_rollout`, as far as that still works (after a crash or a second Ctrl-C)."""
    try:
        stop_rollout(root, driver)
    except (BedtaskError, RuntimeError):
        pass


def _eta(walls: list[float], total: int, r: int, elapsed: float) -> float | None:
    if not walls:
        return None
    mean = sum(walls) / len(walls)
    return max(0.0, mean - elapsed) + mean * (total - r - 1)


def _record(r: int, seed: int, spec: RunSpec, driver, strategy, blanket, status: str, ticks: int,
            wall: float) -> dict:
    attempts = list(_get(ATTEMPTS_KEY) or [])
    cov_start = _get(COVERAGE_START_KEY)
    cov_end = _get(COVERAGE_END_KEY)
    end_by = "tree"
    if cov_end is None:  # the tree ended before its final measurement: measure now, and say so
        try:
            cov_end = round(float(measure_top_coverage(driver)[1].coverage), 6)
            end_by = "runner"
        except (DriverError, ValueError):
            cov_end, end_by = None, None
    sides: dict[str, dict] = {}
    for a in attempts:
        s = sides.setdefault(a["side"] or "none", {"attempts": 0, "grasps": 0, "covered": False})
        s["attempts"] += 1
        s["grasps"] += int(bool(a.get("grasp_started")))
        s["covered"] = s["covered"] or bool(a.get("covered"))
    failure = _get(FAILURE_KEY) if status != "success" else None
    rec = {
        "rollout": r, "seed": seed, "robot": driver.name, "driver": spec.driver, "strategy": strategy.name,
        "blanket": blanket, "status": status,
        "coverage_start": cov_start, "coverage_end": cov_end,
        "coverage_gain": None if cov_start is None or cov_end is None else cov_end - cov_start,
        "coverage_measure": "top-down image (bedtask.coverage.image_coverage)", "coverage_end_by": end_by,
        "grasps": sum(1 for a in attempts if a.get("grasp_started")), "attempts_total": len(attempts),
        "sides": sides, "attempts": attempts,
        "robot_time": driver.robot_time, "wall_time": wall, "ticks": ticks,
    }
    if failure:
        rec["failure"] = failure
    return _round(rec)


def _rollout_line(rec: dict, total: int) -> str:
    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f}%"
    sides = ", ".join(f"{k} {'covered' if v['covered'] else 'given up'} in {v['attempts']}"
                      for k, v in rec["sides"].items())
    return (f"rollout {rec['rollout'] + 1}/{total} (seed {rec['seed']}): coverage {pct(rec['coverage_start'])} -> "
            f"{pct(rec['coverage_end'])}, {rec['grasps']} grasps ({sides}), {rec['status']}, "
            f"robot {rec['robot_time']:.0f} s, wall {rec['wall_time']:.1f} s")
