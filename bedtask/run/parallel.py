"""Rollouts (and collection episodes) in worker processes, on Ray.

:class:`Engine` is a local Ray on this machine (``workers`` processes; ``bedtask run --workers N``) or a
Ray cluster it joins (``address``; ``--ray-address``).  Each rollout is a task: a worker builds the driver,
the strategy and the tree once per run, and keeps them for the next rollout it is given.  The run writes
every finished rollout itself, in rollout order, so ``results.jsonl`` holds the same bytes whatever the
number of workers and whatever order they finish in (the rows hold no wall time: ``timing.jsonl`` does).

A worker that dies (killed, out of memory, its node lost) takes only its task with it: Ray runs the task
again on another worker, up to ``max_retries`` times, and since the run writes a rollout only when it has
its whole result, nothing is lost or written twice.  A rollout that fails with an error (a bad model
file, a driver fault outside an action) is not retried: it fails the run as it would without workers.

Tasks are given to Ray a bounded window at a time (:class:`Ordered`: a few per worker), so a run of a
million rollouts holds no more than one of ten, its first row comes as soon as a worker has it, and Ctrl-C
has only the window to stop.

Joining a cluster (``address``) gives up after ``connect_timeout`` seconds (default 30, or the environment
variable ``BEDTASK_RAY_CONNECT_TIMEOUT``) with one line.  A local Ray goes with the process that started it:
its session folder is a temporary folder of the engine's own, and a small warden process (no Ray in it) stops
what is left of that Ray and removes the folder when the engine closes or its process dies, even by SIGKILL.

The workers need bedtask, and the files a run names (models, task files), at the same paths; they run in
the command's working directory where it exists on their node.
"""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import BedtaskError, ConfigError
from ..fileio import OutputError

#: What to install when Ray is missing.
RAY_MISSING = "Ray is not installed: pip install 'bedtask[dist]' (or bash scripts/setup.sh)"
#: The environment variable that bounds joining a Ray cluster (seconds), and its default.
CONNECT_TIMEOUT_ENV, CONNECT_TIMEOUT = "BEDTASK_RAY_CONNECT_TIMEOUT", 30.0
#: How the session folders of local engines are named (in $RAY_TMPDIR, else the temporary folder).
SESSION_PREFIX = "bedtask-ray-"


class WorkerLost(BedtaskError):
    """A task's worker died more often than the engine retries (one line: which task, how often)."""


def _ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_MISSING) from None
    return ray


def cores() -> int:
    """The CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _check_workers(workers, option: str = "--workers") -> None:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"{option} must be a whole number of at least 1, got {workers!r}")


def local_workers(workers: int | None, note: Callable[[str], None] | None = None, option: str = "--workers"
                  ) -> int | None:
    """A requested number of local workers, checked the same way for every command (``run``, ``collect``,
    ``reproduce``): ``None`` (not given) stays ``None``; a whole number of at least 1, else a ConfigError;
    more than this machine's :func:`cores` is capped at them, with a note given to ``note``."""
    if workers is None:
        return None
    _check_workers(workers, option)
    n = cores()
    if workers > n:
        if note is not None:
            note(f"note: {option} {workers}: capped at {n}, the cores of this machine")
        return n
    return workers


