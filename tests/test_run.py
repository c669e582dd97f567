"""Task runs: output files, records, the tick log and its replay, the summary, interruption, the tick guard,
the command line; end-to-end on the simulated HSR and Fetch with the oracle strategy, reproducible by seed."""

import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import py_trees
import pytest

from bedtask import cli
from bedtask.run import (
    Overrides,
    Progress,
    format_summary,
    read_results,
    read_timing,
    replay,
    resolve,
    run_task,
    summarise,
)
from bedtask.trees import load
from bedtask_drivers.stub import StubDriver

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "trees" / "bed_making.yaml"
STUB = ROOT / "tests" / "data" / "trees" / "stub_truth.yaml"

ROLLOUT_KEYS = {"rollout", "seed", "robot", "strategy", "blanket", "coverage_start", "coverage_end", "grasps",
                "attempts", "robot_time", "status", "sides", "ticks"}
ATTEMPT_KEYS = {"side", "attempt", "pick_px", "pick_xyz", "target_xyz", "coverage_before", "coverage_after",
                "outcome", "failure_reason", "robot_time"}
#: what depends on the machine's speed, kept apart in timing.jsonl
MACHINE_KEYS = {"wall_time", "ms"}


def _machine_keys(x) -> set[str]:
    if isinstance(x, dict):
        return (set(x) & MACHINE_KEYS).union(*(_machine_keys(v) for v in x.values()))
    if isinstance(x, list):
        return set().union(*(_machine_keys(v) for v in x))
    return set()


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def _without_wall_times(x):
    if isinstance(x, dict):
        return {k: _without_wall_times(v) for k, v in x.items() if k != "wall_time"}
    if isinstance(x, list):
        return [_without_wall_times(v) for v in x]
    return x


def _run(path, tmp_path, **over):
    task = load(path)
    spec = resolve(task, Overrides(out=str(tmp_path), **over))
    return run_task(task, spec)


# ---------------------------------------------------------------- stub runs


def test_stub_run_writes_every_file(tmp_path):
    res = _run(STUB, tmp_path)
    assert not res.interrupted and len(res.records) == 2
    for f in ("run.json", "results.jsonl", "timing.jsonl", "ticks.jsonl", "summary.md"):
        assert (tmp_path / f).is_file(), f
    recs = read_results(tmp_path)
    assert [r["rollout"] for r in recs] == [0, 1] and [r["seed"] for r in recs] == [0, 1]
    r = recs[0]
    assert ROLLOUT_KEYS <= set(r) and _machine_keys(recs) == set()  # the same bytes on any machine
    timing = read_timing(tmp_path)
    assert [t["rollout"] for t in timing] == [0, 1] and timing == res.timing
    assert timing[0]["wall_time"] > 0 and len(timing[0]["attempts"]) == len(r["attempts"])
    assert all(a["wall_time"] >= 0 for a in timing[0]["attempts"])
    assert "wall" in json.loads((tmp_path / "ticks.jsonl").read_text().splitlines()[1])
    assert r["robot"] == "stub" and r["strategy"] == "oracle" and r["blanket"] is None and r["status"] == "success"
    assert r["coverage_start"] == pytest.approx(0.6, abs=0.02) and r["coverage_end"] == pytest.approx(0.9, abs=0.02)
    # stub coverage 0.6 -> 0.7 -> 0.8 passes 0.75 on the bottom after two grasps, 0.9 on the top at once
    assert r["grasps"] == 3 and r["sides"] == {"bottom": {"attempts": 2, "grasps": 2, "covered": True},
                                               "top": {"attempts": 1, "grasps": 1, "covered": True}}
    assert r["robot_time"] == pytest.approx(3 * 18 + 32)
    for a in r["attempts"]:
        assert ATTEMPT_KEYS <= set(a)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["driver"] == "stub" and run["rollouts"] == 2
    # the code that ran: a commit id in a git checkout (None outside one)
    assert run["git_commit"] is None or (len(run["git_commit"]) == 40 and isinstance(run["git_dirty"], bool))


