"""Testing kit: unit-test behaviours, strategies and trees on a scripted robot, in milliseconds.

What a test needs, without a simulator or a robot:

* :data:`PAPER_TREE` -- the paper's tree (``trees/bed_making.yaml``), shipped
  with bedtask; :func:`paper_tree` finds the other shipped task files;
* :func:`make_stub` -- the ``stub`` driver with a script of what each action
  does, in order: grasps that miss, slip, or succeed with a given coverage
  gain; moves that time out; head-camera frames that are synthetic, garbage, a
  dead camera or a saved image pair (see :mod:`bedtask_drivers.stub`);
* :func:`load_tree` -- a task file or YAML text, validated as
  ``bedtask validate`` does, set up on that driver with a strategy (a name or
  your own instance) and optional node substitutions, as a :class:`TreeRun`
  that the test ticks and inspects (status, blackboard, attempt records, the
  driver's actions and the tick of each);
* :func:`tick_until` -- tick a tree until its root ends, asserting the status;
* :func:`substitute` -- replace nodes by test doubles (``SUCCESS``,
  ``FAILURE``, ``RUNNING``, ``{running: N, then: STATUS}``, ``{statuses: [...]}``),
  as BehaviorTree.CPP's substitution rules do;
* :func:`run_scenario` / :func:`load_scenario` -- scenario files (what
  ``bedtask test`` runs): a tree, a driver script, substitutions and the
  expected outcome;
* :func:`check_driver` -- the conformance checker every driver must pass (in the spirit of Gymnasium's
  ``check_env``): it drives a :class:`~bedtask.manipulator.Manipulator` through the contract;
* the assertions :func:`assert_status`, :func:`assert_blackboard`,
  :func:`assert_attempts` and :func:`assert_actions`, whose messages say what
  happened instead.

Installing bedtask registers a pytest plugin (:mod:`bedtask.testing.plugin`)
with the fixtures ``bedtask_stub``, ``bedtask_tree`` and ``bedtask_blackboard``.
``docs/testing.md`` and ``docs/reference/testing.md`` have worked examples.

A misuse of the kit (an argument of the wrong type, shape or value, an unknown
name, a run ticked after ``close()``) raises one
:class:`~bedtask.errors.ConfigError`, whose message names the argument, what
was given and what was expected: ``load_tree``'s are its subclass
:class:`SetupError`, naming the step; a closed or detached run's tick is
:class:`NotLiveError` (also an ``AssertionError``).  An ``AssertionError``
otherwise means the tree did something else than the test expected.
"""

from ..run import clear_blackboard
from .arguments import NotLiveError, SetupError, UnknownNodeError, as_status
from .asserts import assert_actions, assert_attempts, assert_blackboard, assert_status, same
from .conformance import check_driver
from .harness import PAPER_TREE, TreeRun, load_tree, make_stub, paper_tree, tick_until
from .scenario import Scenario, ScenarioResult, load_scenario, run_scenario
from .substitution import Substitute, substitute

__all__ = [
    "PAPER_TREE", "NotLiveError", "Scenario", "ScenarioResult", "SetupError", "Substitute", "TreeRun",
    "UnknownNodeError", "as_status",
    "assert_actions", "assert_attempts", "assert_blackboard", "assert_status", "check_driver", "clear_blackboard",
    "load_scenario", "load_tree", "make_stub", "paper_tree", "run_scenario", "same", "substitute", "tick_until",
]
