"""Shared fixtures: a reset stub driver, one torch thread, the machine's cores for a module alone; and, under
``pytest -n N --dist loadfile``, the modules that take those cores handed to one worker back to back."""

import fcntl
import functools
import os
import re
import shutil
import tempfile
from collections import OrderedDict
from pathlib import Path

import pytest
import yaml

# headless rendering, as bedtask_drivers.sim.mujoco_gl sets it: before any test module imports mujoco itself
# (pytest.importorskip("mujoco") first in a worker picked GLFW, and creating a renderer then aborted)
os.environ.setdefault("MUJOCO_GL", "egl")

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


@pytest.fixture(scope="session", autouse=True)
def quick_click_server_stop():
    """The click servers of the tests (:class:`~bedtask.pickpoints.webclick.ClickServer`, the ``human`` strategy's)
    look for :meth:`stop` more often than by default: a test's server stops at once, not within its poll."""
    from bedtask.pickpoints.webclick import ClickServer

    default = ClickServer.poll_interval
    ClickServer.poll_interval = 0.005
    yield
    ClickServer.poll_interval = default


REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def short_trees(tmp_path_factory) -> Path:
    """A copy of the repository's ``trees/`` whose paper tree makes each side in at most one grasp attempt (its
    ``make_side`` default; 4 in ``trees/``), which ``bed_making_learned.yaml`` uses too: for the tests of what
    runs the trees (Ray's workers, a reproduction), not of how well the bed is made."""
    folder = tmp_path_factory.mktemp("trees")
    shutil.copytree(REPO / "trees", folder, dirs_exist_ok=True)
    paper = folder / "bed_making.yaml"
    doc = yaml.safe_load(paper.read_text())
    for arg in doc["subtrees"]["make_side"]["args"]:
        if isinstance(arg, dict) and "attempts" in arg:
            arg["attempts"] = 1
    paper.write_text(yaml.safe_dump(doc, sort_keys=False))
    return folder


RAY_WORKERS = 2  # the workers of the suite's local Ray (:func:`ray_engine`)


class SharedRay:
    """The one local Ray of an xdist worker (or of a plain run), kept from one module that asks for
    :func:`ray_engine` to the next (starting one costs seconds) and stopped before any other module runs, so
    that no module finds a Ray it did not ask for: :meth:`Engine.start <bedtask.run.parallel.Engine.start>`
    uses whatever Ray this process runs, whatever its settings."""

    def __init__(self) -> None:
        self.engine = None
        self.temp: str | None = None

    def get(self):
        """The running engine, checked: still this engine's Ray, of :data:`RAY_WORKERS` CPUs, every node alive
        (a module's tests kill Ray's workers); else stopped and started again."""
        if self.engine is not None and not self._healthy():
            self.stop()
        if self.engine is None:
            from bedtask.run.parallel import Engine

            self.temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths live under it
            self.engine = Engine(workers=RAY_WORKERS, temp_dir=self.temp)
            self.engine.start()
            assert self._healthy(), "the suite's local Ray did not start as asked"
        return self.engine

    def _healthy(self) -> bool:
        import ray

        e = self.engine
        try:
            return (e._started and ray.is_initialized() and e.workers == RAY_WORKERS and e.temp_dir == self.temp
                    and ray.cluster_resources().get("CPU") == RAY_WORKERS
                    and all(n["Alive"] for n in ray.nodes()))
        except Exception:
            return False

    def stop(self) -> None:
        if self.engine is not None:
            engine, self.engine = self.engine, None
            engine.close()
        if self.temp is not None:
            shutil.rmtree(self.temp, ignore_errors=True)
            self.temp = None


@pytest.fixture(scope="session")
def shared_ray():
    """This process's :class:`SharedRay`, stopped at the end of the session."""
    ray = SharedRay()
    yield ray
    ray.stop()


def _uses_ray_engine(module: pytest.Module) -> bool:
    return any("ray_engine" in getattr(item, "fixturenames", ()) for item in module.session.items
               if item.getparent(pytest.Module) is module)


@pytest.fixture(scope="module", autouse=True)
def _no_ray_left_over(request, shared_ray):
    """A module that does not ask for :func:`ray_engine` starts with the shared Ray stopped."""
    if not _uses_ray_engine(request.node):
        shared_ray.stop()


@pytest.fixture(scope="module")
def ray_engine(shared_ray):
    """A local Ray of :data:`RAY_WORKERS` workers (:class:`bedtask.run.parallel.Engine`) for every test of a module
    that runs tasks on Ray in this process.  Shared with the next module that asks for it (:class:`SharedRay`,
    checked healthy first: a module whose tests kill Ray's workers cannot leave a broken Ray to the next);
    :func:`pytest_collection_modifyitems` runs those modules one after another."""
    pytest.importorskip("ray")
    engine = shared_ray.get()
    settings = (engine.workers, engine.max_retries, engine.ahead)
    yield engine
    assert (engine.workers, engine.max_retries, engine.ahead) == settings, "a test left the shared engine changed"


