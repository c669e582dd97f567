"""Coverage checkers: is the near side of the bed covered well enough to move on?

After every grasp-and-pull the robot decides whether the half of the bed it
stands at is done.  The paper trained a second network for this; a
:class:`CoverageChecker` is the pluggable decision, used by the behaviour
:class:`~bedtask.behaviours.CheckCoverage` and registered by name in
:data:`CHECKERS` (other packages add theirs through the ``bedtask.checkers`` entry-point group):

=======  ======================================================================
name     decision
=======  ======================================================================
image    the head camera's view of the near half of the bed top: blanket
         coverage by colour (:func:`bedtask.coverage.image_coverage` with the
         projected near-half rectangle as ``bed_polygon``) ``>= threshold``
truth    simulator truth (``obs.info["truth"]["side_coverage"]``, or the stub
         driver's ``obs.info["coverage"]``) ``>= threshold``; for diagnosis
learned  the paper's success network: its probability, from the depth image
         alone, that the near side is covered ``>= threshold`` (default 0.5)
=======  ======================================================================

A checker never raises: a failure to measure is a failed check with a reason.
"""

from __future__ import annotations

import abc
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .coverage import SHEET_HSV, image_coverage
from .errors import ConfigError
from .geometry import half_top_corners, project
from .nodespec import Param, described, params_problem, what_is
from .pickpoints.base import depth_problem
from .pickpoints.params import check_int, integer
from .registry import Registry
from .types import BedGeometry, Observation, Side


@dataclass(frozen=True)
class CheckResult:
    """One decision: ``passed``, the measured ``value`` (a coverage fraction, or ``None``
    if it could not be measured), the ``threshold`` it was compared with, and the ``reason``
    when it could not be measured."""

    passed: bool
    value: float | None
    threshold: float
    reason: str = ""
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        d: dict[str, Any] = {"passed": self.passed, "value": None if self.value is None else round(self.value, 6),
                             "threshold": self.threshold}
        if self.reason:
            d["reason"] = self.reason
        if self.info:
            d["info"] = self.info
        return d


def _threshold_problem(value) -> str | None:
    """Why ``value`` is not a threshold (a fraction in [0, 1]), or ``None``: the rule of every ``threshold``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        return f"must be a coverage fraction in [0, 1], got {value!r}"
    return None


def threshold_param(default: float, doc: str) -> Param:
    """A checker's ``threshold`` parameter (checked by :func:`_threshold_problem`, in YAML and when built)."""
    return Param("float", default, doc, check=described(_threshold_problem, "in [0, 1]"))


def _check_threshold(threshold) -> float:
    problem = _threshold_problem(threshold)
    if problem:
        raise ConfigError(f"threshold {problem}")
    return float(threshold)


class CoverageChecker(abc.ABC):
    """Decides from a head-camera observation whether the near side is covered enough.

    ``PARAMS`` declares the constructor's keyword arguments as :class:`~bedtask.nodespec.Param` specs, as
    node types and strategies do (listed by ``bedtask nodes``; ``tests/test_params.py`` keeps them equal to
    the constructor's signature).
    """

    name = "checker"
    PARAMS: dict[str, Param] = {"threshold": threshold_param(0.9, "the near side's coverage that passes")}
    #: what :meth:`measure` returns: ``"coverage"`` (a fraction of the near half) or ``"probability"``
    quantity = "coverage"

    def describe(self, value: float) -> str:
        """``value`` against the threshold, for messages: ``85.1% >= 90%`` or ``P(covered) 0.12 < 0.50``."""
        op = ">=" if value >= self.threshold else "<"
        if self.quantity == "probability":
            return f"P(covered) {value:.2f} {op} {self.threshold:.2f}"
        return f"{100 * value:.1f}% {op} {100 * self.threshold:.0f}%"

    def __init__(self, threshold: float = 0.9) -> None:
        self.threshold = _check_threshold(threshold)

    @abc.abstractmethod
    def measure(self, obs: Observation, side: Side, bed: BedGeometry) -> float:
        """The near side's coverage fraction; may raise ``ValueError`` with the reason it cannot."""

    def check(self, obs: Observation, side: Side, bed: BedGeometry) -> CheckResult:
        """``measure() >= threshold``; never raises."""
        try:
            value = float(self.measure(obs, Side.parse(side), bed))
        except Exception as exc:  # noqa: BLE001 - a checker must never raise into the tree
            msg = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
            return CheckResult(False, None, self.threshold, f"cannot measure coverage: {msg}")
        if not np.isfinite(value):
            return CheckResult(False, None, self.threshold, "cannot measure coverage: not a number")
        return CheckResult(value >= self.threshold, value, self.threshold)


