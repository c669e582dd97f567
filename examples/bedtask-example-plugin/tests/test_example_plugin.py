"""The example plug-in's strategy, checker and node, tested with bedtask's testing kit on the stub robot.

Run with the plug-in installed next to bedtask: ``python -m pytest examples/bedtask-example-plugin/tests``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bedtask.checkers import make_checker
from bedtask.errors import ConfigError
from bedtask.pickpoints import make_strategy
from bedtask.testing import assert_attempts, assert_status, load_tree, make_stub, tick_until

TREE = Path(__file__).resolve().parents[1] / "tree.yaml"


def test_nearest_corner_picks_the_blanket_nearest_the_chosen_corner():
    stub = make_stub()  # its blanket lies over the head end of the bed
    obs = stub.observe()
    head = make_strategy("nearest-corner", {"end": "head"}).select(obs, "bottom")
    foot = make_strategy("nearest-corner", {"end": "foot"}).select(obs, "bottom")
    assert head.ok and foot.ok
    assert head.info["to_corner"] < 0.01 < foot.info["to_corner"]  # the blanket covers the head corner only
    assert foot.point.u > head.point.u  # the foot end is to the right in the bottom side's view


def test_nearest_corner_refuses_a_bad_end():
    with pytest.raises(ConfigError, match="end must be head or foot"):
        make_strategy("nearest-corner", {"end": "middle"})


@pytest.mark.parametrize("coverage, passed", [(0.2, False), (1.0, True)])
def test_blanket_depth_follows_the_blanket(coverage, passed):
    stub = make_stub({"coverage": [coverage]})
    result = make_checker("blanket-depth", threshold=0.5).check(stub.observe(), stub.side, stub.bed)
    assert result.passed is passed and abs(result.value - coverage) < 0.2


def test_the_tree_uses_all_three_and_settle_waits_its_ticks():
    run = load_tree(TREE, driver={"coverage": [0.6, 1.0]})
    tick_until(run)
    assert_status(run, "SUCCESS")
    assert_attempts(run, "bottom", 1, covered=True)
    attempt = run.attempt_records("bottom")[0]
    assert attempt["strategy"] == "nearest-corner" and attempt["check"]["checker"] == "blanket-depth"
    settle = next(n for n in run.root.iterate() if type(n).__name__ == "Settle")
    assert settle.waited == 2 and settle.status.name == "SUCCESS"
