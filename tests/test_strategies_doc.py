"""The worked example of docs/reference/strategies.md runs as written."""

from __future__ import annotations

import re
from pathlib import Path

from pickpoint_scenes import render

from bedtask.pickpoints import STRATEGIES
from bedtask.types import Side

DOC = Path(__file__).resolve().parents[1] / "docs" / "reference" / "strategies.md"


def test_the_worked_example_registers_a_working_strategy():
    text = DOC.read_text()
    section = text[text.index("## Writing your own strategy"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert "nearest" not in STRATEGIES
    scope: dict = {}
    try:
        exec(compile(code, str(DOC), "exec"), scope)  # noqa: S102 - our own documentation
        strategy = scope["strategy"]
        assert strategy.name == "nearest" and strategy.min_height == 0.02
        hill = (0.1, -0.1, 0.06, 0.05)  # x, y, height, sigma
        r = strategy.select(render(Side.BOTTOM, bumps=[hill]), "bottom")
        assert r.ok and 0 < r.info["to_edge"] < 0.335
        assert strategy.select(render(Side.BOTTOM), "bottom").reason == "no blanket on this side"
        assert strategy.select(None, "bottom").reason == "not an Observation: NoneType"
    finally:
        STRATEGIES._entries.pop("nearest", None)