class ImageChecker(CoverageChecker):
    """Coverage of the near half of the bed top in the head-camera image (registered as ``image``).

    Parameters: ``threshold`` (default 0.9), ``sheet_hsv`` (the sheet's colour
    range, :data:`bedtask.coverage.SHEET_HSV`), ``min_area`` (ignore uncovered
    specks under this fraction of the half, default 0.002).
    """

    name = "image"
    PARAMS = {
        "threshold": threshold_param(0.9, "the near half's coverage that passes"),
        "sheet_hsv": Param("list", SHEET_HSV, "the sheet's colour range, [[h, s, v], [h, s, v]] (OpenCV HSV)"),
        "min_area": Param("float", 0.002, "ignore uncovered specks under this fraction of the half"),
    }

    def __init__(self, threshold: float = 0.9, sheet_hsv=SHEET_HSV, min_area: float = 0.002) -> None:
        super().__init__(threshold)
        self.sheet_hsv = sheet_hsv
        self.min_area = float(min_area)

    def measure(self, obs: Observation, side: Side, bed: BedGeometry) -> float:
        uv, z = project(half_top_corners(bed, side), obs.intrinsics, obs.camera_pose)
        if not np.all(z > 0):
            raise ValueError("the near half of the bed is behind the camera")
        return image_coverage(obs.rgb, bed, bed_polygon=uv, sheet_hsv=self.sheet_hsv,
                              min_area=self.min_area).coverage


class TruthChecker(CoverageChecker):
    """Simulator truth of the near side's coverage (registered as ``truth``; sim and stub only)."""

    name = "truth"
    PARAMS = {"threshold": threshold_param(0.9, "the near side's coverage (simulator truth) that passes")}

    def measure(self, obs: Observation, side: Side, bed: BedGeometry) -> float:
        info = obs.info or {}
        truth = info.get("truth")
        if isinstance(truth, dict) and "side_coverage" in truth:
            return float(truth["side_coverage"])
        if "coverage" in info:
            return float(info["coverage"])
        raise ValueError("no simulator truth in the observation")


#: The ``learned`` checker's probability is rounded to this many decimals (those of :meth:`CheckResult.to_dict`)
#: before it is compared with the threshold.
PROBABILITY_DECIMALS = 6


