"""``bedtask collect --driver hsr|fetch``: the paper's data-collection protocol on a robot, with an operator.

The protocol is the simulated collection's (:mod:`bedtask.learning.collect`), with the operator as the
supervisor.  For each toss (rollout ``ROBOT-SSSSS``, ``S`` counting up from ``--seed``):

1. ``reset(seed, side)``: the operator tosses the blanket, the red-marked corner free (fix the end without the
   marks at the bed's short edge and toss the rest; toss again if the robot could not see or reach the corner),
   and the robot goes to its side (:func:`~bedtask.learning.collect.rollout_side`: half the tosses each side)
   and looks at the bed.  On ``bedtask ros-sim`` its seeded reset service tosses instead;
2. the head RGB-D frame is recorded (pull 0);
3. ``pulls`` times: the operator is asked to make one short pull of the corner
   (:meth:`~bedtask.manipulator.Manipulator.wait_for_operator`: a prompt on stderr, confirmed by Enter or a
   message on ``/bedtask/operator_ready``) and the head frame is recorded again.

The driver must declare the :data:`~bedtask.manipulator.OPERATOR` capability (the ROS drivers do); any other is
refused in one line.  Each frame is labelled from its RGB image by the red mark
(:func:`~bedtask.learning.labels.label_from_rgb`, as ``collect``, ``relabel`` and ``import-bag`` do); a frame
where no mark is found, or only specks or marks off the robot's half of the bed, is kept unlabelled with the
reason.  Rows are written as ``import-bag`` writes recorded frames: no simulator truth (the ``true_*``, seed and
coverage columns are empty, ``meta.json`` says ``"truth": false``), so the success network does not train on
them; the grasp network does.

The dataset is ``bedtask collect``'s: each frame's images renamed into place before its manifest row is
appended and fsynced, the folder locked for the whole collection, ``meta.json`` and ``labels.json`` replaced
atomically.  Ctrl-C or a fault keeps every finished frame; the same command continues with the next toss (a
real blanket cannot be put back, so a toss cut short keeps its frames and is not continued) until the robot
has ``per_robot`` frames.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TextIO

from ..errors import ConfigError
from ..fileio import write_json
from ..manipulator import OPERATOR, wait
from .collect import ROBOT_DRIVERS, rollout_id, rollout_side
from .dataset import MANIFEST, META, Dataset, read_meta
from .dataset_writer import DatasetLock, ManifestWriter, make_row, sample_id, write_images
from .labels import LABELLER, label_from_rgb

#: ``meta.json``'s ``source`` of a dataset collected on a robot.
SOURCE = "robot"


@dataclass
class RobotCollectConfig:
    """What to collect on a robot through driver ``driver``: ``per_robot`` frames, ``pulls`` short pulls per
    toss (so ``pulls + 1`` frames), the tosses' seeds ``seed, seed + 1, ...`` (their sides; a seeded reset
    service's tosses); ``blanket``: the blanket's name in the rows."""

    driver: str
    per_robot: int = 100
    pulls: int = 5
    seed: int = 0
    blanket: str = "white"

    def validate(self) -> None:
        if self.per_robot < 1:
            raise ConfigError(f"per_robot must be at least 1, got {self.per_robot}")
        if self.pulls < 0:
            raise ConfigError(f"pulls must be >= 0, got {self.pulls}")
        if self.seed < 0:
            raise ConfigError(f"the first toss's seed must be >= 0, got {self.seed}")

    def to_dict(self) -> dict:
        return asdict(self)


def check_driver_class(name: str) -> None:
    """Refuse, in one line, a driver that cannot run the protocol: one without an operator to ask."""
    from ..registry import driver_capabilities

    if OPERATOR not in driver_capabilities(name):
        raise ConfigError(f"driver {name!r} has no operator to make the short pulls (it does not declare the "
                          f"{OPERATOR!r} capability): collect on a robot with --driver hsr or fetch, or on the "
                          "simulated robots without --driver")


def _existing(root: Path, cfg: RobotCollectConfig) -> tuple[int, int]:
    """``(frames, next seed)`` of the dataset at ``root``: its frames, and the seed after its newest toss."""
    if not (root / MANIFEST).is_file():
        return 0, cfg.seed
    ds = Dataset.open(root)
    seeds = [int(r.rsplit("-", 1)[1]) for r in {s.rollout for s in ds}]
    return len(ds), max([cfg.seed - 1, *seeds]) + 1


def _check_meta(root: Path, old: dict, cfg: RobotCollectConfig) -> None:
    if not old:
        return
    if old.get("source") != SOURCE:
        raise ConfigError(f"{root} is a dataset not collected on a robot ({old.get('source') or 'simulated'}): "
                          "collect into a new folder")
    oc = old.get("config", {})
    for key in ("driver", "pulls", "blanket"):
        if key in oc and oc[key] != cfg.to_dict()[key]:
            raise ConfigError(f"{root} was collected with {key}={oc[key]!r}, not {cfg.to_dict()[key]!r}: "
                              "continue it with the same settings, or collect into a new folder")


def collect_robot(root: str | Path, cfg: RobotCollectConfig, make: Callable | None = None, quiet: bool = False,
                  stream: TextIO | None = None, command: str = "") -> dict:
    """Collect (or continue collecting) ``cfg.per_robot`` frames into the dataset at ``root`` on the robot of
    driver ``cfg.driver`` (built by ``make()``, default :data:`~bedtask.registry.DRIVERS`); one line per frame on
    ``stream`` unless ``quiet``.  Returns the summary: frames, new, labelled and unlabelled (with reasons) of
    the new ones, tosses made.  A fault or Ctrl-C propagates, every finished frame kept."""
    from ..registry import DRIVERS

    cfg.validate()
    root, stream = Path(root), stream or sys.stderr
    if make is None:
        check_driver_class(cfg.driver)
        make = lambda: DRIVERS.create(cfg.driver)  # noqa: E731
    if root.exists() and not root.is_dir():
        raise ConfigError(f"{root}: not a folder")
    root.mkdir(parents=True, exist_ok=True)
    with DatasetLock(root):
        old = read_meta(root)
        _check_meta(root, old, cfg)
        have, seed = _existing(root, cfg)
        summary = {"frames": have, "new": 0, "labelled": 0, "unlabelled": {}, "tosses": 0, "out": str(root)}
        if have >= cfg.per_robot:
            return summary
        driver = make()
        try:
            if OPERATOR not in getattr(driver, "capabilities", ()) and cfg.pulls > 0:
                raise ConfigError(f"driver {cfg.driver!r} has no operator to make the short pulls (it does not "
                                  f"declare the {OPERATOR!r} capability)")
            robot = driver.name
            if robot not in ROBOT_DRIVERS:
                raise ConfigError(f"driver {cfg.driver!r} drives a {robot!r}; the dataset's robot must be one of "
                                  f"{', '.join(ROBOT_DRIVERS)} (the labeller's reach is known for those)")
            if old and old.get("robot") != robot:
                raise ConfigError(f"{root} was collected on the {old.get('robot')}, not the {robot}: collect into "
                                  "a new folder")
            meta = {"format": "bedtask-dataset/1", "source": SOURCE, "robot": robot, "command": command,
                    "labeller": dict(LABELLER), "truth": False,
                    "truth_note": "frames from a robot: no simulator truth (the true_*, seed and coverage columns "
                                  "are empty)",
                    "config": {**cfg.to_dict(), "robots": [robot]}}
            if old.get("relabelled"):
                meta["relabelled"] = old["relabelled"]
            write_json(root / META, meta)
            with ManifestWriter(root) as writer:
                _tosses(driver, robot, cfg, root, writer, seed, summary, None if quiet else stream)
        finally:
            driver.close()
    return summary


def _tosses(driver, robot: str, cfg: RobotCollectConfig, root: Path, writer: ManifestWriter, seed: int,
            summary: dict, stream: TextIO | None) -> None:
    """Toss after toss from ``seed`` until ``summary["frames"]`` reaches ``cfg.per_robot``."""

    def say(line: str) -> None:
        if stream is not None:
            stream.write(line + "\n")
            stream.flush()

    while summary["frames"] < cfg.per_robot:
        side, rid = rollout_side(seed), rollout_id(robot, seed)
        say(f"collect: toss {rid} (robot at the {side.value} side): toss the blanket, its red-marked corner free "
            "where the robot can see and reach it")
        driver.reset(seed=seed, side=side)
        if driver.side is not side:
            wait(driver.start_move_to_side(side))
        summary["tosses"] += 1
        for pull in range(cfg.pulls + 1):
            if summary["frames"] >= cfg.per_robot:
                break
            if pull > 0:
                driver.wait_for_operator(f"toss {rid}: make short pull {pull} of {cfg.pulls} (take the red-marked "
                                         "corner, pull it part of the way towards the foot of the bed on the "
                                         "robot's side, let go, step out of view)")
            obs = driver.observe()
            label = label_from_rgb(obs, side, driver.bed, reach_beyond_centre=driver.reach_beyond_centre)
            row = make_row(robot=robot, blanket=cfg.blanket, seed=None, rollout=rid, pull=pull, obs=obs,
                           label=label, truth_uv=None, truth_visible=False, side_coverage=None, coverage=None,
                           threshold=None)
            write_images(root, row, obs.rgb, obs.depth)
            writer.append(row)
            summary["frames"] += 1
            summary["new"] += 1
            if label.found:
                summary["labelled"] += 1
                say(f"collect: {sample_id(rid, pull)}: red mark at ({label.u:.1f}, {label.v:.1f}) "
                    f"[{summary['frames']}/{cfg.per_robot}]")
            else:
                summary["unlabelled"][label.reason] = summary["unlabelled"].get(label.reason, 0) + 1
                say(f"collect: {sample_id(rid, pull)}: kept unlabelled: {label.reason} "
                    f"[{summary['frames']}/{cfg.per_robot}]")
        seed += 1
