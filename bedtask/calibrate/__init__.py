"""Measuring and fitting the simulation against the paper: ``bedtask causes`` and ``bedtask calibrate``.

* :mod:`~bedtask.calibrate.factors` — the simulation choices (:data:`FACTORS`) as driver parameters;
* :mod:`~bedtask.calibrate.arms` — one arm (a method on a robot with some values, on some seeds) run by the run
  machinery into a folder of its own, and the figures of its rows;
* :mod:`~bedtask.calibrate.causes` — one factor at a time on the same seeds, paired effects with 95 % intervals;
* :mod:`~bedtask.calibrate.fit` and :mod:`~bedtask.calibrate.calibration` — the Optuna fit to the paper's HSR main
  result, judged on held-out figures, with its decision rule;
* :mod:`~bedtask.calibrate.cli` — the two commands' options.
"""

from .arms import Arm, figures_of, folder_runner, run_arm
from .causes import Causes, Effect, paired_interval
from .factors import FACTORS, Factor, driver_params, factor
from .fit import Decision, Target, decide, distance, fitted_targets, held_out_targets

__all__ = [
    "FACTORS", "Arm", "Causes", "Decision", "Effect", "Factor", "Target", "decide", "distance", "driver_params",
    "factor", "figures_of", "fitted_targets", "folder_runner", "held_out_targets", "paired_interval", "run_arm",
]