def test_same_seed_same_results(tmp_path):
    _run(STUB, tmp_path / "a")
    _run(STUB, tmp_path / "b")
    a, b = read_results(tmp_path / "a"), read_results(tmp_path / "b")
    assert _without_wall_times(a) == _without_wall_times(b)


def test_summary_table(tmp_path):
    res = _run(STUB, tmp_path)
    text = (tmp_path / "summary.md").read_text()
    assert text == res.summary
    assert "| oracle | stub | - | 2 | 0 | 2/2 | 4/4 | 59.8 ± 0.0 % |" in text and "grasps / rollout" in text
    relabel = [dict(r, attempts=[dict(a, strategy="random") for a in r["attempts"]]) for r in read_results(tmp_path)]
    rows = summarise(read_results(tmp_path) + relabel)  # labelled by what picked
    assert {r["strategy"] for r in rows} == {"oracle", "random"}
    assert "| random |" in format_summary(rows)


def test_tick_log_replays_as_text(tmp_path):
    _run(STUB, tmp_path, rollouts=1)
    lines = [json.loads(x) for x in (tmp_path / "ticks.jsonl").read_text().splitlines()]
    assert lines[0]["event"] == "rollout" and lines[-1] == {"event": "end", "rollout": 0, "status": "success",
                                                            "ticks": lines[-1]["ticks"]}
    out = io.StringIO()
    shown = replay(tmp_path, out=out)
    text = out.getvalue()
    assert shown > 5
    assert "== rollout 0 (seed 0)" in text and "GraspPull: INVALID -> RUNNING" in text
    assert "CheckCoverage: INVALID -> SUCCESS" in text and "ended success" in text
    out = io.StringIO()
    replay(tmp_path / "ticks.jsonl", tree=True, out=out)
    assert "Make the bed (stub)" in out.getvalue()


def test_a_run_without_records_summarises_the_same_and_keeps_none(tmp_path):
    """``keep_records=False`` (what ``bedtask run`` uses, so that its memory does not grow with --rollouts):
    no record is kept, and the summary made as the rows came is the one made from the files."""
    task = load(STUB)
    spec = resolve(task, Overrides(out=str(tmp_path), rollouts=5))
    res = run_task(task, spec, keep_records=False)
    assert res.records == [] and res.timing == [] and res.rollouts == 5
    from bedtask.run import with_timing

    again = format_summary(summarise(with_timing(read_results(tmp_path), read_timing(tmp_path))),
                           f"{STUB.name}: 5 rollout(s)")
    assert res.summary == again == (tmp_path / "summary.md").read_text()


def test_the_summary_statistics_are_the_mean_and_sample_deviation():
    import random
    import statistics

    rng = random.Random(0)
    xs = [rng.uniform(0, 1) for _ in range(1000)]
    rows = summarise([{"strategy": "s", "robot": "r", "blanket": None, "coverage_end": x} for x in xs]
                     + [{"strategy": "s", "robot": "r", "blanket": None, "coverage_end": None}])
    (m, sd), = [r["coverage_end"] for r in rows]
    assert rows[0]["rollouts"] == 1001
    assert m == pytest.approx(statistics.fmean(xs), abs=1e-12) and sd == pytest.approx(statistics.stdev(xs), abs=1e-12)
    (one,) = summarise([{"grasps": 3}])
    assert one["grasps"] == (3.0, 0.0) and all(v != v for v in one["coverage_end"])  # nan: none given


def test_images_are_written_when_asked(tmp_path):
    _run(STUB, tmp_path, rollouts=1, images=True)
    names = sorted(p.name for p in (tmp_path / "images").glob("*.png"))
    assert "r000_start_top.png" in names and "r000_end_top.png" in names
    assert "r000_bottom_a1_head.png" in names and "r000_bottom_a1_top.png" in names


