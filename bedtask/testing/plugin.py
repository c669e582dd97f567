"""bedtask's pytest plugin (registered through the ``pytest11`` entry point: installing bedtask is enough).

Fixtures:

``bedtask_blackboard``
    clears the task's blackboard keys (``/bed/...``) before and after the test.
``bedtask_stub``
    a factory: ``bedtask_stub(outcomes=["miss", "success"], moves=["timeout"], ..., seed=0, side="bottom",
    base=None)`` returns the scripted ``stub`` driver, reset with ``seed`` at ``side`` (image paths of
    ``observations`` start at ``base``); the same as :func:`bedtask.testing.make_stub`.
``bedtask_tree``
    a factory: ``bedtask_tree(PAPER_TREE, driver={...}, strategy=..., substitutions={...})``
    (a path or YAML text; the arguments of :func:`bedtask.testing.load_tree`) returns a
    :class:`~bedtask.testing.TreeRun`, closed after the test.

bedtask itself is imported only when a fixture is used, so the plugin costs
other test suites nothing.
"""

from __future__ import annotations

import pytest


@pytest.fixture
def bedtask_blackboard():
    """Clear the task's blackboard keys before and after the test."""
    from bedtask.testing import clear_blackboard

    clear_blackboard()
    yield
    clear_blackboard()


@pytest.fixture
def bedtask_stub():
    """Factory of scripted stub drivers: ``bedtask_stub(**script, seed=0, side="bottom", base=None)``."""
    from bedtask.testing import make_stub

    def make(seed=0, side="bottom", base=None, **script):
        return make_stub(script, seed=seed, side=side, base=base)

    return make


@pytest.fixture
def bedtask_tree(bedtask_blackboard):
    """Factory of :class:`~bedtask.testing.TreeRun`: ``bedtask_tree(path_or_yaml, driver=..., strategy=...)``
    (see :func:`bedtask.testing.load_tree`); each run is closed after the test."""
    import inspect

    from bedtask.errors import ConfigError
    from bedtask.testing import load_tree
    from bedtask.trees.errors import suggest

    accepted = [p for p in inspect.signature(load_tree).parameters if p != "source"]
    runs = []

    def make(source, **kwargs):
        for key in kwargs:
            if key not in accepted:
                raise ConfigError(f"bedtask_tree: unknown argument {key!r}{suggest(key, accepted)} (accepted: "
                                  f"{', '.join(accepted)})")
        run = load_tree(source, **kwargs)
        runs.append(run)
        return run

    yield make
    for run in runs:
        run.close()
