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


@pytest.fixture(scope="module")
def one_torch_thread():
    """Run a module's networks on one torch thread (small networks; the other core stays free)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