def test_max_ticks_guard(tmp_path):
    res = _run(STUB, tmp_path, rollouts=1, max_ticks=5)
    (r,) = res.records
    assert r["status"] == "max_ticks" and r["ticks"] == 5
    assert r["coverage_end_by"] == "runner" and r["coverage_end"] is not None
    assert r["attempts"][-1]["status"] == "cancelled"


class _InterruptAt(Progress):
    """Sends ``sig`` to this process at the ``n``-th progress update."""

    def __init__(self, n, sig=signal.SIGINT):
        super().__init__(quiet=True)
        self.n, self.k, self.sig = n, 0, sig

    def update(self, *a, **k):
        self.k += 1
        if self.k == self.n:
            os.kill(os.getpid(), self.sig)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_keeps_finished_rollouts_and_cancels_the_running_action(tmp_path, sig):
    """Ctrl-C, or SIGTERM (``kill``, a service manager, a cluster's scheduler), between ticks."""
    task = load(STUB)
    spec = resolve(task, Overrides(out=str(tmp_path), rollouts=3))
    driver = StubDriver(grasp_polls=20)
    # rollout 0 takes about 70 updates; interrupt in the middle of rollout 1's first grasp
    res = run_task(task, spec, progress=_InterruptAt(0), driver=driver)  # n=0: never
    per_rollout = len((tmp_path / "ticks.jsonl").read_text().splitlines()) and res.records[0]["ticks"]
    res = run_task(task, spec, progress=_InterruptAt(per_rollout + 5, sig), driver=driver, existing="overwrite")
    assert res.interrupted and len(res.records) == 1
    assert len(read_results(tmp_path)) == 1
    assert driver.cancelled == 1 and ("cancel", "grasp_pull") in driver.calls
    assert "(interrupted)" in (tmp_path / "summary.md").read_text()
    assert json.loads((tmp_path / "ticks.jsonl").read_text().splitlines()[-1])["status"] == "interrupted"


def test_overrides_are_checked():
    task = load(PAPER)
    spec = resolve(task, Overrides(driver="stub", rollouts=2, seed=5))
    assert (spec.driver, spec.rollouts, spec.seed, spec.strategy) == ("stub", 2, 5, "oracle")
    with pytest.raises(Exception, match="--rollouts must be >= 1"):
        resolve(task, Overrides(rollouts=0))
    with pytest.raises(Exception, match="--driver: unknown driver 'stb'; did you mean 'stub'"):
        resolve(task, Overrides(driver="stb"))


def test_params_override_the_run_strategy_parameters():
    task = load(PAPER)
    task.run.strategies = {"analytic": {"min_height": 0.02, "filter_px": 5}}
    spec = resolve(task, Overrides(strategy="analytic", params={"min_height": 0.03}))
    assert spec.strategies["analytic"] == {"min_height": 0.03, "filter_px": 5}
    assert task.run.strategies["analytic"] == {"min_height": 0.02, "filter_px": 5}  # the file's, unchanged
    with pytest.raises(Exception, match=r"--param: strategy 'analytic' has no parameter 'min_hieght'; did you "
                                        r"mean 'min_height'\?"):
        resolve(task, Overrides(strategy="analytic", params={"min_hieght": 0.03}))


def test_cli_param_reaches_the_strategy(tmp_path):
    p = _cli("run", str(STUB), "--rollouts", "1", "--out", str(tmp_path), "--strategy", "random",
             "--param", "margin_px=7", "--quiet")
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "run.json").read_text())["strategy_params"] == {"margin_px": 7}


