"""The suite's xdist scheduler (tests/conftest.py): the tests that take the machine's cores for themselves are
found from their modules' text alone, as the controller must (it collects nothing), and that reading agrees with
pytest's own fixture closure on every test of the session."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def suite_conftest(request):
    """tests/conftest.py as pytest loaded it."""
    here = Path(__file__).resolve().parent / "conftest.py"
    (mod,) = [p for p in request.config.pluginmanager.get_plugins() if getattr(p, "__file__", None) == str(here)]
    return mod


def _takers(conftest, tmp_path: Path, text: str):
    path = tmp_path / "test_x.py"
    path.write_text(text)
    return conftest.tests_taking_the_cores(path)


def test_a_module_wide_mark_takes_every_test_and_a_test_class_is_read_as_the_whole_module(suite_conftest, tmp_path):
    assert _takers(suite_conftest, tmp_path, 'pytestmark = pytest.mark.usefixtures("cores_to_ourselves")\n'
                                             "def test_a(): pass\n") is None
    (tmp_path / "b").mkdir()
    assert _takers(suite_conftest, tmp_path / "b", "class TestA:\n    def test_a(self, cores_to_ourselves): pass\n"
                   ) is None


def test_the_takers_by_argument_mark_and_fixture_chain(suite_conftest, tmp_path):
    text = """
import pytest

@pytest.fixture
def engine(cores_to_ourselves):
    yield

@pytest.fixture(scope="module")
def session(engine):
    yield

@pytest.fixture
def other(tmp_path):
    yield

def test_by_argument(tmp_path, cores_to_ourselves): pass

@pytest.mark.slow
@pytest.mark.usefixtures("cores_to_ourselves")
def test_by_mark(): pass

def test_through_fixtures(session): pass

def test_free(other, tmp_path): pass

@pytest.mark.usefixtures("other")
def test_free_too(): pass
"""
    assert _takers(suite_conftest, tmp_path, text) == {"test_by_argument", "test_by_mark", "test_through_fixtures"}


def test_the_reading_agrees_with_pytest_on_every_test_of_the_session(suite_conftest, request):
    """A test that takes the cores but is not read as such would run beside the ROS tests, or wait on the lock
    while its worker idles; one read as taking them without doing so lengthens the suite's one serial lane."""
    wrong = []
    for item in request.session.items:
        path = request.config.rootpath / item.nodeid.split("::")[0]
        takes = "cores_to_ourselves" in item.fixturenames
        if suite_conftest.takes_the_cores(path):
            takers = suite_conftest.tests_taking_the_cores(path)
            read = takers is None or item.originalname in takers
        else:
            read = False
        if read != takes:
            wrong.append(f"{item.nodeid}: {'takes' if takes else 'does not take'} the cores, read otherwise")
    assert not wrong, "\n".join(wrong)