@dataclass
class Engine:
    """Where tasks run: a local Ray of ``workers`` processes (default: one per core), or the Ray cluster at
    ``address`` (``"auto"``: the one this machine belongs to).  A context manager: Ray starts on entry (or
    at the first task) and a local Ray stops on exit; a cluster is left running."""

    workers: int | None = None
    address: str | None = None
    #: how often a task whose worker died is run again
    max_retries: int = 3
    #: a local Ray's session folder (default: a temporary folder of its own, removed at close)
    temp_dir: str | None = None
    #: how long joining the cluster at ``address`` may take, in seconds (default: $BEDTASK_RAY_CONNECT_TIMEOUT,
    #: else 30)
    connect_timeout: float | None = None
    #: tasks in flight per CPU slot (:meth:`ordered`'s window)
    ahead: int = 2
    _started: bool = field(default=False, repr=False)
    _own_temp: bool = field(default=False, repr=False)
    _warden: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.workers is not None:
            _check_workers(self.workers)
        if self.connect_timeout is not None and not _positive(self.connect_timeout):
            raise ConfigError(f"connect_timeout must be a number of seconds > 0, got {self.connect_timeout!r}")
        if self.workers is not None and self.address is not None:
            raise ConfigError("--workers starts a local Ray; with --ray-address the cluster's workers are used "
                              "(give one of them)")

    def __enter__(self) -> Engine:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start a local Ray, or connect to the cluster."""
        if "ray" in sys.modules and _ray().is_initialized():
            return
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        os.environ.setdefault("MUJOCO_GL", "egl")  # the workers inherit it (headless rendering)
        quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
        if self.address is not None:
            self._join(quiet)
        else:
            self._start_local(_ray(), quiet)
        self._started = True

    def _join(self, quiet: dict) -> None:
        """Join the cluster at ``address`` within the connect timeout: first a plain TCP connection to its
        head's port (nothing there: one line at once), then Ray's own connection with its waits for the GCS
        bounded by the time left (Ray's ``RAY_gcs_*`` settings, unless set already; the C++ ones apply when Ray
        is first imported here, as in ``bedtask``)."""
        timeout = self._connect_timeout()
        t0 = time.monotonic()
        head = _host_port(self.address)
        if head is not None:
            try:
                socket.create_connection(head, timeout=timeout).close()
            except OSError as exc:
                why = "no answer" if isinstance(exc, TimeoutError) else exc.strerror or type(exc).__name__
                raise ConfigError(f"cannot join the Ray cluster at {self.address}: nothing answers at "
                                  f"{head[0]}:{head[1]} ({why}; waited at most {timeout:g} s, see "
                                  f"{CONNECT_TIMEOUT_ENV})") from None
        left = max(1.0, timeout - (time.monotonic() - t0))
        rpc = max(1, min(5, int(left // 6)))  # each of Ray's two connection waits, then the cluster id's
        knobs = {"RAY_gcs_server_port_wait_time_s": "1", "RAY_gcs_rpc_server_connect_timeout_s": str(rpc),
                 "RAY_py_gcs_connect_timeout_s": str(max(1, int(left) - 2 * rpc - 1))}
        knobs = {k: v for k, v in knobs.items() if k not in os.environ}
        os.environ.update(knobs)  # before Ray is imported: its C++ side reads them then
        try:
            ray = _ray()
            ray.init(address=self.address, **quiet)
        except (ConnectionError, RuntimeError) as exc:
            if ray.is_initialized():
                ray.shutdown()
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ConfigError(f"cannot join the Ray cluster at {self.address}: {first} (waited at most {timeout:g} "
                              f"s, see {CONNECT_TIMEOUT_ENV}; a cluster with token authentication needs "
                              "RAY_AUTH_MODE=token and its token in RAY_AUTH_TOKEN or RAY_AUTH_TOKEN_PATH)") from None
        finally:
            for k in knobs:
                os.environ.pop(k, None)

    def _connect_timeout(self) -> float:
        if self.connect_timeout is not None:
            return float(self.connect_timeout)
        text = os.environ.get(CONNECT_TIMEOUT_ENV)
        if text is None:
            return CONNECT_TIMEOUT
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not _positive(value):
            raise ConfigError(f"{CONNECT_TIMEOUT_ENV} must be a number of seconds > 0, got {text!r}")
        return value

    def _start_local(self, ray, quiet: dict) -> None:
        """A local Ray in a session folder of this engine's (unless ``temp_dir`` is given), watched by a warden
        that stops what is left of it and removes the folder when this process closes the engine or dies."""
        self._own_temp = self.temp_dir is None
        if self._own_temp:
            self.temp_dir = _session_folder()
        self._warden = _Warden(self.temp_dir if self._own_temp else None)
        try:
            ray.init(address="local", num_cpus=self.workers or cores(), _temp_dir=self.temp_dir,
                     object_store_memory=256 * 1024 * 1024, **quiet)
        except BaseException:
            self._stop_warden()
            raise
        self._warden.watch()

    def _stop_warden(self) -> None:
        if self._warden is not None:
            self._warden.close()
            self._warden = None

    def close(self) -> None:
        """Stop a local Ray (and remove its session folder, if the engine made it), or leave the cluster."""
        if self._started:
            _ray().shutdown()
            self._started = False
        self._stop_warden()
        if self._own_temp:
            self.temp_dir, self._own_temp = None, False  # removed: a later start makes another

    @property
    def size(self) -> int:
        """The CPU slots tasks run on (a local Ray's workers, or the cluster's CPUs)."""
        if self.address is None:
            return self.workers or cores()
        self.start()
        return int(_ray().cluster_resources().get("CPU", 1))

    def describe(self) -> str:
        where = f"the Ray cluster at {self.address}" if self.address else "a local Ray"
        return f"{self.size} worker(s) on {where}"

    # -- tasks -------------------------------------------------------------
    def job(self, fn: Callable, shared: Any) -> Job:
        """``fn`` as a Ray task with ``shared`` as its first argument (sent to Ray once): a :class:`Job`."""
        self.start()
        return Job(fn, shared, self.max_retries)

    def window(self) -> int:
        """How many tasks :meth:`ordered` keeps in flight: ``ahead`` per CPU slot."""
        return max(2, self.ahead * self.size)

    def ordered(self, fn: Callable, shared: Any, items: Iterable, window: int | None = None) -> Ordered:
        """Run ``fn(shared, item)`` for every item as a task (``shared`` is sent once), at most ``window`` (default
        :meth:`window`) submitted and not yet taken at a time; an :class:`Ordered` that yields ``(item, result)``
        in the items' order.  ``items`` may be an iterator, even an endless one: it is read as tasks are due."""
        return self.job(fn, shared).ordered(items, window or self.window())

    def run(self, run, task, spec) -> None:
        """The rollouts of ``run`` (a :class:`~bedtask.run.runner._Rollouts`) not done yet, as tasks; each
        finished one recorded in order.  Ctrl-C cancels the rest and keeps every finished one."""
        from .runner import _Interrupt

        spec = replace(spec, out=str(Path(spec.out).resolve()))
        todo = (r for r in range(spec.rollouts) if r not in run.done)  # read as the window moves on
        left = spec.rollouts - sum(1 for r in run.done if 0 <= r < spec.rollouts)
        shared = {"run": uuid.uuid4().hex, "task": task, "spec": spec, "cwd": os.getcwd()}
        t0, total, before = time.perf_counter(), spec.rollouts, len(run.done)
        tasks = self.ordered(rollout_task, shared, todo)
        run.progress.message(f"{left} rollout(s) on {self.describe()}")
        show = _Show(run.progress, total, before, t0)
        show(0, left)
        output_failed = False
        try:
            with _Interrupt() as stop:
                for _r, (row, timing, ticks) in tasks.results(lambda: stop.requested):
                    run.keep(row, timing, ticks)
                    show(run.kept, left - run.kept)
                    if run.fault is not None:  # the robot faulted: that row is written, the run stops
                        break
                if stop.requested:
                    run.interrupted = True
        except KeyboardInterrupt:
            run.interrupted = True
        except OutputError as exc:
            output_failed = True
            kept = len(run.prior.records) + run.kept
            raise OutputError(f"{exc}; the run stopped, {kept} finished rollout(s) kept in {run.files['results']} "
                              "(continue with --resume)") from None
        finally:
            tasks.cancel()
            if not output_failed and run.fault is None:  # finished after a gap (Ctrl-C, a failed rollout): kept
                for _r, (row, timing, ticks) in tasks.leftovers():
                    run.keep(row, timing, ticks)