# ---------------------------------------------------------------- the command line


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "bedtask.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_run_on_the_stub(tmp_path):
    p = _cli("run", str(STUB), "--rollouts", "1", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "| oracle | stub |" in p.stdout and "rollout 0 (seed 0; 1/1 done): bed made" in p.stderr
    assert len(read_results(tmp_path)) == 1


@pytest.mark.parametrize("args,message", [
    (["run", "trees/bed_making.yaml", "--driver", "stb"], "error: --driver: unknown driver 'stb'; did you mean"),
    (["run", "trees/bed_making.yaml", "--strategy", "oracel", "--driver", "stub"],
     "error: --strategy: unknown pick-point strategy 'oracel'; did you mean 'oracle'?"),
    (["run", "trees/bed_making.yaml", "--rollouts", "x"], "argument --rollouts: invalid int value: 'x'"),
    (["run", "no/such.yaml"], "error: no/such.yaml: no such file"),
    (["run", "trees/bed_making.yaml", "--blanket", "tea", "--rollouts", "1"], "did you mean 'teal'"),
    (["run", "trees/bed_making.yaml", "--param", "snap"], "error: --param expects KEY=VALUE, got 'snap'"),
    (["run", "trees/bed_making.yaml", "--param", "hidden=[x"], "error: --param hidden: the value '[x' is not YAML"),
])
def test_cli_user_errors_are_one_line_with_exit_status_2(args, message, capsys, monkeypatch):
    """In this process (``bedtask.cli.main``, as the console script calls it); the first case also as a command
    of its own, for what only a fresh process shows (warnings at import, an uncaught exception's traceback)."""
    monkeypatch.chdir(ROOT)
    try:
        code = cli.main(args)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err and message in lines[0], err
    if args == ["run", "trees/bed_making.yaml", "--driver", "stb"]:
        p = _cli(*args)
        assert p.returncode == 2, (p.stdout, p.stderr)
        lines = p.stderr.splitlines()
        assert len(lines) == 1 and "Traceback" not in p.stderr and message in lines[0], p.stderr


def test_cli_show_validate_nodes_summary(tmp_path, capsys):
    assert cli.main(["show", str(PAPER)]) == 0
    assert "Make the top side" in capsys.readouterr().out
    assert cli.main(["show", str(PAPER), "--dot"]) == 0
    assert capsys.readouterr().out.startswith('digraph "bed_making"')
    assert cli.main(["show", str(PAPER), "--wiring", "--ascii"]) == 0
    assert "/bed/observation" in capsys.readouterr().out
    assert cli.main(["validate", str(PAPER), str(STUB)]) == 0
    assert capsys.readouterr().out.count(": ok (") == 2
    assert cli.main(["nodes"]) == 0
    assert "GraspPull" in capsys.readouterr().out
    _run(STUB, tmp_path, rollouts=1)
    assert cli.main(["summary", str(tmp_path)]) == 0 and "| oracle | stub |" in capsys.readouterr().out
    assert cli.main(["replay", str(tmp_path), "--rollout", "0"]) == 0 and "tick" in capsys.readouterr().out
    assert cli.main(["replay", str(tmp_path / "nothing")]) == 2


# ---------------------------------------------------------------- end to end in simulation


@pytest.mark.slow
@pytest.mark.parametrize("driver,robot", [("sim-hsr", "hsr"), ("sim-fetch", "fetch")])
def test_end_to_end_in_simulation_is_reproducible(driver, robot, tmp_path, capsys):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        code = cli.main(["run", str(PAPER), "--driver", driver, "--strategy", "oracle", "--rollouts", "1",
                         "--seed", "3", "--out", str(out), "--quiet"])
        assert code == 0
        outs.append(out)
    for f in ("run.json", "results.jsonl", "ticks.jsonl", "summary.md"):
        assert (outs[0] / f).is_file()
    (a,), (b,) = read_results(outs[0]), read_results(outs[1])
    assert ROLLOUT_KEYS <= set(a) and a["robot"] == robot and a["blanket"] == "white" and a["seed"] == 3
    assert a["status"] == "success" and 0.0 <= a["coverage_start"] <= 1.0 and 0.0 <= a["coverage_end"] <= 1.0
    assert 1 <= len(a["attempts"]) <= 8 and a["robot_time"] > 0
    for att in a["attempts"]:
        assert ATTEMPT_KEYS <= set(att)
    assert _without_wall_times(a) == _without_wall_times(b)
    assert f"| oracle | {robot} | white | 1 |" in capsys.readouterr().out
