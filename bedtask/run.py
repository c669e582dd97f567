"""A task run: driver + strategy + tree from a task file, ticked rollout after rollout, logged and summarised.

:func:`run_task` is what ``bedtask run`` calls:

1. resolve the run options (the file's ``run:`` section, then command-line overrides);
2. build the driver (:func:`bedtask.registry.make_driver`; simulated drivers get
   ``blanket=``), the pick-point strategy and the tree, and ``setup`` the tree
   with them;
3. for each rollout ``r``: clear the task's blackboard keys, ``driver.reset(seed=seed + r,
   side=bottom)``, ``strategy.reset(seed + r)``, then tick the tree until it
   ends (or ``max_ticks``), logging every status transition;
4. append the rollout's record to ``results.jsonl`` (flushed at once, so an
   interrupted run keeps every finished rollout), and at the end write the
   summary table (``summary.md``) and print it.

The output folder holds ``run.json`` (the resolved options), ``results.jsonl``,
``ticks.jsonl`` (the status transitions; ``bedtask replay`` prints them),
``summary.md`` and, with ``images``, ``images/*.png``.

Ctrl-C (SIGINT) stops the run cleanly between ticks: the running behaviour is
pre-empted (its driver action cancelled), the unfinished rollout is dropped,
and the summary of the finished ones is written.  A second Ctrl-C aborts at once.
"""

from __future__ import annotations

import json
import math
import os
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
from .behaviours import NAMESPACE, RecordAttempt, measure_top_coverage
from .errors import BedtaskError, ConfigError, DriverError
from .media import ImageSink
from .pickpoints import make_strategy
from .registry import DRIVERS, make_driver
from .trees import RUN_FIELDS, RunSpec, TaskFile, TreeError
from .types import Side

#: Where the tree leaves the coverage at the start and at the end of a rollout.
COVERAGE_START_KEY = f"{NAMESPACE}/coverage_start"
COVERAGE_END_KEY = f"{NAMESPACE}/coverage_end"
ATTEMPTS_KEY = f"{NAMESPACE}/attempts"
FAILURE_KEY = f"{NAMESPACE}/failure"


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


def is_sim(driver: str) -> bool:
    """Whether ``driver`` is a simulated one (takes ``blanket=``)."""
    return driver.startswith("sim-")


def build_driver(spec: RunSpec):
    """The driver of ``spec``, with its parameters (and the blanket for a simulated one)."""
    params = dict(spec.drivers.get(spec.driver, {}))
    if is_sim(spec.driver):
        params.setdefault("blanket", spec.blanket)
    try:
        return make_driver(spec.driver, **params)
    except ConfigError as exc:
        key = "blanket" if "blanket" in str(exc) else "driver"
        raise _option_error(spec, key, str(exc)) from None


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
        self.fh = path.open("w", encoding="utf-8")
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

    def _write(self, obj: dict) -> None:
        self.fh.write(json.dumps(obj) + "\n")

    def close(self) -> None:
        self.fh.close()


def replay(path: str | Path, rollout: int | None = None, tree: bool = False, out: TextIO | None = None) -> int:
    """Print a ``ticks.jsonl`` (or the one in run folder ``path``) as text; returns the number of ticks shown.

    With ``tree``, the whole tree with each node's status is drawn after every tick that changed something.
    """
    out = out or sys.stdout
    p = Path(path)
    if p.is_dir():
        p = p / "ticks.jsonl"
    if not p.is_file():
        raise ConfigError(f"{p}: no such tick log (run `bedtask run` first)")
    nodes: list[dict] = []
    status: list[str] = []
    shown, current = 0, None
    marks = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}
    if (out.encoding or "").lower().replace("-", "") not in ("utf8",):
        marks = {"SUCCESS": "+", "FAILURE": "x", "RUNNING": "*", "INVALID": "-"}
    for ln, line in enumerate(p.open(encoding="utf-8"), 1):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            raise ConfigError(f"{p}:{ln}: not a JSON line (is this a bedtask tick log?)") from None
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


