"""Ray at scale (bedtask.run.parallel): a bounded window of tasks in flight, so that a million rollouts start
as fast as ten and Ctrl-C ends them at once, keeping every finished row; an unreachable cluster refused in
bounded time; ``--workers`` checked the same way by every command and capped at the machine's cores; and a
local Ray that goes with its parent, leaving no process and no session folder behind."""

from __future__ import annotations

import io
import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("cores_to_ourselves")  # both cores: not beside the ROS tests
pytest.importorskip("ray")

from bedtask.cli import main  # noqa: E402
from bedtask.errors import ConfigError  # noqa: E402
from bedtask.run.parallel import Engine, cores, local_workers  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "trees" / "bed_making.yaml"
BEDTASK = str(Path(sys.executable).with_name("bedtask"))


@pytest.fixture(scope="module")
def engine(cores_to_ourselves, ray_engine):
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # _square, for the workers
    return ray_engine


@pytest.fixture
def short_tmp():
    """A temporary folder with a short path, for a Ray's session (its socket paths are at most 107 bytes)."""
    path = tempfile.mkdtemp(prefix="bt", dir="/tmp")
    yield Path(path)
    shutil.rmtree(path, ignore_errors=True)


def _square(shared, x):
    return shared["k"] * x * x


# -- 3. a bounded window ---------------------------------------------------------------------------------
def test_ordered_takes_its_items_a_window_at_a_time(engine):
    consumed = []

    def items():  # many: submitting them all up front would take long and hold them all
        for x in range(100_000):
            consumed.append(x)
            yield x

    tasks = engine.ordered(_square, {"k": 3}, items(), window=4)
    got = list(itertools.islice(tasks.results(), 10))
    assert got == [(x, 3 * x * x) for x in range(10)]
    assert len(consumed) <= 10 + 4  # what was taken, and at most a window ahead
    assert len(tasks.refs) <= 4
    tasks.cancel()
    assert not tasks.refs


def test_ordered_over_an_endless_stream_and_to_its_end(engine):
    tasks = engine.ordered(_square, {"k": 1}, itertools.count(), window=3)
    assert [r for _x, r in itertools.islice(tasks.results(), 7)] == [x * x for x in range(7)]
    tasks.cancel()
    assert list(engine.ordered(_square, {"k": 2}, iter(range(5))).results()) == [(x, 2 * x * x) for x in range(5)]
    assert list(engine.ordered(_square, {"k": 2}, []).results()) == []


def _children(pid: int) -> set[int]:
    """Every process below ``pid`` (its children, theirs, ...), as /proc shows them now."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                parent[int(d)] = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p and c not in found:
                found.add(c)
                todo.append(c)
    return found


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting for its parent to collect it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _stop_all(p: subprocess.Popen, pids: set[int]) -> None:
    """Clean up after a failed test: the run's process group and whatever was seen below it."""
    for pid in [p.pid, *pids]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.wait(10)


def _wait_rows(results: Path, p: subprocess.Popen, n: int, timeout: float) -> float:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and p.poll() is None:
        if results.is_file() and results.read_bytes().count(b"\n") >= n:
            return time.monotonic() - t0
        time.sleep(0.1)
    raise AssertionError(f"no {n} row(s) in {results} after {time.monotonic() - t0:.0f} s (rc {p.poll()})")


def _whole_rows_in_order(results: Path) -> list[int]:
    data = results.read_bytes()
    assert data.endswith(b"\n")
    rollouts = [json.loads(line)["rollout"] for line in data.decode().splitlines()]
    assert rollouts == sorted(set(rollouts)), "each row once, in rollout order"
    return rollouts