class _Show:
    """The progress display over all workers: rollouts done, running, rate and ETA."""

    def __init__(self, progress, total: int, before: int, t0: float) -> None:
        self.progress, self.total, self.before, self.t0 = progress, total, before, t0

    def __call__(self, done: int, running: int) -> None:
        elapsed = time.perf_counter() - self.t0
        left = self.total - self.before - done
        eta = elapsed / done * left if done else None
        self.progress.update(min(self.before + done, self.total - 1), self.total, None, None,
                             f"{running} rollout(s) to go", eta, done=self.before + done)


class Job:
    """A function run as Ray tasks, each ``fn(shared, item)``, with ``shared`` sent to Ray once."""

    def __init__(self, fn: Callable, shared: Any, retries: int) -> None:
        ray = _ray()
        self.remote = ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=False,
                                 enable_task_events=False)(fn)
        self.shared, self.retries = ray.put(shared), retries

    def submit(self, item):
        """One task: ``fn(shared, item)``; its Ray object reference."""
        return self.remote.remote(self.shared, item)

    def ordered(self, items: Iterable, window: int) -> Ordered:
        return Ordered(self.submit, items, window, self.retries)


class Ordered:
    """Tasks over ``items`` whose results are taken in the items' order (:meth:`results`), whatever order they
    finish in.  At most ``window`` tasks are submitted and not yet taken at a time (running, waiting for a
    worker, or finished ahead of an earlier one): the next item is read and submitted as one is taken, so
    neither the items nor the results are held beyond the window."""

    def __init__(self, submit: Callable[[Any], Any], items: Iterable, window: int, retries: int = 0) -> None:
        if window < 1:
            raise ValueError(f"window must be at least 1, got {window}")
        self.submit, self.items, self.window, self.retries = submit, iter(items), window, retries
        self.refs: dict[Any, tuple[int, Any]] = {}  # in flight: ref -> (position, item)
        self.finished: dict[int, tuple[Any, Any]] = {}  # finished, not taken yet: position -> (item, result)
        self.next = 0  # the position to take next
        self.sent = 0  # positions submitted so far
        self.exhausted = False

    def _fill(self) -> None:
        while not self.exhausted and self.sent - self.next < self.window:
            try:
                item = next(self.items)
            except StopIteration:
                self.exhausted = True
                return
            self.refs[self.submit(item)] = (self.sent, item)
            self.sent += 1

    def results(self, stop: Callable[[], bool] = lambda: False, poll: float = 0.2) -> Iterator[tuple[Any, Any]]:
        """``(item, result)`` in order as the tasks finish, until all are done or ``stop()``.  A task that
        failed raises its error (a dead worker, after the retries: :class:`WorkerLost`)."""
        ray = _ray()
        while True:
            self._fill()
            while self.next in self.finished:
                taken = self.finished.pop(self.next)
                self.next += 1
                yield taken
                self._fill()
            if (self.exhausted and not self.refs) or stop():
                return
            ready, _ = ray.wait(list(self.refs), num_returns=1, timeout=poll)
            for ref in ready:
                k, item = self.refs.pop(ref)
                self.finished[k] = (item, self._get(ref, item))

    def _get(self, ref, item):
        ray = _ray()
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else None
            if cause is not None:
                raise cause from None
            raise RuntimeError(str(exc).splitlines()[0]) from None
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.ObjectLostError) as exc:
            raise WorkerLost(f"task {item!r}: its worker died {1 + self.retries} time(s) "
                             f"({type(exc).__name__}); nothing of it was written") from None

    def cancel(self) -> None:
        """Cancel the tasks not finished (their workers are stopped) and submit no more."""
        ray = _ray()
        self.exhausted = True
        for ref in list(self.refs):
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone
                pass
        self.refs.clear()

    def leftovers(self) -> Iterator[tuple[Any, Any]]:
        """The results that finished but were not taken (after a gap left by a stop), in order."""
        for k in sorted(self.finished):
            yield self.finished.pop(k)


