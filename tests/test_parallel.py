"""Rollouts on Ray (bedtask.run.parallel): the same bytes with any number of workers, a killed worker's
rollout run again, nothing lost or written twice, and the refusals (one robot, one person)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("cores_to_ourselves")  # both cores: not beside the ROS tests
pytest.importorskip("ray")

from bedtask.errors import ConfigError  # noqa: E402
from bedtask.run import Overrides, read_results, resolve, run_task  # noqa: E402
from bedtask.run.output import RunFiles, sort_outputs  # noqa: E402
from bedtask.run.parallel import Engine, check_parallel, default_workers  # noqa: E402
from bedtask.trees import load  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "tests" / "data" / "trees" / "stub_truth.yaml"
PAPER = ROOT / "trees" / "bed_making.yaml"
LEARNED = ROOT / "trees" / "bed_making_learned.yaml"


def _run(path, out, engine=None, **over):
    task = load(path)
    spec = resolve(task, Overrides(out=str(out), **over))
    return run_task(task, spec, engine=engine)


@pytest.fixture(scope="module")
def engine(cores_to_ourselves, ray_engine):
    return ray_engine


def _files(out: Path) -> dict[str, bytes]:
    return {f: (out / f).read_bytes() for f in ("results.jsonl",)}


def test_two_workers_write_the_same_bytes_as_one_process(tmp_path, engine):
    one = _run(STUB, tmp_path / "one", rollouts=6)
    two = _run(STUB, tmp_path / "two", engine=engine, rollouts=6)
    assert two.workers == 2 and not two.interrupted
    assert _files(tmp_path / "one") == _files(tmp_path / "two")
    assert [r["rollout"] for r in read_results(tmp_path / "two")] == list(range(6))
    # the tick log: the same sections in the same order (only the wall clock differs)
    def sections(out):
        return [{k: v for k, v in json.loads(line).items() if k != "wall"}
                for line in (out / "ticks.jsonl").read_text().splitlines()]
    assert sections(tmp_path / "one") == sections(tmp_path / "two")
    assert len((tmp_path / "two" / "timing.jsonl").read_text().splitlines()) == 6
    assert one.records == two.records


def test_a_resumed_parallel_run_runs_only_what_is_missing(tmp_path, engine):
    _run(STUB, tmp_path / "ref", rollouts=5)
    task = load(STUB)
    spec = resolve(task, Overrides(out=str(tmp_path / "r"), rollouts=5))

    def stop_after_two(rec):
        if rec["rollout"] == 1:
            raise KeyboardInterrupt  # Ctrl-C after the second rollout

    first = run_task(task, spec, on_rollout=stop_after_two)
    assert first.interrupted and [r["rollout"] for r in first.records] == [0, 1]
    res = run_task(task, spec, engine=engine, existing="resume")
    assert res.resumed == 2 and [r["rollout"] for r in res.records] == list(range(5))
    assert (tmp_path / "r" / "results.jsonl").read_bytes() == (tmp_path / "ref" / "results.jsonl").read_bytes()


def _ray_workers(temp_dir: str) -> list[int]:
    """The pids of the worker processes running a rollout for the Ray whose session lives in ``temp_dir``
    (not another Ray's on this machine)."""
    procs = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                procs[int(d)] = (Path(f"/proc/{d}/cmdline").read_bytes(), Path(f"/proc/{d}/environ").read_bytes())
            except OSError:
                continue
    raylets = {str(pid).encode() for pid, (cmd, _) in procs.items()
               if b"raylet" in cmd.split(b"\0")[0] and temp_dir.encode() in cmd}
    return [pid for pid, (cmd, env) in procs.items() if cmd.startswith(b"ray::rollout_task")
            and any(f"RAY_RAYLET_PID={r.decode()}".encode() in env.split(b"\0") for r in raylets)]


def test_a_worker_killed_mid_rollout_is_run_again_and_nothing_is_lost_or_doubled(tmp_path, engine):
    ref = _run(STUB, tmp_path / "ref", rollouts=6)
    box = {}

    def go():
        box["res"] = _run(STUB, tmp_path / "killed", engine=engine, rollouts=6, tick_period=0.02)

    t = threading.Thread(target=go)
    t.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and time.monotonic() < deadline and t.is_alive():
        pids = _ray_workers(engine.temp_dir)
        if pids:
            killed = pids[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.05)
    t.join(120)
    assert killed is not None, "no worker was seen running a rollout"
    res = box["res"]
    assert not res.interrupted
    rows = (tmp_path / "killed" / "results.jsonl").read_bytes()
    assert rows == (tmp_path / "ref" / "results.jsonl").read_bytes()
    assert [r["rollout"] for r in res.records] == [r["rollout"] for r in ref.records] == list(range(6))


def test_rollouts_that_finished_out_of_order_are_put_back_in_order(tmp_path):
    out = tmp_path / "o"
    _run(STUB, out, rollouts=3)
    files = {k: out / f"{k}.jsonl" for k in ("results", "timing", "ticks")}
    before = {k: p.read_bytes() for k, p in files.items()}
    for p in files.values():  # rollout 2 written before 0 and 1, as after an interruption and a resume
        text = p.read_text()
        if p.name == "ticks.jsonl":
            parts = text.split('{"event": "rollout"')
            p.write_text("".join('{"event": "rollout"' + s for s in [parts[3], parts[1], parts[2]]))
        else:
            lines = text.splitlines(keepends=True)
            p.write_text(lines[2] + lines[0] + lines[1])
    sort_outputs(RunFiles(out))
    assert {k: p.read_bytes() for k, p in files.items()} == before


def test_one_robot_and_one_person_refuse_workers():
    from bedtask.pickpoints import STRATEGIES
    from bedtask.registry import DRIVERS

    with pytest.raises(ConfigError, match="drives one robot"):
        check_parallel("hsr", type("HSR", (), {"parallel_rollouts": False}), "oracle", None, 2)
    with pytest.raises(ConfigError, match="cannot run rollouts in parallel"):
        check_parallel("sim-hsr", DRIVERS.get("sim-hsr"), "human", STRATEGIES.get("human"), 2)
    assert default_workers(DRIVERS.get("stub"), STRATEGIES.get("oracle")) == 1
    assert default_workers(DRIVERS.get("sim-hsr"), STRATEGIES.get("human")) == 1
    assert default_workers(DRIVERS.get("sim-hsr"), STRATEGIES.get("oracle")) >= 1
    with pytest.raises(ConfigError, match="at least 1"):
        Engine(workers=0)


@pytest.mark.slow
def test_simulated_learned_rollouts_are_the_same_bytes_on_one_and_two_workers(tmp_path, engine, short_trees):
    """The real thing: MuJoCo, rendering and both networks in worker processes (a grasp a side)."""
    learned = short_trees / LEARNED.name
    _run(learned, tmp_path / "one", rollouts=2, driver="sim-hsr")
    _run(learned, tmp_path / "two", engine=engine, rollouts=2, driver="sim-hsr")
    assert _files(tmp_path / "one") == _files(tmp_path / "two")


@pytest.mark.slow
def test_a_small_reproduction_on_a_two_node_cluster(tmp_path, engine):
    """``ray start --head`` and a second ``ray start --address`` on this machine, each with its own temporary
    folder; the two share nothing but the output folder given on the command line."""
    import subprocess
    import sys

    from ray_cluster import cluster_env, two_node_cluster

    bedtask = str(Path(sys.executable).with_name("bedtask"))
    out = tmp_path / "repro"
    cluster = Path(tempfile.mkdtemp(prefix="raycl", dir="/tmp"))  # short: Ray's socket paths live under it
    try:
        with two_node_cluster(cluster) as address:
            r = subprocess.run([bedtask, "reproduce", "--experiments", "transfer", "--rollouts", "2", "--out",
                                str(out), "--report", str(tmp_path / "doc" / "reproduction.md"), "--ray-address",
                                address, "--quiet"], capture_output=True, text=True, env=cluster_env(cluster),
                               timeout=900)
    finally:
        shutil.rmtree(cluster, ignore_errors=True)
    assert r.returncode == 0, r.stderr[-2000:]
    nodes = set()
    for blanket in ("yb", "teal"):
        run = out / "runs" / "transfer" / "hsr" / blanket
        assert len(read_results(run)) == 2
        nodes |= {json.loads(line)["worker"]["node"] for line in (run / "timing.jsonl").read_text().splitlines()}
    assert len(nodes) == 2, nodes  # both nodes ran rollouts
    # the same rows as here (on this module's local Ray: the same bytes as one process, as tested above)
    _run(LEARNED, tmp_path / "here", engine=engine, rollouts=2, driver="sim-hsr", blanket="teal")
    assert (tmp_path / "here" / "results.jsonl").read_bytes() == \
        (out / "runs" / "transfer" / "hsr" / "teal" / "results.jsonl").read_bytes()
    text = (tmp_path / "doc" / "reproduction.md").read_text()
    assert "Other blankets" in text