class LearnedChecker(CoverageChecker):
    """The paper's success network (registered as ``learned``): is the near side covered, from depth alone?

    Parameters: ``model`` (path to a success-network checkpoint written by ``bedtask
    train``; default ``None``: the shipped ``bedtask/models/success.pt``),
    ``threshold`` (default 0.5: the probability from which the side counts as
    covered) and ``threads`` (torch threads for inference, default 1, as the
    ``learned`` pick-point strategy; the previous setting is restored).
    :meth:`measure` returns the network's probability that the near side is covered
    enough, rounded to :data:`PROBABILITY_DECIMALS` (the record's precision: the side is decided on the value
    the record shows; the network computes in double precision, so that value is the same on every CPU);
    the network was trained on views from both sides, so ``side`` does not
    change its input. The checkpoint is loaded and checked whole when the checker is built (a
    missing, damaged or wrong file is a one-line ``ConfigError`` naming it; :meth:`check_camera` refuses a
    camera of another size); torch is imported only then.
    """

    name = "learned"
    quantity = "probability"
    PARAMS = {
        "model": Param("str", None, "a success-network checkpoint written by `bedtask train` (null: the shipped "
                       "bedtask/models/success.pt)", nullable=True),
        "threshold": threshold_param(0.5, "the network's probability from which the side counts as covered"),
        "threads": integer(1, "torch threads for inference (the previous setting is restored)", lo=1),
    }

    def __init__(self, model: str | os.PathLike | None = None, threshold: float = 0.5, threads: int = 1) -> None:
        super().__init__(threshold)
        if model is not None and not isinstance(model, str | os.PathLike):
            raise ConfigError(f"model must be the path of a success-network checkpoint, got {model!r}")
        self.threads = check_int("", "threads", threads, lo=1)  # make_checker names the checker
        from .learning.model import load_model

        try:
            self.model = load_model(None if model is None else Path(model), kind="success")
        except ConfigError as exc:
            raise ConfigError(f"coverage checker 'learned': {exc}") from None
        self.model_path: Path = self.model.path

    def check_camera(self, camera) -> None:
        """Refuse, with a :class:`~bedtask.errors.ConfigError`, a camera whose depth images are not of the size
        the network was trained on (``camera``: a driver, its ``intrinsics`` or ``(width, height)``; a driver
        that does not say is not checked): call it when the run is built, before anything moves."""
        self.model.check_camera(camera, user="coverage checker 'learned'")

    def measure(self, obs: Observation, side: Side, bed: BedGeometry) -> float:
        if not isinstance(obs, Observation):
            raise ValueError(f"not an Observation: {type(obs).__name__}")
        obs.validate()
        problem = depth_problem(obs.depth)
        if problem:
            raise ValueError(problem)
        from .learning.model import torch_threads

        with torch_threads(self.threads):
            p = float(self.model.predict_covered([obs.depth])[0])  # refuses a size it was not trained on
        # decided on as recorded (CheckResult.to_dict's precision), so the decision and the record agree; the
        # network computes in double precision, so the rounded value is the same on every CPU
        return round(p, PROBABILITY_DECIMALS)

    def check(self, obs: Observation, side: Side, bed: BedGeometry) -> CheckResult:
        """``measure() >= threshold`` (never raises); ``info`` names the model and the inference time."""
        t0 = time.perf_counter()
        result = super().check(obs, side, bed)
        info = {**result.info, "model": self.model_path.name, "ms": round(1000.0 * (time.perf_counter() - t0), 2)}
        return replace(result, info=info)

    def __repr__(self) -> str:
        return f"LearnedChecker(model={str(self.model_path)!r}, threshold={self.threshold}, threads={self.threads})"


def _checker_problem(obj) -> str | None:
    """Why a loaded plug-in is not a checker: not a :class:`CoverageChecker` subclass, or bad ``PARAMS``."""
    if not (isinstance(obj, type) and issubclass(obj, CoverageChecker)):
        return f"is {what_is(obj)}, not a CoverageChecker subclass"
    return params_problem(getattr(obj, "PARAMS", None), obj)


#: Coverage checkers by name: the built-ins, the ``bedtask.checkers`` entry points (other packages'), any
#: registered from code; ``package.module:Class`` names one too.
CHECKERS = Registry("coverage checker", group="bedtask.checkers", check=_checker_problem)
CHECKERS.register("image", ImageChecker)
CHECKERS.register("truth", TruthChecker)
CHECKERS.register("learned", LearnedChecker)


def make_checker(name: str, **params: Any) -> CoverageChecker:
    """Build the checker registered as ``name`` (``ConfigError`` for an unknown name or parameter)."""
    try:
        return CHECKERS.create(name, **params)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"coverage checker {name!r}: {exc}") from None
