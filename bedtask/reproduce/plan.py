"""What ``bedtask reproduce`` runs: the paper's experiments as stages, each resumable, all seeded.

The stages, in order (each one skipped when its output is complete, so a reproduction killed halfway
goes on where it stopped and reruns nothing already done):

* ``main`` — the paper's Fig. 8 / Section 5.1: the oracle (standing in for the human supervisor), the
  highest point and the learned grasp network, on the HSR and the Fetch, with the learned success network
  as the coverage check (as the paper did) and with the top-down image check;
* ``transfer`` — Section 5.3: the depth network trained on the white blanket, on the Y&B and teal
  blankets (HSR);
* ``learning`` — the dataset (``bedtask collect``, the shipped networks' recipe), the pick-point error,
  its data-size curve, Harris, frozen vs full and the success network's accuracy (``bedtask evaluate``
  on the shipped networks), the pick-point error on a test set collected from seeds no dataset of those
  networks used (``bedtask collect --seed`` :data:`UNSEEN_SEED`, ``bedtask evaluate --frames unseen``),
  and the RGB-trained grasp network (``bedtask train --input rgb``);
* ``rgb`` — Section 5.3.1: the RGB network on the white, Y&B and teal blankets (HSR);
* the timing table (Table 1) comes from the ``main`` runs' logs.

Every rollout runs on the engine given (a local Ray or a cluster), in the same order with the same seeds:
seeds ``0 .. n-1`` for every method, so that methods are compared on the same tosses.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..fileio import OutputError, why, write_atomic

#: The experiments, in the order they run.
EXPERIMENTS = ("main", "transfer", "learning", "rgb")
ROBOTS = ("hsr", "fetch")
METHODS = ("oracle", "analytic", "learned")
CHECKS = {"net": "bed_making_learned.yaml", "image": "bed_making.yaml"}
BLANKETS = ("white", "yb", "teal")
#: the first seed of the unseen test set (its rollouts' seeds count up from it): far above the seeds of the
#: shipped networks' dataset and of this reproduction's, so that the test set holds rollouts of new tosses
#: only; the learning stage checks it against every rollout those datasets hold before collecting
UNSEEN_SEED = 5000


def parse_experiments(text: str) -> tuple[str, ...]:
    """The experiments of ``--experiments TEXT`` (comma-separated), in the order they run; a ConfigError (one
    line, naming the valid ones) for an empty list, an empty or unknown name, or a name given twice."""
    valid = f"give some of: {', '.join(EXPERIMENTS)}, each once"
    names = [n.strip() for n in text.split(",")]
    if not any(names):
        raise ConfigError(f"--experiments is empty; {valid}")
    if not all(names):
        raise ConfigError(f"--experiments {text!r} has an empty name; {valid}")
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise ConfigError(f"--experiments: unknown experiment {unknown[0]!r}; {valid}")
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise ConfigError(f"--experiments names {twice!r} twice; {valid}")
    return tuple(e for e in EXPERIMENTS if e in names)


@dataclass
class Sizes:
    """How big each experiment is.  The defaults are at least the paper's sizes: 24 rollouts per method on
    the HSR and 20 on the Fetch (the paper: 24, and 15 to 19), 24 per blanket; the dataset is the first half
    of the shipped networks' (1000 of their 2000 frames per robot, the same rollouts), which holds some of their
    held-out rollouts and keeps the whole reproduction within about 2.5 hours on 2 cores."""

    main: dict[str, int] = field(default_factory=lambda: {"hsr": 24, "fetch": 20})
    transfer: int = 24
    rgb: int = 24
    #: frames per robot collected for the evaluation and the RGB network
    frames: int = 1000
    #: `bedtask train` options of the RGB network (the shipped grasp network's training settings)
    train: list[str] = field(default_factory=lambda: ["--folds", "2", "--lrs", "1e-3", "--regs", "1e-4",
                                                      "--cv-steps", "1", "--steps", "3000", "--finetune", "2000",
                                                      "--finetune-lr", "1e-3"])
    #: `bedtask evaluate` options
    evaluate: list[str] = field(default_factory=list)
    #: frames per robot of the test set from seeds no dataset used (:data:`UNSEEN_SEED` on), the headline
    #: pick-point error's (`bedtask evaluate --frames unseen`)
    unseen: int = 120

    @classmethod
    def quick(cls) -> Sizes:
        """A small version of every experiment (minutes): for trying the command, not for conclusions."""
        return cls(main={"hsr": 2, "fetch": 2}, transfer=2, rgb=2, frames=12, unseen=6,
                   train=["--folds", "2", "--lrs", "1e-3", "--regs", "1e-4", "--cv-steps", "1", "--steps", "30",
                          "--batch", "8", "--finetune", "4", "--finetune-lr", "1e-3"],
                   evaluate=["--frozen-steps", "4", "--frozen-batch", "4", "--size-steps", "10"])

    def scaled(self, rollouts: int | None, frames: int | None, unseen: int | None = None) -> Sizes:
        """Every rollout count set to ``rollouts``, the frames to ``frames`` and the unseen test set's to
        ``unseen`` (where given)."""
        s = Sizes(**asdict(self))
        if rollouts is not None:
            if rollouts < 2:
                raise ConfigError(f"--rollouts must be at least 2 (a spread needs two), got {rollouts}")
            s.main = {r: rollouts for r in self.main}
            s.transfer = s.rgb = rollouts
        if frames is not None:
            if frames < 12:
                raise ConfigError(f"--frames must be at least 12 per robot (a held-out split needs rollouts), "
                                  f"got {frames}")
            s.frames = frames
        if unseen is not None:
            if unseen < 2:
                raise ConfigError(f"--unseen-frames must be at least 2 per robot (a spread needs two), got {unseen}")
            s.unseen = unseen
        return s


@dataclass
class RunPlan:
    """One run of the tree: where it goes and what it is."""

    key: str
    tree: str
    robot: str
    strategy: str
    check: str
    blanket: str
    rollouts: int
    seed: int = 0
    model: str | None = None

    @property
    def dir(self) -> str:
        return "runs/" + self.key

    def to_dict(self) -> dict:
        return {"dir": self.dir, "robot": self.robot, "strategy": self.strategy, "check": self.check,
                "blanket": self.blanket, "rollouts": self.rollouts, "seed": self.seed, "model": self.model,
                "tree": self.tree}


def runs_of(experiment: str, sizes: Sizes, rgb_model: str | None, seed: int = 0) -> list[RunPlan]:
    """The runs of ``experiment``."""
    if experiment == "main":
        return [RunPlan(f"main/{robot}/{method}/{check}", tree, robot, method, check, "white", sizes.main[robot],
                        seed) for robot in sizes.main for check, tree in CHECKS.items() for method in METHODS]
    if experiment == "transfer":
        return [RunPlan(f"transfer/hsr/{b}", CHECKS["net"], "hsr", "learned", "net", b, sizes.transfer, seed)
                for b in BLANKETS[1:]]
    if experiment == "rgb":
        return [RunPlan(f"rgb/hsr/{b}", CHECKS["net"], "hsr", "learned", "net", b, sizes.rgb, seed, rgb_model)
                for b in BLANKETS]
    return []


class Reproduction:
    """The stages of one reproduction into ``out``; :meth:`run` runs those selected, skipping what is done."""

    def __init__(self, out: Path, sizes: Sizes, experiments: tuple[str, ...], engine, data: Path | None = None,
                 size_name: str = "default", command: str = "", say: Callable[[str], None] = print,
                 quiet: bool = False, trees: Path | None = None) -> None:
        bad = [e for e in experiments if e not in EXPERIMENTS]
        if bad:
            raise ConfigError(f"unknown experiment {bad[0]!r}; expected some of: {', '.join(EXPERIMENTS)}")
        if len(set(experiments)) != len(experiments):
            raise ConfigError(f"an experiment is named twice in {', '.join(experiments)}")
        experiments = tuple(e for e in EXPERIMENTS if e in experiments)  # in the order they run
        self.out, self.sizes, self.experiments, self.engine = Path(out), sizes, experiments, engine
        self.data = Path(data) if data is not None else self.out / "data"
        self.size_name, self.command, self.say, self.quiet = size_name, command, say, quiet
        self.trees = trees or _trees()
        self.rgb_dir = self.out / "rgb-train"
        self.depth_dir = self.out / "depth-train"
        self.evaluated: str | None = None
        self.eval_dir = self.out / "evaluate"
        self.unseen_data = self.out / "data-unseen"
        self.unseen_dir = self.out / "evaluate-unseen"
        self.plan_path = self.out / "plan.json"
        self.wall: dict[str, float] = {}

    # -- the plan ------------------------------------------------------------
    def runs(self) -> list[RunPlan]:
        rgb_model = str(self.rgb_dir / "grasp.pt")
        return [r for e in self.experiments for r in runs_of(e, self.sizes, rgb_model)]

    def plan(self) -> dict:
        old = self._old_plan()
        wall = {**(old.get("wall_s") or {}), **self.wall}
        learning = "learning" in self.experiments
        return {"command": self.command, "size": self.size_name, "seed": 0,
                "experiments": list(self.experiments), "sizes": asdict(self.sizes),
                "workers": self.engine.size if self.engine is not None else 1,
                "runs": {r.key: r.to_dict() for r in self.runs()},
                "learning": {"data": str(self.data) if learning else None,
                             "frames": self.sizes.frames if learning else None,
                             "evaluate": "evaluate" if learning else None,
                             "rgb_model": str(self.rgb_dir / "grasp.pt") if learning or "rgb" in self.experiments
                             else None,
                             "rgb_train": "rgb-train" if learning else None,
                             "evaluated": self.evaluated or (old.get("learning") or {}).get("evaluated"),
                             "unseen": {"data": str(self.unseen_data), "frames": self.sizes.unseen, "seed": UNSEEN_SEED,
                                        "evaluate": "evaluate-unseen"} if learning else None},
                "wall_s": wall}

    def _old_plan(self) -> dict:
        try:
            return json.loads(self.plan_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}

    def _write_plan(self) -> None:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot make {self.out}: {why(exc)}") from None
        write_atomic(self.plan_path, json.dumps(self.plan(), indent=2) + "\n")

    # -- checks --------------------------------------------------------------
    def check(self) -> None:
        """Refuse (a ConfigError, one line) what would fail after stages have run: the RGB network missing
        for the rgb experiment alone, or a run folder in OUT that holds rollouts of another size or
        configuration (a reproduction deletes no finished run: another size goes into another --out)."""
        if "rgb" in self.experiments and "learning" not in self.experiments \
                and not (self.rgb_dir / "grasp.pt").is_file():
            raise ConfigError(f"the rgb experiment needs the RGB network {self.rgb_dir / 'grasp.pt'}: run the "
                              "learning experiment first (--experiments learning,rgb)")
        prior = self._old_plan()  # read once for every check
        for r in self.runs():
            self._check_run(r, prior)
        self._check_learning(prior)

    @staticmethod
    def _rerun_hint(prior: dict, unknown: str) -> str:
        """What a refusal suggests: the command OUT was made with (``unknown`` if plan.json names none), or
        another --out."""
        made = prior.get("command")
        return ("rerun with the options it was made with (" + (f"`{made}`" if made else unknown)
                + "), or give another --out")

    def _check_learning(self, prior: dict) -> None:
        """Refuse sizes of the learning experiment (frames, the unseen test set's frames, train and evaluate
        options) other than those its finished outputs in OUT were made with: they would be kept as they are,
        and the report would cite sizes they were not made with."""
        if "learning" not in self.experiments:
            return
        made = [p for p in (self.eval_dir / "evaluation.json", self.unseen_dir / "evaluation.json",
                            self.rgb_dir / "grasp.pt", self.depth_dir / "grasp.pt") if p.is_file()]
        old = prior.get("sizes")
        if not made or not isinstance(old, dict):
            return
        new = asdict(self.sizes)
        for key, option in (("frames", "--frames"), ("unseen", "--unseen-frames"), ("train", "--train-args"),
                            ("evaluate", "--evaluate-args")):
            if key in old and old[key] != new[key]:
                hint = self._rerun_hint(prior, "its sizes")
                raise ConfigError(f"{self.out} holds the learning experiment's {made[0].relative_to(self.out)} made "
                                  f"with {key} {json.dumps(old[key])}, not the {json.dumps(new[key])} these options "
                                  f"ask for ({option}, --quick): {hint} for the new sizes (finished outputs are "
                                  "never deleted)")

    def _check_run(self, r: RunPlan, prior: dict) -> None:
        from ..run import results_path

        out = self.out / r.dir
        res = results_path(out)
        if not res.is_file() or res.stat().st_size == 0:
            return
        hint = self._rerun_hint(prior, "the sizes of its runs")
        try:
            old = json.loads((out / "run.json").read_text(encoding="utf-8"))
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError):
            raise ConfigError(f"{out} holds results without a readable run.json, not a run of this reproduction: "
                              f"{hint}") from None
        if "rollouts" in old and old["rollouts"] != r.rollouts:
            raise ConfigError(f"{self.out} holds {r.key} with {old['rollouts']} rollouts, not the {r.rollouts} that "
                              f"these options ask for (--rollouts, --quick): {hint} for the new sizes "
                              f"(finished runs are never deleted)")
        want = {"driver": f"sim-{r.robot}", "strategy": r.strategy, "blanket": r.blanket, "seed": r.seed}
        for key, value in want.items():
            if key in old and old[key] != value:
                raise ConfigError(f"{out} holds a run of another configuration ({key} {old[key]!r}, not "
                                  f"{value!r}), not one of this reproduction's: {hint}")

    # -- running -------------------------------------------------------------
    def run(self) -> None:
        """Run the stages selected, skipping what is done.  plan.json (and the command it records) is written
        only once every check has passed, as the first stage starts: an invocation refused leaves it as it was."""
        self.check()
        self.wall = dict(self._old_plan().get("wall_s") or {})  # a resumed reproduction adds to its stages' times
        self.wall.pop("total", None)
        self._write_plan()
        for experiment in self.experiments:
            t0 = time.perf_counter()
            if experiment == "learning":
                self._learning()
            else:
                if experiment == "rgb" and not (self.rgb_dir / "grasp.pt").is_file():
                    raise ConfigError(f"the rgb experiment needs the RGB network {self.rgb_dir / 'grasp.pt'}: "
                                      "run the learning experiment first (--experiments learning,rgb)")
                for r in runs_of(experiment, self.sizes, str(self.rgb_dir / "grasp.pt")):
                    self._run(r)
            self.wall[experiment] = self.wall.get(experiment, 0.0) + time.perf_counter() - t0
            self._write_plan()

    def _run(self, r: RunPlan) -> None:
        from ..run import Overrides, Progress, resolve, run_task
        from ..trees import load

        out = self.out / r.dir
        task = load(self.trees / r.tree)
        params = {"model": r.model} if r.model else None
        spec = resolve(task, Overrides(driver=f"sim-{r.robot}", strategy=r.strategy, blanket=r.blanket,
                                       rollouts=r.rollouts, seed=r.seed, out=str(out), params=params))
        done = _finished(out)
        if done >= r.rollouts:
            self.say(f"{r.key}: done ({done} rollouts)")
            return
        self.say(f"{r.key}: {r.rollouts - done} rollout(s) to run")
        result = run_task(task, spec, Progress(quiet=self.quiet), engine=self.engine,
                          existing="resume" if out.is_dir() else "refuse")
        if result.interrupted:
            raise KeyboardInterrupt

    def _learning(self) -> None:
        workers = (["--ray-address", self.engine.address] if self.engine is not None and self.engine.address
                   else ["--workers", str(self.engine.size if self.engine is not None else 1)])
        quiet = ["--quiet"] if self.quiet else []
        self.say(f"learning: the dataset in {self.data} ({self.sizes.frames} frames per robot)")
        _bedtask("collect", "--out", self.data, "--per-robot", self.sizes.frames, *workers, *quiet)
        models = _shipped_models()
        if not _holds_test_rollouts(self.data, models / "grasp.pt"):
            # a smaller dataset than the shipped networks' holds none of their held-out rollouts: a depth network
            # trained here, as the RGB one is, is evaluated instead (on its own held-out rollouts)
            models = self.depth_dir
            if not (models / "grasp.pt").is_file() or not (models / "success.pt").is_file():
                self.say("learning: a depth network trained on this dataset (bedtask train), for the evaluation")
                _bedtask("train", "--data", self.data, "--out", models, *self.sizes.train)
        self.evaluated = "shipped" if models == _shipped_models() else "trained"
        if not (self.eval_dir / "evaluation.json").is_file():
            self.say(f"learning: bedtask evaluate on the {self.evaluated} networks")
            _bedtask("evaluate", "--data", self.data, "--models", models, "--out", self.eval_dir, *self.sizes.evaluate)
        else:
            self.say(f"learning: evaluation done ({self.eval_dir / 'evaluation.json'})")
        self._unseen(models, [*workers, *quiet])
        if not (self.rgb_dir / "grasp.pt").is_file():
            self.say("learning: the RGB grasp network (bedtask train --input rgb)")
            _bedtask("train", "--data", self.data, "--out", self.rgb_dir, "--input", "rgb", *self.sizes.train)
        else:
            self.say(f"learning: the RGB network is trained ({self.rgb_dir / 'grasp.pt'})")

    def _unseen(self, models: Path, collect_options: list[str]) -> None:
        """The test set from seeds no dataset of the networks in ``models`` used (:data:`UNSEEN_SEED` on, checked
        first), and ``bedtask evaluate --frames unseen`` on it; nothing where its evaluation is done."""
        done = self.unseen_dir / "evaluation.json"
        if done.is_file():
            self.say(f"learning: evaluation on unseen seeds done ({done})")
            return
        check_unseen_seeds(UNSEEN_SEED, used_rollouts(self.data, models))
        self.say(f"learning: the test set from unseen seeds in {self.unseen_data} ({self.sizes.unseen} frames per "
                 f"robot, seeds from {UNSEEN_SEED})")
        _bedtask("collect", "--out", self.unseen_data, "--per-robot", self.sizes.unseen, "--seed", UNSEEN_SEED,
                 *collect_options)
        self.say(f"learning: bedtask evaluate --frames unseen on the {self.evaluated} networks")
        _bedtask("evaluate", "--data", self.unseen_data, "--models", models, "--out", self.unseen_dir,
                 *self.sizes.evaluate, "--frames", "unseen")


def _bedtask(*argv) -> None:
    """Run ``bedtask ARGV`` in this process; a ConfigError naming the command where it fails."""
    from ..cli import main

    argv = [str(a) for a in argv]
    saved, sys.argv = sys.argv, ["bedtask", *argv]  # the commands record their own command line
    try:
        code = main(argv)
    finally:
        sys.argv = saved
    if code != 0:
        raise ConfigError(f"`bedtask {' '.join(argv)}` failed (exit status {code})")


def _finished(out: Path) -> int:
    """How many rollouts run folder ``out`` holds already (0 if none), its rows checked against its run.json
    as ``run --resume`` and the report check them (:func:`bedtask.run.read_run`: a bad row is a ConfigError)."""
    from ..run import read_run, results_path

    return len(read_run(out, warn=lambda _: None)) if results_path(out).is_file() else 0


def _record(checkpoint: Path) -> dict:
    import torch

    return torch.load(checkpoint, map_location="cpu", weights_only=False)


def _holds_test_rollouts(data: Path, checkpoint: Path) -> bool:
    """Whether dataset ``data`` holds any of the held-out rollouts of ``checkpoint``."""
    from ..learning.dataset import Dataset

    test = set((_record(checkpoint).get("split") or {}).get("test", ()))
    return any(s.rollout in test for s in Dataset.open(data))


def used_rollouts(data: Path | None, models: Path) -> dict[str, list[str]]:
    """The rollouts a dataset of the networks in ``models`` used, by where they are named: every rollout their
    checkpoints name (trained, validated or held out on) and every rollout of the dataset ``data``."""
    from ..learning.dataset import Dataset

    used = {str(data): Dataset.open(data).rollouts()} if data is not None else {}
    for name in ("grasp.pt", "success.pt"):
        if (models / name).is_file():
            rec = _record(models / name)
            split = rec.get("split") or {}
            used[str(models / name)] = [*(split.get("train") or ()), *(split.get("test") or ()),
                                        *(rec.get("validation") or ())]
    return used


def check_unseen_seeds(first: int, used: dict[str, list[str]]) -> None:
    """Refuse (a ConfigError, one line) a test set from seeds ``first`` on where a rollout of ``used``
    (:func:`used_rollouts`) has such a seed: a rollout id ends in its seed (``ROBOT-SSSSS``)."""
    seeds = [(int(m.group(1)), r, where) for where, rollouts in used.items() for r in rollouts
             if (m := re.search(r"-(\d+)$", str(r)))]
    if seeds and max(seeds)[0] >= first:
        seed, rollout, where = max(seeds)
        raise ConfigError(f"the unseen test set's seeds start at {first}, but {where} already uses seed {seed} "
                          f"(rollout {rollout}): its frames would not be unseen; use a dataset of fewer rollouts "
                          "(--frames, --data)")


def _trees() -> Path:
    from ..testing import PAPER_TREE

    return Path(PAPER_TREE).parent


def _shipped_models() -> Path:
    """The shipped networks' folder, relative to the working directory where it lies below it (as the
    evaluation's recorded command line, and so the report, show it)."""
    models = Path(__file__).resolve().parents[1] / "models"
    try:
        return models.relative_to(Path.cwd().resolve())
    except ValueError:
        return models