# -- a local Ray's session folder and its warden ------------------------------------------------------------
def _positive(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def _host_port(address: str) -> tuple[str, int] | None:
    """The head's host and port in ``address`` (``host:port``, ``ray://host:port``, ``[v6]:port``); ``None``
    for ``auto`` and other forms Ray resolves itself."""
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def _start_time(pid: int) -> str | None:
    """A process's start time (clock ticks since boot), which tells it from a later one with its pid."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _temp_root() -> str:
    """Where local engines' session folders go: $RAY_TMPDIR (Ray's own setting), else the temporary folder,
    else /tmp where that is too long for Ray's socket paths (107 bytes, about 85 of them Ray's)."""
    root = os.environ.get("RAY_TMPDIR") or tempfile.gettempdir()
    return root if len(root) <= 20 or not os.path.isdir("/tmp") else "/tmp"


def _session_folder() -> str:
    """A new session folder for a local Ray, owned by this process (its pid and start time in ``owner``);
    the folders of engines whose process is gone (killed with their warden) are removed first."""
    root = _temp_root()
    _remove_stale(root)
    path = tempfile.mkdtemp(prefix=SESSION_PREFIX, dir=root)
    Path(path, "owner").write_text(f"{os.getpid()} {_start_time(os.getpid())}\n")
    return path


def _remove_stale(root: str) -> None:
    try:
        names = [n for n in os.listdir(root) if n.startswith(SESSION_PREFIX)]
    except OSError:
        return
    for name in names:
        path = os.path.join(root, name)
        try:
            if os.stat(path).st_uid != os.getuid():
                continue
            pid, started = Path(path, "owner").read_text().split()
        except (OSError, ValueError):
            continue  # not one of ours, or being made
        if not pid.isdigit() or _start_time(int(pid)) != started:
            shutil.rmtree(path, ignore_errors=True)


#: The warden: until the engine's process closes its stdin or dies (EOF), it notes every second the processes
#: below that Ray's raylet (with their start times); then it SIGKILLs those of them still there and any other
#: process naming the Ray's session folder or its raylet, after a grace second, and removes the engine's
#: folder.  Only the standard library: it starts in a few milliseconds.
_WARDEN = r"""
import os, select, shutil, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
folder = sys.argv[1] if len(sys.argv) > 1 else ""
marks, raylets, known, buf = [], set(), {}, b""
if folder:
    marks.append(folder.rstrip("/").encode() + b"/")