def read_results(path: str | Path) -> list[dict]:
    """The rollout records of a ``results.jsonl`` (or of the one in run folder ``path``)."""
    p = Path(path)
    if p.is_dir():
        p = p / "results.jsonl"
    if not p.is_file():
        raise ConfigError(f"{p}: no such results file")
    out = []
    for ln, line in enumerate(p.open(encoding="utf-8"), 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            raise ConfigError(f"{p}:{ln}: not a JSON line (truncated by a crash?)") from None
    return out


# --------------------------------------------------------------------------- the run


@dataclass
class RunResult:
    """What :func:`run_task` did: the finished rollouts' records, the output folder, whether it was interrupted."""

    records: list[dict]
    out: Path
    interrupted: bool = False
    summary: str = ""
    files: dict[str, Path] = field(default_factory=dict)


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


def _clear_blackboard(keys: list[str]) -> None:
    storage = py_trees.blackboard.Blackboard.storage
    for k in list(storage):
        if k in keys or k.startswith(NAMESPACE + "/"):
            del storage[k]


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
    blanket = f" ({spec.blanket} blanket)" if is_sim(spec.driver) else ""
    return (f"running {path}: {spec.rollouts} rollout(s) on {spec.driver}{blanket}, strategy {spec.strategy}, "
            f"seeds {spec.seed}..{spec.seed + spec.rollouts - 1} -> {spec.out}")


def run_task(task: TaskFile, spec: RunSpec, progress: Progress | None = None, driver=None,
             on_rollout: Callable[[dict], None] | None = None) -> RunResult:
    """Run ``spec.rollouts`` rollouts of ``task``'s tree; see the module docstring.

    ``driver`` may be given (already built) instead of being built from ``spec``.
    Raises :class:`~bedtask.errors.ConfigError` for bad options and
    :class:`~bedtask.errors.DriverError` if the driver fails outside an action
    (e.g. a reset); finished rollouts are on disk either way.
    """
    progress = progress or Progress(quiet=True)
    out = Path(spec.out)
    own_driver = driver is None
    driver = driver or build_driver(spec)  # a bad driver or blanket name fails before anything is written
    progress.message(describe(spec, task.path))
    try:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create output folder {out}: {exc.strerror}") from None
        return _run(task, spec, progress, driver, out, on_rollout)
    finally:
        if own_driver:
            driver.close()


def _run(task, spec, progress, driver, out, on_rollout) -> RunResult:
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
    blanket = spec.blanket if is_sim(spec.driver) else None
    files = {"run": out / "run.json", "results": out / "results.jsonl", "ticks": out / "ticks.jsonl",
             "summary": out / "summary.md"}
    if files["results"].exists():
        progress.message(f"note: overwriting the results in {out}")
    files["run"].write_text(json.dumps({
        "file": task.path, "driver": spec.driver, "robot": driver.name, "strategy": spec.strategy,
        "blanket": blanket, "rollouts": spec.rollouts, "seed": spec.seed, "max_ticks": spec.max_ticks,
        "images": spec.images, "driver_params": spec.drivers.get(spec.driver, {}),
        "strategy_params": strategy_params, "bedtask_version": __version__,
        "py_trees_version": py_trees.version.__version__,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "argv": sys.argv, **source_version(),
    }, indent=2) + "\n")
    wiring_keys = list(task.wiring())
    records: list[dict] = []
    interrupted = False
    log = TickLog(files["ticks"], root)
    tree.visitors.append(log)
    results = files["results"].open("w", encoding="utf-8")
    walls: list[float] = []
    try:
        with _Interrupt() as stop:
            for r in range(spec.rollouts):
                if stop.requested:
                    interrupted = True
                    break
                seed = spec.seed + r
                if images is not None:
                    images.prefix = f"r{r:03d}"
                _clear_blackboard(wiring_keys)
                progress.update(r, spec.rollouts, None, None, "resetting (tossing the blanket)",
                                _eta(walls, spec.rollouts, r, 0.0))
                wall0 = time.perf_counter()
                driver.reset(seed=seed, side=Side.BOTTOM)
                strategy.reset(seed)
                log.start(r, seed)
                ticks, status = 0, "running"
                while True:
                    if stop.requested:
                        root.stop(Status.INVALID)  # pre-empt: running behaviours cancel their driver actions
                        driver.release()
                        interrupted = True
                        break
                    tree.tick()
                    ticks += 1
                    log.tick(ticks, driver.robot_time)
                    tip = tree.tip()
                    action = f"{tip.name}: {tip.feedback_message}" if tip is not None else ""
                    side = driver.side.value if driver.side is not None else None
                    progress.update(r, spec.rollouts, side, _running_attempt(root, side), action,
                                    _eta(walls, spec.rollouts, r, time.perf_counter() - wall0))
                    if root.status in (Status.SUCCESS, Status.FAILURE):
                        status = root.status.name.lower()
                        break
                    if ticks >= spec.max_ticks:
                        root.stop(Status.INVALID)
                        driver.release()
                        status = "max_ticks"
                        break
                log.end(r, "interrupted" if interrupted else status, ticks, driver.robot_time)
                if interrupted:
                    break
                wall = time.perf_counter() - wall0
                walls.append(wall)
                record = _record(r, seed, spec, driver, strategy, blanket, status, ticks, wall)
                records.append(record)
                results.write(json.dumps(record) + "\n")
                results.flush()
                os.fsync(results.fileno())
                progress.message(_rollout_line(record, spec.rollouts))
                if on_rollout is not None:
                    on_rollout(record)
    except KeyboardInterrupt:
        interrupted = True
        try:
            root.stop(Status.INVALID)
            driver.release()
        except (BedtaskError, RuntimeError):
            pass
    finally:
        results.close()
        log.close()
        tree.shutdown()
    title = f"{Path(task.path).name}: {len(records)} rollout(s)" + (" (interrupted)" if interrupted else "")
    summary = format_summary(summarise(records), title)
    files["summary"].write_text(summary)
    return RunResult(records, out, interrupted, summary, files)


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