def pytest_collection_modifyitems(session, config, items):
    """The modules that ask for :func:`ray_engine` run one after another, where the first of them was (each
    module's tests in their order; every other test keeps its place), so that they share one start of Ray
    (:class:`SharedRay`)."""
    order: dict = {}
    for item in items:
        module = item.getparent(pytest.Module)
        if module is not None and module not in order and "ray_engine" in getattr(item, "fixturenames", ()):
            order[module] = len(order)
    if len(order) < 2:
        return
    grouped = sorted((i for i in items if i.getparent(pytest.Module) in order),
                     key=lambda i: order[i.getparent(pytest.Module)])  # stable
    out = []
    for item in items:
        if item.getparent(pytest.Module) not in order:
            out.append(item)
        elif grouped:
            out.extend(grouped)
            grouped = []
    items[:] = out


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


#: the xdist work unit of every test module that takes :func:`cores_to_ourselves`
CORES_UNIT = "the modules taking cores_to_ourselves"


@functools.cache
def _text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError:
        return ""


def takes_the_cores(path: Path) -> bool:
    """Whether the test module at ``path`` takes :func:`cores_to_ourselves` (its text names the fixture)."""
    return "cores_to_ourselves" in _text(path)


@functools.cache
def tests_taking_the_cores(path: Path) -> frozenset[str] | None:
    """The test functions of the module at ``path`` that take :func:`cores_to_ourselves`: by an argument, by
    ``usefixtures`` or through a fixture of the module that takes it; ``None`` where the whole module takes it (its
    ``pytestmark``) or where its text cannot be read that way (a class of tests, a syntax error)."""
    import ast

    try:
        tree = ast.parse(_text(path))
    except SyntaxError:
        return None
    takers = {"cores_to_ourselves"}

    def named(node) -> set[str]:  # the fixtures a function asks for: its arguments and its usefixtures marks
        names = {a.arg for a in node.args.args}
        for dec in node.decorator_list:
            if "usefixtures" in ast.unparse(dec):
                names |= {c.value for c in ast.walk(dec) if isinstance(c, ast.Constant) and isinstance(c.value, str)}
        return names

    functions = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name.startswith("Test"):
            return None
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "pytestmark" for t in node.targets) \
                and "cores_to_ourselves" in ast.unparse(node.value):
            return None
    fixtures = [f for f in functions if any("fixture" in ast.unparse(d) for d in f.decorator_list)]
    grown = True
    while grown:  # the module's fixtures that take it, directly or through one another
        more = {f.name for f in fixtures if named(f) & takers} - takers
        takers |= more
        grown = bool(more)
    return frozenset(f.name for f in functions if f.name.startswith("test") and named(f) & takers)


def slowness(path: Path) -> int:
    """How slow the test module at ``path`` is likely to be, from its text alone (the xdist controller collects
    nothing): a module marked slow as a whole first, then by its number of slow marks."""
    text = _text(path)
    whole = re.search(r"^pytestmark\s*=.*\bslow\b", text, re.MULTILINE) is not None
    return 1000 * whole + text.count("mark.slow")


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` with the tests that take :func:`cores_to_ourselves` as one work unit, handed out first,
    and the other files (a module's tests that do not take it among them: :func:`tests_taking_the_cores`) from the
    slowest (by :func:`slowness`) down.

    The modules taking the lock take turns on the cores anyway; as one unit they run back to back on one worker
    while the other workers run every other file, instead of a worker sitting on the lock until another one's
    module ends.  Plain loadfile hands out the files with the most tests first, so the long modules of a few
    tests came last and the run ended on one of them alone."""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    def rank(unit: str) -> tuple[bool, int]:
        return unit != CORES_UNIT, -slowness(config.rootpath / unit)

    class SlowFirst(LoadFileScheduling):
        ordered = False

        def _split_scope(self, nodeid: str) -> str:
            file = super()._split_scope(nodeid)
            path = config.rootpath / file
            if not takes_the_cores(path):
                return file
            takers = tests_taking_the_cores(path)
            test = nodeid.split("::")[1].split("[")[0] if "::" in nodeid else ""
            return CORES_UNIT if takers is None or test in takers else file

        def _assign_work_unit(self, node) -> None:
            if not self.ordered:  # once, the whole queue (sorted is stable: loadfile's order among equals)
                self.workqueue = OrderedDict((u, self.workqueue[u]) for u in sorted(self.workqueue, key=rank))
                self.ordered = True
            super()._assign_work_unit(node)

    return SlowFirst(config, log)
