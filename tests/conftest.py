"""Shared fixtures: a reset stub driver."""

import pytest

from bedtask.types import Side
from drivers.stub import StubDriver


@pytest.fixture
def stub() -> StubDriver:
    """A default :class:`StubDriver`, reset at the bottom side."""
    driver = StubDriver()
    driver.reset(seed=0, side=Side.BOTTOM)
    return driver
