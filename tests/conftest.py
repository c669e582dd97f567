"""Shared fixtures: a reset stub driver, one torch thread, the machine's cores for a module alone."""

import fcntl

import pytest

from bedtask.types import Side
from bedtask_drivers.stub import StubDriver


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


@pytest.fixture(scope="module")
def cores_to_ourselves(tmp_path_factory):
    """Hold the suite's lock on the CPU for a whole module: modules that keep both cores busy (rollouts on
    Ray workers) and modules that must react in real time (the ROS drivers' timeouts) take turns instead of
    starving each other on a 2-core machine.  Shared by every xdist worker of the session."""
    lock = tmp_path_factory.getbasetemp().parent / "cores.lock"
    with open(lock, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