@pytest.mark.slow
def test_a_million_rollouts_start_at_once_and_ctrl_c_ends_them_keeping_every_row(tmp_path, short_tmp):
    out = tmp_path / "million"
    p = subprocess.Popen([BEDTASK, "run", str(PAPER), "--driver", "stub", "--rollouts", "1000000", "--workers", "2",
                          "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         start_new_session=True, env={**os.environ, "RAY_TMPDIR": str(short_tmp)})
    seen: set[int] = set()
    try:
        _wait_rows(out / "results.jsonl", p, 5, timeout=60)
        seen = _children(p.pid)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole foreground process group
        t0 = time.monotonic()
        p.wait(20)
        ended = time.monotonic() - t0
    except BaseException:
        _stop_all(p, seen | _children(p.pid))
        raise
    err = p.stderr.read().decode()
    assert p.returncode == 130, err[-2000:]
    assert ended < 10, f"Ctrl-C took {ended:.1f} s"
    rollouts = _whole_rows_in_order(out / "results.jsonl")
    assert len(rollouts) >= 5 and rollouts[:5] == list(range(5))
    assert "interrupted" in err


# -- 4. an unreachable cluster ---------------------------------------------------------------------------
def _join(address: str, timeout: str, tmp_path: Path) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    r = subprocess.run([BEDTASK, "run", str(PAPER), "--driver", "stub", "--rollouts", "2", "--ray-address", address,
                        "--out", str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "BEDTASK_RAY_CONNECT_TIMEOUT": timeout})
    return r, time.monotonic() - t0


def test_an_address_where_nothing_listens_is_one_line_at_once(tmp_path):
    with socket.socket() as s:  # a port of this machine that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r, took = _join(f"127.0.0.1:{port}", "3", tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: cannot join the Ray cluster at"), r.stderr
    assert took < 15
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_an_address_that_answers_but_is_not_ray_is_refused_in_bounded_time(tmp_path):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    conns = []

    def accept():  # accept and say nothing: not a Ray cluster
        while True:
            try:
                conns.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        r, took = _join(f"127.0.0.1:{server.getsockname()[1]}", "3", tmp_path)
    finally:
        server.close()
        for c in conns:
            c.close()
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1].startswith("error: cannot join the Ray cluster at"), r.stderr
    assert took < 40


def _engine_start(code: str, **env: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh process (this one may have a Ray running, which an engine would just use)."""
    return subprocess.run([sys.executable, "-c", "from bedtask.run.parallel import Engine\n" + code],
                          capture_output=True, text=True, timeout=120, env={**os.environ, **env})


def test_the_connect_timeout_is_checked():
    r = _engine_start("Engine(address='127.0.0.1:1').start()", BEDTASK_RAY_CONNECT_TIMEOUT="soon")
    assert "ConfigError: BEDTASK_RAY_CONNECT_TIMEOUT must be a number of seconds > 0, got 'soon'" in r.stderr
    with pytest.raises(ConfigError, match="connect_timeout"):
        Engine(address="127.0.0.1:1", connect_timeout=0)


def test_an_engine_with_a_short_connect_timeout_refuses_at_once():
    t0 = time.monotonic()
    r = _engine_start("Engine(address='127.0.0.1:1', connect_timeout=2).start()")
    assert "ConfigError: cannot join the Ray cluster at 127.0.0.1:1: nothing answers at 127.0.0.1:1" in r.stderr
    assert time.monotonic() - t0 < 15


# -- 5. --workers, the same everywhere ---------------------------------------------------------------------
@pytest.mark.parametrize("workers", ["0", "-1"])
@pytest.mark.parametrize("extra", [[], ["--strategy", "human"]])
def test_run_refuses_fewer_than_one_worker_as_collect_does(tmp_path, capsys, workers, extra):
    code = main(["run", str(PAPER), "--driver", "stub", "--rollouts", "1", "--workers", workers,
                 "--out", str(tmp_path / "o"), "--quiet", *extra])
    err = capsys.readouterr().err
    assert code == 2 and err == f"error: --workers must be a whole number of at least 1, got {workers}\n"
    assert not (tmp_path / "o").exists()
    assert main(["collect", "--out", str(tmp_path / "c"), "--per-robot", "1", "--workers", workers]) == 2
    assert capsys.readouterr().err == err


def test_workers_for_one_person_are_refused_as_asked_not_as_capped(tmp_path, capsys):
    assert main(["run", str(PAPER), "--driver", "stub", "--strategy", "human", "--workers", "1000",
                 "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == ("error: strategy 'human' cannot run rollouts in parallel "
                                       "(--workers 1, not 1000)\n")


def test_local_workers_checks_and_caps():
    notes = []
    assert local_workers(None, note=notes.append) is None
    assert local_workers(1, note=notes.append) == 1
    assert local_workers(cores(), note=notes.append) == cores()
    assert notes == []
    assert local_workers(1000, note=notes.append) == cores()
    assert notes == [f"note: --workers 1000: capped at {cores()}, the cores of this machine"]
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="whole number of at least 1"):
            local_workers(bad)


def test_run_caps_workers_at_the_cores_with_a_note(tmp_path, capsys, monkeypatch):
    import bedtask.run.api as run_api

    seen = {}

    def fake_run_task(task, spec, progress, engine=None, existing="refuse", **_):
        seen["workers"] = engine.workers
        raise ConfigError("stopped here")

    monkeypatch.setattr(run_api, "run_task", fake_run_task)
    monkeypatch.setattr(Engine, "start", lambda self: None)
    assert main(["run", str(PAPER), "--driver", "sim-hsr", "--rollouts", "5", "--workers", "1000",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"note: --workers 1000: capped at {cores()}, the cores of this machine" in err
    assert seen["workers"] == cores()


def test_collect_caps_workers_at_the_cores_with_a_note(tmp_path):
    from bedtask.learning.collect import CollectConfig, collect_engine

    stream = io.StringIO()
    e = collect_engine(tmp_path, CollectConfig(per_robot=100), workers=1000, stream=stream)
    assert stream.getvalue() == f"note: --workers 1000: capped at {cores()}, the cores of this machine\n"
    assert (e.workers if e is not None else 1) == cores()


def test_reproduce_checks_and_caps_workers_as_run_does(tmp_path, capsys, monkeypatch):
    import bedtask.reproduce.plan as plan
    import bedtask.reproduce.report as report

    seen = []

    class FakeReproduction:
        engine = None

        def __init__(self, *args, **kw):
            pass

        def check(self):
            pass

        def run(self):
            seen.append(self.engine)

    monkeypatch.setattr(plan, "Reproduction", FakeReproduction)
    monkeypatch.setattr(report, "write_report", lambda *a, **k: None)
    monkeypatch.setattr(Engine, "start", lambda self: None)
    args = ["reproduce", "--quick", "--out", str(tmp_path / "r"), "--report", str(tmp_path / "doc" / "r.md")]
    assert main([*args, "--workers", "0"]) == 2
    assert capsys.readouterr().err == "error: --workers must be a whole number of at least 1, got 0\n"
    assert main([*args, "--workers", "1000"]) == 0
    assert f"note: --workers 1000: capped at {cores()}, the cores of this machine" in capsys.readouterr().err
    assert seen and (seen[-1].workers if seen[-1] is not None else 1) == cores()


def test_the_engine_for_run_is_checked_before_anything_starts():
    from bedtask.run.api import engine_for

    with pytest.raises(ConfigError, match="at least 1"):
        engine_for("stub", "human", 3, workers=0)


# -- 6. nothing left behind --------------------------------------------------------------------------------
def _session_dirs(pids: set[int]) -> set[str]:
    """The Ray session folders named on the command lines of ``pids`` (the raylet's, the GCS's)."""
    found = set()
    for pid in pids:
        try:
            args = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        for a in args:
            for key in ("--session_dir=", "--session-dir="):
                if a.startswith(key):
                    found.add(a[len(key):])
    return found


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "collect"])
def test_a_killed_run_takes_its_local_ray_with_it(tmp_path, short_tmp, command):
    base = short_tmp
    if command == "run":
        argv = [BEDTASK, "run", str(PAPER), "--driver", "stub", "--rollouts", "100000", "--workers", "2",
                "--out", str(tmp_path / "o"), "--quiet"]
        started = tmp_path / "o" / "results.jsonl"
    else:
        argv = [BEDTASK, "collect", "--out", str(tmp_path / "c"), "--per-robot", "400", "--workers", "2", "--quiet"]
        started = None
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                         env={**os.environ, "RAY_TMPDIR": str(base)})
    seen: set[int] = set()
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120 and p.poll() is None:
            seen |= _children(p.pid)
            tasks = [q for q in seen if _alive(q) and Path(f"/proc/{q}/cmdline").read_bytes().startswith(b"ray::")
                     and b"_task" in Path(f"/proc/{q}/cmdline").read_bytes()]
            if tasks and (started is None or started.is_file()):
                break
            time.sleep(0.2)
        else:
            raise AssertionError("no task started")
        time.sleep(2)
        seen |= _children(p.pid)
        sessions = _session_dirs(seen)
        assert sessions, "no Ray session folder seen"
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and (any(_alive(q) for q in seen) or any(map(os.path.exists, sessions))):
            time.sleep(0.2)
        left = {q: Path(f"/proc/{q}/cmdline").read_bytes()[:60] for q in seen if _alive(q)}
        assert not left, f"still running 15 s after the parent was killed: {left}"
        assert not [s for s in sessions if os.path.exists(s)], "the session folder is still there"
        assert os.listdir(base) == [], "something of the run is left in the temporary folder"
    finally:
        _stop_all(p, {q for q in seen if _alive(q)})


def test_an_engine_removes_its_session_folder_at_close_and_a_stale_one_at_start(short_tmp):
    tmp_path = short_tmp
    stale = tmp_path / "bedtask-ray-1-stale"  # as a killed engine would leave it (its owner gone)
    (stale / "session_x").mkdir(parents=True)
    (stale / "owner").write_text("999999999 1\n")
    other = tmp_path / "somebody-else"  # not an engine's: left alone
    other.mkdir()
    code = ("from bedtask.run.parallel import Engine\n"
            "with Engine(workers=1) as e:\n"
            "    print(e.temp_dir, flush=True)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "RAY_TMPDIR": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-2000:]
    temp = Path(r.stdout.strip().splitlines()[-1])
    assert temp.parent == tmp_path and temp.name.startswith("bedtask-ray-")
    assert sorted(os.listdir(tmp_path)) == ["somebody-else"]
