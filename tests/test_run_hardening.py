"""Hardening of task runs (issue 22, items 1, 5, 6, 7): a waiting tree waits at its tick rate and limits mean
what they say; output faults are one line and leave no torn record; a rerun never destroys finished results
(--resume, --overwrite); replay and summary refuse malformed input in one line; and a fault-injection run
killed and resumed twice ends with every rollout recorded exactly once."""

import errno
import io
import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import py_trees
import pytest

from bedtask import cli
from bedtask import run as bedrun
from bedtask.errors import DriverFault
from bedtask.manipulator import ActionHandle
from bedtask.run import Overrides, read_results, read_timing, replay, resolve, run_task
from bedtask.trees import load
from bedtask.types import Side
from bedtask_drivers.stub import StubDriver

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "tests" / "data" / "trees" / "stub_truth.yaml"
PAPER = ROOT / "trees" / "bed_making.yaml"

HUMAN_TREE = f"""
run:
  driver: stub
  strategy: human
  rollouts: 1
  max_ticks: 1000
  strategies: {{human: {{timeout: 2, announce: false}}}}
tree:
  type: Sequence
  name: "One attempt"
  memory: true
  children:
    - type: Subtree
      file: {PAPER}
      use: make_side
      args: {{side: bottom, attempts: 1, checker: truth}}
"""


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def _run(path, out, existing="refuse", **over):
    task = load(path)
    spec = resolve(task, Overrides(out=str(out), **over))
    return run_task(task, spec, **({} if existing == "refuse" else {"existing": existing}))