def stat(pid):
    try:
        with open("/proc/%d/stat" % pid, "rb") as f:
            rest = f.read().rsplit(b")", 1)[1].split()
        return int(rest[1]), rest[19], rest[0]
    except (OSError, IndexError, ValueError):
        return None
def note():
    below = {p for p in raylets}
    procs = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = stat(int(d))
            if st is not None:
                procs[int(d)] = st
    grew = True
    while grew:
        grew = False
        for pid, (ppid, start, state) in procs.items():
            if ppid in below and pid not in below:
                below.add(pid)
                known[pid] = start
                grew = True
while True:
    ready = select.select([0], [], [], 1.0)[0]
    if ready:
        chunk = os.read(0, 4096)
        if not chunk:
            break
        buf += chunk
        *lines, buf = buf.split(b"\n")
        for line in lines:
            kind, _, value = line.decode().partition(" ")
            if kind == "session" and value:
                marks.append(value.rstrip("/").encode() + b"/")
            elif kind == "raylet" and value.isdigit():
                raylets.add(int(value))
    if raylets:
        note()
tags = {("RAY_RAYLET_PID=%d" % r).encode() for r in raylets}
def ours(pid):
    st = stat(pid)
    if st is None or st[2] == b"Z":
        return False
    if known.get(pid) == st[1]:
        return True
    try:
        with open("/proc/%d/cmdline" % pid, "rb") as f:
            if any(m in f.read() for m in marks):
                return True
        if tags:
            with open("/proc/%d/environ" % pid, "rb") as f:
                return bool(tags & set(f.read().split(b"\0")))
    except OSError:
        pass
    return False
me, t0 = os.getpid(), time.monotonic()
while marks or known or tags:
    pids = [int(d) for d in os.listdir("/proc") if d.isdigit() and int(d) != me and ours(int(d))]
    if not pids or time.monotonic() - t0 > 10:
        break
    if time.monotonic() - t0 > 1:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    time.sleep(0.1)
if folder:
    shutil.rmtree(folder, ignore_errors=True)
"""


class _Warden:
    """The warden process of a local Ray (see :data:`_WARDEN`): in a session of its own, so that Ctrl-C in a
    terminal does not reach it, and told the Ray's session folder and raylet once it has started."""

    def __init__(self, folder: str | None) -> None:
        self.folder = folder
        self.proc = subprocess.Popen([sys.executable, "-S", "-c", _WARDEN, *([folder] if folder else [])],
                                     stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True)

    def watch(self) -> None:
        """Tell the warden what to stop: this process's Ray session folder and its raylet (Ray's own
        records of the node it started)."""
        lines = []
        try:
            from ray._private import worker

            node = worker._global_node
            lines.append(f"session {node.get_session_dir_path()}")
            lines += [f"raylet {p.process.pid}" for p in node.all_processes.get("raylet", [])]
        except Exception:  # noqa: BLE001 - Ray's internals moved: the folder is still removed
            pass
        try:
            self.proc.stdin.write("".join(line + "\n" for line in lines).encode())
            self.proc.stdin.flush()
        except OSError:
            pass

    def close(self, timeout: float = 15) -> None:
        """Let the warden finish (stop what is left, remove the folder) and wait for it."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.folder:
            shutil.rmtree(self.folder, ignore_errors=True)


# -- the worker's side -----------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def worker_state(key: str, build: Callable[[], Any]) -> Any:
    """What this worker process keeps for the job ``key`` (a run, a collection): built by ``build()`` at the
    job's first task here, then reused; the state of an earlier job is closed first (its ``close()``)."""
    state = _WORKER.get(key)
    if state is None:
        for old in _WORKER.values():
            old.close()
        _WORKER.clear()
        os.environ.setdefault("MUJOCO_GL", "egl")
        state = _WORKER[key] = build()
    return state


