"""A task run: driver + strategy + tree from a task file, ticked rollout after rollout, logged and summarised.

:func:`run_tree` (also ``bedtask.run_tree``; :mod:`bedtask.run.api`) is the documented call that runs a tree
for N rollouts and returns the records as objects; ``bedtask run`` is built on it, and it on :func:`run_task`:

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
starts again, deleting only what a run wrote.  A folder that holds anything else (a dataset, a
reproduction, files no run wrote) is refused, and a run locks its folder (``.lock``) for its whole
length, so that a second writer is refused.  :func:`read_run` reads a run folder's rows checked
against its ``run.json``, as ``--resume`` checks them.  Every write is whole or absent: a results line is one
``os.write``, cut back off if it fails (a full disk); ``run.json`` and
``summary.md`` are replaced atomically; a failure is one :class:`OutputError`.

The output folder holds ``run.json`` (the resolved options), ``results.jsonl``,
``timing.jsonl`` (each rollout's wall times, apart from ``results.jsonl`` so that
the same seeds give the same bytes there on any machine), ``ticks.jsonl`` (the status transitions;
``bedtask replay`` prints them),
``summary.md`` and, with ``images``, ``images/*.png``.

Ctrl-C (SIGINT) or SIGTERM stops the run cleanly between ticks: the running
behaviour is pre-empted (its driver action cancelled), the unfinished rollout is
dropped, and the summary of the finished ones is written.  A second signal
aborts at once.

The package, one concept a module: :mod:`~bedtask.run.options` (the options, the driver, the tick periods, the
configuration a resumed run must match), :mod:`~bedtask.run.output` (the output files and folder),
:mod:`~bedtask.run.ticklog` (the tick log and its replay), :mod:`~bedtask.run.progress` (the display),
:mod:`~bedtask.run.records` (a rollout's record), :mod:`~bedtask.run.summary` (the summary table),
:mod:`~bedtask.run.rollouts` (the rollout loop over a :class:`~bedtask.run.rollouts.RunContext`),
:mod:`~bedtask.run.runner` (:func:`run_task`), and for rollouts in worker processes :mod:`~bedtask.run.parallel`
(the Ray engine), :mod:`~bedtask.run.tasks` (Ray tasks in a bounded window), :mod:`~bedtask.run.raysession` (a
local Ray's session folder and its warden) and :mod:`~bedtask.run.distributed` (a run's rollouts as tasks).
"""

from .api import Attempt, Rollout, RunReport, engine_for, run_tree
from .options import (
    CONFIG_KEYS,
    WAIT_TICK_PERIOD,
    Overrides,
    build_driver,
    default_out,
    describe,
    resolve,
    run_config,
    source_version,
    takes_blanket,
    tick_periods,
)
from .output import EXISTING, LineFile, read_results, read_run, read_timing, results_path
from .progress import Progress
from .records import (
    ATTEMPTS_KEY,
    COVERAGE_END_KEY,
    COVERAGE_START_KEY,
    FAILURE_KEY,
    record_problem,
    split_timing,
    with_timing,
)
from .rollouts import clear_blackboard, start_rollout, stop_rollout
from .runner import RunResult, run_task
from .summary import format_summary, summarise
from .ticklog import TickLog, replay

__all__ = [
    "Attempt", "Rollout", "RunReport", "default_out", "engine_for", "run_tree",
    "ATTEMPTS_KEY", "CONFIG_KEYS", "COVERAGE_END_KEY", "COVERAGE_START_KEY", "EXISTING", "FAILURE_KEY",
    "WAIT_TICK_PERIOD", "LineFile", "Overrides", "Progress", "RunResult", "TickLog", "build_driver",
    "clear_blackboard", "describe", "format_summary", "read_results", "read_run", "read_timing", "record_problem",
    "replay",
    "resolve", "results_path", "run_config", "run_task", "source_version", "start_rollout", "stop_rollout",
    "summarise",
    "split_timing", "takes_blanket", "tick_periods", "with_timing",
]