def _main(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line_error(code, err, expect, status=2):
    lines = [ln for ln in err.splitlines() if not ln.startswith("note:")]
    assert code == status, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    assert expect in lines[0], lines[0]


def _no_wall(x):
    if isinstance(x, dict):
        return {k: _no_wall(v) for k, v in x.items() if k != "wall_time"}
    if isinstance(x, list):
        return [_no_wall(v) for v in x]
    return x


# ---------------------------------------------------------------- 1. a waiting tree waits at its tick rate


@pytest.mark.slow
def test_human_strategy_waits_its_timeout_at_the_tick_rate_not_burning_ticks(tmp_path):
    tree = tmp_path / "human.yaml"
    tree.write_text(HUMAN_TREE)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    res = _run(tree, tmp_path / "out")
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    (rec,) = res.records
    (attempt,) = rec["attempts"]
    print(f"\nhuman wait: {rec['ticks']} ticks, wall {wall:.2f} s, CPU {cpu:.2f} s = {100 * cpu / wall:.1f}% of wall")
    # the attempt ends by the person's timeout (2 s), not by max_ticks (1000 ticks, 50 s at the waiting period)
    assert rec["status"] == "success"  # the side was given up after its one attempt: the tree's own end
    assert attempt["status"] == "failure" and attempt["failure_reason"] == "no_pick_point"
    assert "no click within 2 s" in attempt["failure_detail"]
    assert 2.0 <= wall < 30 and rec["ticks"] < 1000
    assert cpu < 0.25 * wall  # the waiting ticks sleep: the core stays mostly idle (setup included)


def test_simulated_stub_runs_do_not_sleep(tmp_path, monkeypatch):
    slept, real_sleep = [], time.sleep

    def sleep(seconds):  # the run loop's own sleeps, not a subprocess's wait (git) or another thread's
        caller = sys._getframe(1).f_globals.get("__name__")
        (slept.append if (caller or "").startswith("bedtask.run") else real_sleep)(seconds)

    monkeypatch.setattr(time, "sleep", sleep)
    res = _run(STUB, tmp_path, rollouts=1)
    monkeypatch.undo()
    assert res.records[0]["status"] == "success" and slept == []  # as fast as it computes
    assert json.loads((tmp_path / "run.json").read_text())["tick_periods_s"] == {"every": 0.0, "waiting": 0.05}


def test_tick_period_pads_every_tick_and_max_wall_stops_a_rollout(tmp_path, capsys):
    res = _run(STUB, tmp_path / "a", rollouts=1, tick_period=0.01)
    (rec,), (timing,) = res.records, res.timing
    assert rec["status"] == "success" and timing["wall_time"] >= 0.01 * (rec["ticks"] - 1)
    code, out, err = _main(capsys, "run", STUB, "--rollouts", 1, "--out", tmp_path / "b", "--tick-period", 0.05,
                           "--max-wall", 0.5, "--quiet")
    assert code == 0, err
    (rec,), (timing,) = read_results(tmp_path / "b"), read_timing(tmp_path / "b")
    assert rec["status"] == "max_wall" and 0.5 <= timing["wall_time"] < 5 and rec["ticks"] <= 12
    code, out, err = _main(capsys, "run", STUB, "--out", tmp_path / "c", "--tick-period", -1)
    _one_line_error(code, err, "--tick-period must be >= 0 seconds")


# ---------------------------------------------------------------- 5. output faults


def _fake_full_disk(monkeypatch, name, after_lines):
    """``os.write`` to a file called ``name`` writes ``after_lines`` lines, then half a line, and comes up short."""
    real = os.write
    state = {"n": 0}

    def write(fd, data):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            target = ""
        if target.endswith(name):
            state["n"] += 1
            if state["n"] > after_lines:
                return real(fd, bytes(data)[: len(data) // 2])  # the disk filled up in mid-line
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)


def test_full_disk_leaves_whole_records_only_and_fails_in_one_line(tmp_path, monkeypatch, capsys):
    _fake_full_disk(monkeypatch, "results.jsonl", after_lines=1)
    code, out, err = _main(capsys, "run", STUB, "--rollouts", 3, "--out", tmp_path, "--quiet")
    monkeypatch.undo()
    _one_line_error(code, err, "No space left on device", status=1)
    assert "1 finished rollout(s) kept" in err and "--resume" in err
    raw = (tmp_path / "results.jsonl").read_bytes()
    assert raw.endswith(b"\n") and len(raw.splitlines()) == 1  # the half line was cut back off
    assert [r["rollout"] for r in read_results(tmp_path)] == [0]
    code, out, err = _main(capsys, "run", STUB, "--rollouts", 3, "--out", tmp_path, "--quiet", "--resume")
    assert code == 0, err
    assert [r["rollout"] for r in read_results(tmp_path)] == [0, 1, 2]


def test_read_only_output_folder_fails_in_one_line(tmp_path, monkeypatch, capsys):
    out = tmp_path / "ro"
    out.mkdir()
    real_os_open, real_io_open = os.open, io.open

    def refuse(path, flags_or_mode="r", *a, **k):
        p = str(path)
        writing = (isinstance(flags_or_mode, int) and flags_or_mode & (os.O_WRONLY | os.O_RDWR)) or (
            isinstance(flags_or_mode, str) and any(c in flags_or_mode for c in "wax+"))
        if writing and p.startswith(str(out)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), p)
        return (real_os_open if isinstance(flags_or_mode, int) else real_io_open)(path, flags_or_mode, *a, **k)

    monkeypatch.setattr(os, "open", refuse)
    monkeypatch.setattr(io, "open", refuse)
    code, _, err = _main(capsys, "run", STUB, "--rollouts", 1, "--out", out, "--quiet")
    monkeypatch.undo()
    _one_line_error(code, err, "Read-only file system", status=1)
    assert list(out.iterdir()) == []


def test_summary_skips_a_torn_last_line_but_names_a_corrupt_middle_one(tmp_path, capsys):
    _run(STUB, tmp_path, rollouts=2)
    res = tmp_path / "results.jsonl"
    whole = res.read_bytes()
    res.write_bytes(whole + whole.splitlines()[0][:40])  # a crash in mid-write of a third record
    code, out, err = _main(capsys, "summary", tmp_path)
    assert code == 0, err
    assert "| oracle | stub | - | 2 |" in out and "results.jsonl:3: a torn last line" in err
    res.write_bytes(whole.splitlines()[0][:40] + b"\n" + whole)
    code, out, err = _main(capsys, "summary", tmp_path)
    _one_line_error(code, err, "results.jsonl:1: not a JSON line")


# ---------------------------------------------------------------- 6. reruns, --resume, --overwrite


def test_a_rerun_into_the_same_out_is_refused_and_keeps_the_results(tmp_path, capsys):
    assert _main(capsys, "run", STUB, "--out", tmp_path, "--quiet")[0] == 0
    before = (tmp_path / "results.jsonl").read_bytes()
    code, out, err = _main(capsys, "run", STUB, "--out", tmp_path, "--quiet")
    _one_line_error(code, err, "already holds the results of a run: add --resume to continue it, or --overwrite")
    assert (tmp_path / "results.jsonl").read_bytes() == before
    code, out, err = _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--rollouts", 1, "--overwrite")
    assert code == 0, err
    assert [r["rollout"] for r in read_results(tmp_path)] == [0]


def test_overwrite_deletes_nothing_until_the_run_can_start(tmp_path, capsys):
    assert _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--rollouts", 2, "--images")[0] == 0
    kept = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    images = sorted(p.name for p in (tmp_path / "images").iterdir())
    assert images and "results.jsonl" in kept
    for bad in (["--strategy", "random", "--param", "margin_px=-5"],
                ["--strategy", "learned", "--param", f"model={tmp_path / 'nothing.pt'}"]):
        code, out, err = _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--overwrite", *bad)
        assert code == 2 and err.count("\n") == 1, err
        assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == kept  # nothing lost
        assert sorted(p.name for p in (tmp_path / "images").iterdir()) == images
    assert _main(capsys, "run", STUB, "--out", tmp_path, "--quiet", "--overwrite", "--rollouts", 1)[0] == 0
    assert not (tmp_path / "images").exists()  # the old run's images went with its results
    assert [r["rollout"] for r in read_results(tmp_path)] == [0]


def test_replay_of_a_results_file_says_what_it_is(tmp_path, capsys):
    _run(STUB, tmp_path, rollouts=1)
    code, out, err = _main(capsys, "replay", tmp_path / "results.jsonl")
    _one_line_error(code, err, "a rollout's result, not a tick line (replay reads a run folder or its ticks.jsonl)")


def test_resume_runs_only_the_missing_rollouts_with_their_seeds(tmp_path, capsys):
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert _main(capsys, "run", STUB, "--rollouts", 4, "--seed", 7, "--out", ref, "--quiet")[0] == 0
    assert _main(capsys, "run", STUB, "--rollouts", 4, "--seed", 7, "--out", out, "--quiet")[0] == 0
    lines = (out / "results.jsonl").read_bytes().splitlines(keepends=True)
    (out / "results.jsonl").write_bytes(b"".join(lines[:2]) + lines[2][:25])  # killed while writing rollout 2
    ticks = (out / "ticks.jsonl").read_text().splitlines(keepends=True)
    third = next(i for i, t in enumerate(ticks) if '"rollout": 2' in t and '"event": "rollout"' in t)
    (out / "ticks.jsonl").write_text("".join(ticks[:third + 5]))  # and its tick log in mid-rollout
    code, _, err = _main(capsys, "run", STUB, "--rollouts", 4, "--seed", 8, "--out", out, "--quiet", "--resume")
    _one_line_error(code, err, "--seed was 7, now 8")
    code, _, err = _main(capsys, "run", STUB, "--rollouts", 4, "--seed", 7, "--out", out, "--resume")
    assert code == 0, err
    assert "resuming: 2 of 4 rollout(s) already in" in err and "rollout 2 (seed 9; 3/4 done)" in err
    assert "rollout 0 (" not in err and "rollout 1 (" not in err  # rollouts 0 and 1 did not run again
    got, want = read_results(out), read_results(ref)
    assert [r["rollout"] for r in got] == [0, 1, 2, 3] and [r["seed"] for r in got] == [7, 8, 9, 10]
    assert _no_wall(got) == _no_wall(want)
    events = [json.loads(t) for t in (out / "ticks.jsonl").read_text().splitlines()]
    assert [e["rollout"] for e in events if e.get("event") == "rollout"] == [0, 1, 2, 3]
    assert [e["rollout"] for e in events if e.get("event") == "end"] == [0, 1, 2, 3]
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 7 and len(run["resumed"]) == 1
    assert "| oracle | stub | - | 4 |" in (out / "summary.md").read_text()


# ---------------------------------------------------------------- 7. malformed input to replay and summary


@pytest.mark.parametrize("line,expect", [
    (b"[1, 2]", "results.jsonl:2: not a rollout record: a JSON list, not an object"),
    (b'{"rollout": "x", "seed": 0}', "results.jsonl:2: not a rollout record: no integer 'rollout' and 'seed'"),
    (b'{"rollout": 1, "seed": 1, "strategy": ["a"]}', "results.jsonl:2: not a rollout record: 'strategy' is not"),
    (b'{"rollout": 1, "seed": 1, "grasps": "3"}', "results.jsonl:2: not a rollout record: 'grasps' is not a number"),
    (b'{"rollout": 1, "seed": 1, "sides": [1]}', "results.jsonl:2: not a rollout record: 'sides' is not"),
    (b'{"rollout": 1, "seed": 1, "coverage_end": "\xff\xfe"}', "results.jsonl:2: not UTF-8 text"),
])
def test_summary_refuses_wrong_shapes_and_bytes_in_one_line(tmp_path, capsys, line, expect):
    _run(STUB, tmp_path, rollouts=1)
    res = tmp_path / "results.jsonl"
    res.write_bytes(res.read_bytes() + line + b"\n" + res.read_bytes())
    code, out, err = _main(capsys, "summary", tmp_path)
    _one_line_error(code, err, expect)


@pytest.mark.parametrize("line,expect", [
    (b'"tick"', "ticks.jsonl:2: not a bedtask tick-log line: a JSON str, not an object"),
    (b'{"tick": 1, "robot_time": 0, "changes": [[99, "INVALID", "RUNNING", ""]]}', "a change [99,"),
    (b'{"tick": 1, "robot_time": 0, "changes": [[-1, "INVALID", "RUNNING", ""]]}', "a change [-1,"),
    (b'{"tick": "1", "robot_time": 0, "changes": []}', "a tick line needs an integer 'tick'"),
    (b'{"event": "rollout", "rollout": 5, "nodes": [{"i": 0, "name": "x", "parent": 3}]}', "node 0 of the"),
    (b'{"event": "end", "rollout": 0}', "an end line needs"),
    (b'{"tick": 1, "robot_time": 0, "changes": [], "x": "\xc3"}', "ticks.jsonl:2: not UTF-8 text"),
])
def test_replay_refuses_wrong_shapes_and_bytes_in_one_line(tmp_path, capsys, line, expect):
    _run(STUB, tmp_path, rollouts=1)
    ticks = tmp_path / "ticks.jsonl"
    lines = ticks.read_bytes().splitlines(keepends=True)
    ticks.write_bytes(lines[0] + line + b"\n" + b"".join(lines[1:]))
    code, out, err = _main(capsys, "replay", tmp_path, "--tree")
    _one_line_error(code, err, expect)


def test_replay_of_a_missing_rollout_names_those_present(tmp_path, capsys):
    _run(STUB, tmp_path, rollouts=2)
    code, out, err = _main(capsys, "replay", tmp_path, "--rollout", 99)
    _one_line_error(code, err, "no rollout 99 in this tick log (rollouts: 0-1)")
    assert out == ""
    with (tmp_path / "ticks.jsonl").open("ab") as fh:
        fh.write(b'{"tick": 3, "robot_ti')  # torn by a crash: skipped with a note
    code, out, err = _main(capsys, "replay", tmp_path, "--rollout", 1)
    assert code == 0 and "== rollout 1 (seed 1)" in out and "a torn last line" in err


def test_summary_counts_a_run_given_twice_once(tmp_path, capsys):
    _run(STUB, tmp_path, rollouts=2)
    code, out, err = _main(capsys, "summary", tmp_path, tmp_path / "results.jsonl", str(tmp_path) + "/")
    assert code == 0 and "| oracle | stub | - | 2 |" in out, out


# ---------------------------------------------------------------- fault injection, killed and resumed


class FaultyStub(StubDriver):
    """The stub with faults injected at random, seeded by the rollout's seed: moves and grasp-pulls refused
    with a fault or never finishing (their handles time out), grasps that miss, slip or fault, and cameras
    that fail or return garbage (NaN depth, wrong shapes, no observation at all)."""

    name = "faulty-stub"

    def __init__(self, rate: float = 0.3, **kw) -> None:
        super().__init__(**kw)
        self.rate = float(rate)
        self.rng = np.random.default_rng(0)

    def reset(self, seed=None, side=Side.BOTTOM):
        super().reset(seed=seed, side=side)
        self.rng = np.random.default_rng([int(seed or 0), 22])
        outcomes = ["success", "miss", "slip", "fault", "unreachable"]
        self.outcome_script = [str(o) for o in self.rng.choice(outcomes, size=12, p=[0.5, 0.15, 0.15, 0.1, 0.1])]

    def _fault(self) -> float | None:
        x = float(self.rng.random())
        return x / self.rate if x < self.rate else None

    @staticmethod
    def _never_finishes(step: float):
        t = 0.0
        while True:
            t += step
            yield "stuck", 0.5, t

    def start_move_to_side(self, side):
        f = self._fault()
        if f is not None and f < 0.4:
            raise DriverFault("injected: the base controller refused the goal")
        if f is not None and f < 0.8:
            return ActionHandle("move_to_side", self._never_finishes(8.0), timeout=40.0)
        return super().start_move_to_side(side)

    def start_grasp_pull(self, grasp_point, target):
        f = self._fault()
        if f is not None and f < 0.3:
            raise DriverFault("injected: the arm controller is not responding")
        if f is not None and f < 0.6:
            return ActionHandle("grasp_pull", self._never_finishes(6.0), on_cancel=self.release, timeout=30.0)
        return super().start_grasp_pull(grasp_point, target)

    def _garbage(self, obs):
        f = self._fault()
        if f is None:
            return obs
        kinds = [lambda o: replace(o, depth=np.full_like(o.depth, np.nan)),
                 lambda o: replace(o, depth=o.depth[:7, :5]),
                 lambda o: replace(o, rgb=o.rgb[..., 0]),
                 lambda o: replace(o, rgb=np.zeros((3, 3, 3), np.float64), depth=np.zeros((2, 2))),
                 lambda o: replace(o, depth=np.full_like(o.depth, np.inf), rgb=np.full_like(o.rgb, 255)),
                 lambda o: None]
        k = int(f * (len(kinds) + 1))
        if k >= len(kinds):
            raise DriverFault("injected: the camera timed out")
        return kinds[k](obs)

    def observe(self):
        return self._garbage(super().observe())

    def observe_top(self):
        return self._garbage(super().observe_top())


SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from bedtask.registry import DRIVERS
from test_run_hardening import FaultyStub
DRIVERS.register("faulty-stub", FaultyStub)
from bedtask import cli
sys.exit(cli.main(sys.argv[1:]))
"""


def _results_count(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


@pytest.mark.slow
def test_fault_injection_run_killed_and_resumed_twice_records_every_rollout_once(tmp_path):
    script = tmp_path / "faulty_run.py"
    script.write_text(SCRIPT.format(tests=str(ROOT / "tests")))
    out = tmp_path / "out"
    n = 100
    # --on-fault next: a faulted rollout is recorded as such and the run goes on (the default stops the run)
    argv = [sys.executable, str(script), "run", str(STUB), "--driver", "faulty-stub", "--rollouts", str(n),
            "--seed", "1000", "--out", str(out), "--quiet", "--on-fault", "next"]
    rnd = random.Random(22)
    stderr = []
    for k, (lo, hi) in enumerate([(5, 35), (45, 75)]):
        target = rnd.randint(lo, hi)
        proc = subprocess.Popen(argv + (["--resume"] if k else []), cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        deadline = time.monotonic() + 300
        while _results_count(out / "results.jsonl") < target and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(rnd.uniform(0.0, 0.2))  # a random point: mid-rollout, mid-tick or mid-write
        assert proc.poll() is None, proc.communicate()[1].decode()
        proc.send_signal(signal.SIGKILL)
        stderr.append(proc.communicate()[1].decode())
        print(f"\nkill {k + 1}: {_results_count(out / 'results.jsonl')} rollouts on disk")
    p = subprocess.run(argv + ["--resume"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    stderr.append(p.stderr)
    assert p.returncode == 0, p.stderr
    for e in stderr:
        assert "Traceback" not in e, e
    lines = (out / "results.jsonl").read_text(encoding="utf-8").splitlines()
    recs = [json.loads(x) for x in lines]
    assert sorted(r["rollout"] for r in recs) == list(range(n))  # each exactly once
    for r in recs:
        assert bedrun.record_problem(r) is None and r["seed"] == 1000 + r["rollout"] and r["robot"] == "faulty-stub"
        assert r["status"] in ("success", "failure", "max_ticks", "fault")
        assert r["ticks"] >= 1 and len(r["attempts"]) <= 6  # 4 on the bottom side, 2 on the top
    reasons = {a["failure_reason"] for r in recs for a in r["attempts"]} | {
        (r.get("failure") or {}).get("reason") for r in recs} | {(r.get("fault") or {}).get("reason") for r in recs}
    assert {"driver_fault", "timeout", "grasp_slipped"} <= reasons, reasons
    # every record is the one an uninterrupted run gives for its seed
    ref_out = tmp_path / "ref"
    for r in rnd.sample(range(n), 8):
        task = load(STUB)
        spec = resolve(task, Overrides(out=str(ref_out / str(r)), rollouts=1, seed=1000 + r, on_fault="next"))
        (want,) = run_task(task, spec, driver=FaultyStub()).records
        got = next(x for x in recs if x["rollout"] == r)
        assert _no_wall({**got, "rollout": 0, "driver": "stub"}) == _no_wall(want), r
    assert replay(out, out=io.StringIO()) > 0
    events = [json.loads(t) for t in (out / "ticks.jsonl").read_text().splitlines()]
    assert sorted(e["rollout"] for e in events if e.get("event") == "end") == list(range(n))


def test_an_unknown_existing_mode_is_refused(tmp_path):
    task = load(STUB)
    spec = resolve(task, Overrides(out=str(tmp_path)))
    with pytest.raises(ValueError, match="existing must be one of"):
        run_task(task, spec, existing="append")