def rollout_task(shared: dict, r: int) -> tuple[dict, dict, list[dict]]:
    """A worker's task: rollout ``r`` of the run ``shared`` describes -> its row, timing row and tick-log
    lines.  The driver, strategy and tree are built at the worker's first rollout of the run, then kept."""
    def build():
        if shared.get("cwd") and os.path.isdir(shared["cwd"]):
            os.chdir(shared["cwd"])
        return _WorkerRun(shared["task"], shared["spec"])

    row, timing, ticks = worker_state(shared["run"], build).rollout(r)
    timing["worker"] = worker_id()
    return row, timing, ticks


def worker_id() -> dict:
    """Which worker ran a task: its Ray node (the first 12 hex digits of its id) and process."""
    import ray

    return {"node": ray.get_runtime_context().get_node_id()[:12], "pid": os.getpid()}


class _WorkerRun:
    """One run's driver, strategy and tree in a worker process."""

    def __init__(self, task, spec) -> None:
        import py_trees

        from ..media import ImageSink
        from ..pickpoints import make_strategy
        from .options import build_driver, tick_periods
        from .output import _Prior
        from .progress import Progress
        from .runner import _Rollouts

        self.driver = build_driver(spec)
        self.strategy = make_strategy(spec.strategy, spec.strategies.get(spec.strategy, {}), bed=self.driver.bed,
                                      robot_reach=self.driver.reach_beyond_centre)
        self.tree = py_trees.trees.BehaviourTree(task.build())
        images = ImageSink(Path(spec.out) / "images") if spec.images else None
        self.tree.setup(driver=self.driver, strategy=self.strategy, images=images)
        periods = tick_periods(spec, self.driver, self.strategy)
        self.run = _Rollouts(task, spec, Progress(quiet=True), self.driver, self.strategy, self.tree, images,
                             periods, {}, set(), _Prior(), None, memory=True)

    def rollout(self, r: int) -> tuple[dict, dict, list[dict]]:
        self.run.rollout(r)
        self.run.results.take()
        self.run.timings.take()
        return self.run.records.pop(), self.run.timing.pop(), self.run.ticks_out.take()

    def close(self) -> None:
        from .runner import _close_strategy

        self.tree.shutdown()
        _close_strategy(self.strategy)
        self.driver.close()


def default_workers(driver_cls, strategy_cls) -> int:
    """The workers a run uses when none are asked for: 1 unless the driver and the strategy allow parallel
    rollouts, then the driver's ``default_workers`` (``"cores"``: one per core)."""
    if not getattr(driver_cls, "parallel_rollouts", False) or not getattr(strategy_cls, "parallel_rollouts", True):
        return 1
    n = getattr(driver_cls, "default_workers", 1)
    return cores() if n == "cores" else int(n)


def check_parallel(driver_name: str, driver_cls, strategy_name: str, strategy_cls, workers: int) -> None:
    """A ConfigError if ``workers`` > 1 for a driver of one robot or a strategy of one person."""
    if workers <= 1:
        return
    if not getattr(driver_cls, "parallel_rollouts", False):
        raise ConfigError(f"driver {driver_name!r} drives one robot: its rollouts run one after the other "
                          f"(--workers 1, not {workers})")
    if not getattr(strategy_cls, "parallel_rollouts", True):
        raise ConfigError(f"strategy {strategy_name!r} cannot run rollouts in parallel (--workers 1, not {workers})")


__all__ = ["CONNECT_TIMEOUT_ENV", "RAY_MISSING", "Engine", "Job", "Ordered", "WorkerLost", "check_parallel",
           "cores", "default_workers", "local_workers", "rollout_task"]
