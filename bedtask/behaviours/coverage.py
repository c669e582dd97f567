"""Coverage: :class:`CheckCoverage` (is the near side covered enough? a pluggable checker) and
:class:`MeasureCoverage` (the paper's metric, from the top-down camera; :func:`measure_top_coverage`)."""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from ..checkers import CHECKERS, CoverageChecker, make_checker
from ..coverage import image_coverage
from ..errors import DriverError, DriverFault, NoTopCamera
from ..manipulator import Manipulator
from ..nodespec import Param, between
from ..types import Observation
from .base import NAMESPACE, BedBehaviour, check_camera


class CheckCoverage(BedBehaviour):
    """Decide whether the near side is covered enough: ``SUCCESS`` if so, else ``FAILURE`` (``not_covered``).

    Takes a fresh head-camera observation and asks a coverage checker
    (:data:`bedtask.checkers.CHECKERS`: ``image`` by default, the head-camera
    view of the near half; ``truth`` in simulation).  Writes ``check`` =
    ``{checker, passed, value, threshold, says?, reason?, truth_side_coverage?}`` (``says``: the value
    against the threshold in words, e.g. ``85.1% < 90%`` or ``P(covered) 0.12 < 0.50``).
    """

    PARAMS = {
        "checker": Param("str", "image", "the coverage checker (see bedtask.checkers)",
                         check=CHECKERS.problem),
        "threshold": Param("float", 0.9, "what passes: the near side's coverage for image/truth, the success "
                           "network's probability for learned (null: the checker's own default)",
                           check=between(0.0, 1.0), nullable=True),
        "params": Param("mapping", None, "other parameters of the checker", nullable=True),
    }
    WRITES = {"check": f"{NAMESPACE}/check"}

    def __init__(self, name: str = "CheckCoverage", checker: str = "image", threshold: float | None = 0.9,
                 params: dict | None = None, keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        extra = dict(params or {})
        if threshold is not None:
            extra["threshold"] = threshold
        self.checker: CoverageChecker = make_checker(checker, **extra)
        self.checker_name = checker

    def setup(self, **kwargs: Any) -> None:
        """Take the driver; refuse a checker that cannot read its camera's images (before anything moves)."""
        super().setup(**kwargs)
        check_camera(self.checker, self.driver)

    def update(self) -> Status:
        if self.held():
            return self.halt()
        side = self.driver.side
        if side is None:
            return self.fail("driver_fault", "the robot is at no side of the bed")
        obs = self.observe()
        if isinstance(obs, Status):
            return obs
        result = self.checker.check(obs, side, self.driver.bed)
        record = {"checker": self.checker_name, **result.to_dict()}
        if result.value is not None:
            record["says"] = self.checker.describe(result.value)
        truth = (obs.info or {}).get("truth")
        if isinstance(truth, dict) and "side_coverage" in truth:
            record["truth_side_coverage"] = round(float(truth["side_coverage"]), 6)
        self.write("check", record)
        if result.value is None:
            return self.fail("not_covered", result.reason)
        self.feedback_message = f"{side.value} side {self.checker.describe(result.value)}"
        return Status.SUCCESS if result.passed else self.fail("not_covered", self.feedback_message)


def measure_top_coverage(driver: Manipulator) -> tuple[Observation, Any]:
    """``(top observation, CoverageResult)`` from the driver's top-down camera (``result.coverage``)."""
    top = driver.observe_top()
    if not isinstance(top, Observation):
        raise ValueError(f"the top-down camera returned {type(top).__name__}, not an Observation")
    top.validate()  # a malformed image is a ValueError, as the callers expect
    return top, image_coverage(top, driver.bed)


class MeasureCoverage(BedBehaviour):
    """The paper's metric: blanket coverage of the whole bed top from the top-down camera.

    Writes the fraction to ``coverage`` (move the port to ``/bed/coverage_start``
    or ``/bed/coverage_end`` in the tree; the runner reads those).  ``label``
    names the saved image when images are on.  ``FAILURE`` (``driver_fault``) if
    the camera or the measurement fails; a robot with no top-down camera
    (:class:`~bedtask.errors.NoTopCamera`) writes ``None`` and succeeds.
    """

    PARAMS = {"label": Param("str", "coverage", "name of the image saved with --images")}
    WRITES = {"coverage": f"{NAMESPACE}/coverage"}

    def __init__(self, name: str = "MeasureCoverage", label: str = "coverage",
                 keys: dict[str, str] | None = None) -> None:
        super().__init__(name, keys)
        self.label = label

    def update(self) -> Status:
        if self.held():
            return self.halt()
        try:
            top, result = measure_top_coverage(self.driver)
            coverage = result.coverage
        except NoTopCamera as exc:  # a real robot without one: say so, and go on
            self.write("coverage", None)
            self.feedback_message = f"coverage not measured: {exc}"
            return Status.SUCCESS
        except DriverFault as exc:
            return self.fault(exc)
        except DriverError as exc:
            return self.fail(exc.reason, str(exc))
        except ValueError as exc:
            return self.fail("driver_fault", f"cannot measure coverage: {exc}")
        self.write("coverage", round(float(coverage), 6))
        if self.images is not None:
            self.images.save(f"{self.label}_top", result.draw(top.rgb))
        self.feedback_message = f"coverage {100 * coverage:.1f}%"
        return Status.SUCCESS
