"""The run options: the file's ``run:`` section with command-line overrides (:func:`resolve`), the driver they
build, the tick periods, and the configuration a ``--resume`` must match (:func:`run_config`)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from py_trees.common import Status

from ..behaviours import SelectPickPoint
from ..errors import ConfigError
from ..manipulator import BLANKET_PRESETS
from ..registry import DRIVERS, driver_capabilities, make_driver
from ..trees import RUN_FIELDS, RunSpec, TaskFile, TreeError

#: Seconds a tick that waits for a pick point (a strategy answering ``pending``: a person clicking) is padded
#: to when the run's ``tick_period`` is automatic and the strategy declares no ``tick_period`` of its own.
WAIT_TICK_PERIOD = 0.05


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
    on_fault: str | None = None
    #: parameters of the run's strategy (``--param KEY=VALUE``), over the file's ``strategies:`` entry
    params: dict | None = None


def source_version() -> dict:
    """The git commit of the bedtask source that runs, and whether it has uncommitted changes (``None``
    values outside a git checkout or without git): recorded in ``run.json`` so a result names its code."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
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
        raise option_error(spec, "driver", str(DRIVERS.unknown(spec.driver)))
    from ..pickpoints import STRATEGIES

    if spec.strategy not in STRATEGIES:
        raise option_error(spec, "strategy", str(STRATEGIES.unknown(spec.strategy)))
    if overrides.params:
        from ..trees import check_strategy

        try:
            check_strategy(spec, spec.strategy, overrides.params)
        except TreeError as exc:
            raise ConfigError(f"--param: {exc.message}") from None
        spec.strategies = {**spec.strategies,
                           spec.strategy: {**spec.strategies.get(spec.strategy, {}), **overrides.params}}
    if spec.out is None:
        spec.out = default_out(task)
    return spec


def default_out(task: TaskFile) -> str:
    """The output folder of a run of ``task`` given none: the file's ``run: out``, else ``runs/<file name>``."""
    return task.run.out or str(Path("runs") / Path(task.path).stem)


def option_error(spec: RunSpec, key: str, message: str) -> ConfigError:
    """The error for a bad run option ``key``: at its task-file line (a :class:`~bedtask.trees.TreeError`) if the
    file set it, else naming the command-line option (``--key: message``)."""
    line = spec.line(key)
    if line is not None:
        return TreeError(message, spec.file, line)
    return ConfigError(f"--{key}: {message}")


def takes_blanket(driver: str) -> bool:
    """Whether ``driver`` declares blanket presets (takes ``blanket=``: the simulated robots)."""
    return BLANKET_PRESETS in driver_capabilities(driver)


def dry_run(spec: RunSpec) -> bool:
    """Whether ``spec`` asks its driver for a dry run (``--dry-run``, or the file's ``drivers: NAME: {dry_run:
    true}``): everything planned, nothing sent to the robot."""
    return bool(spec.drivers.get(spec.driver, {}).get("dry_run"))


def build_driver(spec: RunSpec):
    """The driver of ``spec``, with its parameters (and the blanket for a simulated one).  A dry run's driver
    writes its plans into the run's ``plans/`` folder; a driver that takes no ``dry_run`` is refused."""
    params = dict(spec.drivers.get(spec.driver, {}))
    if dry_run(spec):
        import inspect

        if "dry_run" not in inspect.signature(DRIVERS.get(spec.driver)).parameters:
            raise ConfigError(f"dry run: driver {spec.driver!r} cannot dry-run (only a real robot's driver plans its "
                              "motions without sending them; a simulated one moves nothing real: run it without "
                              "--dry-run)")
        if params["dry_run"] is True:
            params["dry_run"] = str(Path(spec.out) / "plans")
    if takes_blanket(spec.driver):
        params.setdefault("blanket", spec.blanket)
    try:
        return make_driver(spec.driver, **params)
    except ConfigError as exc:
        key = "blanket" if "blanket" in str(exc) else "driver"
        raise option_error(spec, key, str(exc)) from None


def describe(spec: RunSpec, path: str) -> str:
    """One line saying what a run will do (its rollouts numbered from 0, as everywhere)."""
    blanket = f" ({spec.blanket} blanket)" if takes_blanket(spec.driver) else ""
    last = spec.rollouts - 1
    which = (f"rollouts 0..{last} (seeds {spec.seed}..{spec.seed + last})" if last else
             f"rollout 0 (seed {spec.seed})")
    return f"running {path}: {which} on {spec.driver}{blanket}, strategy {spec.strategy} -> {spec.out}"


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


def waiting_for_pick(tip) -> bool:
    """Whether the tree's running node ``tip`` waits for a pick point (a :class:`~bedtask.behaviours.SelectPickPoint`
    still running: its strategy answered ``pending``), so that the tick is padded to the waiting period."""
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
        "dry_run": dry_run(spec),
    }
    return json.loads(json.dumps(cfg))  # as it reads back from run.json


def config_mismatch(old: dict, new: dict) -> str | None:
    """How run configuration ``new`` differs from ``old`` (a ``run.json``) in the first of :data:`CONFIG_KEYS` that
    differs, in words naming the option; ``None`` if a resumed run may continue ``old``."""
    for key, option in CONFIG_KEYS.items():
        if key in old and old.get(key) != new.get(key):
            if key == "file_sha256":
                return f"the task file {new['file']} has changed since"
            if key == "tree":
                return "the tree has changed since (a sub-tree's file?)"
            return f"{option} was {json.dumps(old.get(key))}, now {json.dumps(new.get(key))}"
    return None
