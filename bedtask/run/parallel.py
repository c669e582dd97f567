"""Where tasks run: :class:`Engine`, a local Ray or a Ray cluster; the workers a command uses.

:class:`Engine` is a local Ray on this machine (``workers`` processes; ``bedtask run --workers N``) or a
Ray cluster it joins (``address``; ``--ray-address``).  Each rollout is a task: a worker builds the driver,
the strategy and the tree once per run, and keeps them for the next rollout it is given.  The run writes
every finished rollout itself, in rollout order, so ``results.jsonl`` holds the same bytes whatever the
number of workers and whatever order they finish in (the rows hold no wall time: ``timing.jsonl`` does).

A worker that dies (killed, out of memory, its node lost) takes only its task with it: Ray runs the task
again on another worker, up to ``max_retries`` times, and since the run writes a rollout only when it has
its whole result, nothing is lost or written twice.  A rollout that fails with an error (a bad model
file, a driver fault outside an action) is not retried: it fails the run as it would without workers.

Tasks are given to Ray a bounded window at a time (:class:`~bedtask.run.tasks.Ordered`: a few per worker), so a run of a
million rollouts holds no more than one of ten, its first row comes as soon as a worker has it, and Ctrl-C
has only the window to stop.

Joining a cluster (``address``) gives up after ``connect_timeout`` seconds (default 30, or the environment
variable ``BEDTASK_RAY_CONNECT_TIMEOUT``) with one line.  A local Ray goes with the process that started it:
its session folder is a temporary folder of the engine's own, and a small warden process (no Ray in it) stops
what is left of that Ray and removes the folder when the engine closes or its process dies, even by SIGKILL
(:mod:`bedtask.run.raysession`).  A run's rollouts on an engine: :mod:`bedtask.run.distributed`.

The workers need bedtask, and the files a run names (models, task files), at the same paths; they run in
the command's working directory where it exists on their node.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from .raysession import Warden, session_folder
from .tasks import RAY_MISSING, Job, Ordered, WorkerLost, ray_module

#: The environment variable that bounds joining a Ray cluster (seconds), and its default.
CONNECT_TIMEOUT_ENV, CONNECT_TIMEOUT = "BEDTASK_RAY_CONNECT_TIMEOUT", 30.0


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
        if "ray" in sys.modules and ray_module().is_initialized():
            return
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        os.environ.setdefault("MUJOCO_GL", "egl")  # the workers inherit it (headless rendering)
        quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
        if self.address is not None:
            self._join(quiet)
        else:
            self._start_local(ray_module(), quiet)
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
            ray = ray_module()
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
            self.temp_dir = session_folder()
        self._warden = Warden(self.temp_dir if self._own_temp else None)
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
            ray_module().shutdown()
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
        return int(ray_module().cluster_resources().get("CPU", 1))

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


# -- a worker process's state ---------------------------------------------------------------------------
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
           "cores", "default_workers", "local_workers", "worker_state"]
