"""Functions run as Ray tasks: a :class:`Job` (a function with its shared argument sent to Ray once) and
:class:`Ordered` (its tasks over items, a bounded window in flight, the results taken in the items' order); a task
whose worker died more often than Ray retries is a :class:`WorkerLost`."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import BedtaskError, ConfigError

#: What to install when Ray is missing.
RAY_MISSING = "Ray is not installed: pip install 'bedtask[dist]' (or bash scripts/setup.sh)"


class WorkerLost(BedtaskError):
    """A task's worker died more often than the engine retries (one line: which task, how often)."""


def ray_module():
    """The ``ray`` module, imported at first use; a :class:`~bedtask.errors.ConfigError` (:data:`RAY_MISSING`)
    where it is not installed."""
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_MISSING) from None
    return ray


class Job:
    """A function run as Ray tasks, each ``fn(shared, item)``, with ``shared`` sent to Ray once."""

    def __init__(self, fn: Callable, shared: Any, retries: int) -> None:
        ray = ray_module()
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
        ray = ray_module()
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
        ray = ray_module()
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
        ray = ray_module()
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
