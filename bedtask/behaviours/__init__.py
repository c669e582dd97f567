"""The bed-making behaviours: py_trees nodes that drive a :class:`~bedtask.manipulator.Manipulator`.

=================  ==========================================================
behaviour          what it does (blackboard keys it writes)
=================  ==========================================================
MoveToSide         drive the base to a long side (``/bed/side``)
Perceive           capture a head-camera RGB-D observation (``/bed/observation``)
SelectPickPoint    ask a pick-point strategy for a pixel (``/bed/pick``)
GraspPull          grasp at the pick point's 3-D point and pull to the nearest
                   uncovered bed corner on this side (``/bed/grasp``)
CheckCoverage      is the near side covered enough? a pluggable checker (``/bed/check``)
MeasureCoverage    the paper's metric from the top-down camera (``/bed/coverage``)
RecordAttempt      decorator: one grasp attempt's record, appended to ``/bed/attempts``
=================  ==========================================================

Resources are injected the py_trees_ros way, through ``setup(**kwargs)``:
``BehaviourTree.setup(driver=..., strategy=..., images=...)`` hands every node
the driver (required), the run's pick-point strategy (for
:class:`SelectPickPoint`) and an optional :class:`~bedtask.media.ImageSink`.

Long actions follow the py_trees_ros action-client pattern
(:class:`DriverAction`): ``initialise`` starts the driver action, ``update``
polls it once per tick and returns ``RUNNING`` with the action's feedback as
``feedback_message``, and ``terminate`` cancels it only when the behaviour is
pre-empted (``new_status == INVALID``) while the action still runs.

Failures never raise into the tree.  A failing behaviour returns ``FAILURE``
and writes ``/bed/failure`` = ``{"node", "reason", "detail"}``, where
``reason`` is the short machine-readable word of :mod:`bedtask.errors`
(``grasp_missed``, ``grasp_slipped``, ``unreachable``, ``invalid_target``,
``driver_fault``, ``timeout``) or of the task (``no_pick_point``,
``not_covered``, ``no_observation``, ``cancelled``).

A :class:`~bedtask.errors.DriverFault` (the robot itself failed: an aborted or silent controller, a lost
camera, tf or master, a :class:`~bedtask.errors.DriverTimeout`) is no outcome of the task: the behaviour
that meets it latches it at ``/bed/fault`` = ``{type, reason, message, node}`` (:func:`latch_fault`; the
first one is kept) and fails; from then on no behaviour sends a goal or reads a sensor (each one that
would fails at once, recording nothing), :class:`RecordAttempt` records the attempt during which it
happened with status and outcome ``fault`` and opens no other, and the runner ends the rollout after that
tick (status ``fault``).

Every node declares its parameters (``PARAMS``) and blackboard ports
(``READS``/``WRITES``, port -> default key; see :mod:`bedtask.nodespec`), so
YAML trees are validated before they are built and a port can be moved to
another key with ``keys={port: key}``.

The package has one module per concept: :mod:`~bedtask.behaviours.base` (the namespace, the latched fault and
the set-up every node shares), :mod:`~bedtask.behaviours.action` (:class:`DriverAction`),
:mod:`~bedtask.behaviours.move` (:class:`MoveToSide`, :class:`Perceive`), :mod:`~bedtask.behaviours.select`,
:mod:`~bedtask.behaviours.grasp`, :mod:`~bedtask.behaviours.coverage` (:class:`CheckCoverage`,
:class:`MeasureCoverage`) and :mod:`~bedtask.behaviours.record` (:class:`RecordAttempt`).
"""

from __future__ import annotations

from .action import DriverAction
from .base import (
    FAULT_KEY,
    NAMESPACE,
    BedBehaviour,
    BlackboardNode,
    fault_record,
    jsonable,
    latch_fault,
    latched_fault,
)
from .coverage import CheckCoverage, MeasureCoverage, measure_top_coverage
from .grasp import GraspPull
from .move import MoveToSide, Perceive
from .record import RecordAttempt, attempt_label
from .select import SelectPickPoint

#: Behaviour classes usable from YAML, by type name (bedtask.trees registers each by name, lazily).
BEHAVIOURS: dict[str, type] = {
    "MoveToSide": MoveToSide,
    "Perceive": Perceive,
    "SelectPickPoint": SelectPickPoint,
    "GraspPull": GraspPull,
    "CheckCoverage": CheckCoverage,
    "MeasureCoverage": MeasureCoverage,
}

#: Task decorators usable from YAML.
DECORATORS: dict[str, type] = {"RecordAttempt": RecordAttempt}

__all__ = [
    "BEHAVIOURS", "DECORATORS", "FAULT_KEY", "NAMESPACE", "BedBehaviour", "BlackboardNode", "CheckCoverage",
    "DriverAction", "GraspPull", "MeasureCoverage", "MoveToSide", "Perceive", "RecordAttempt", "SelectPickPoint",
    "attempt_label", "fault_record", "jsonable", "latch_fault", "latched_fault", "measure_top_coverage",
]
