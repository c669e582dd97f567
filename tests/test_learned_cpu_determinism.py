"""A learned run is the same on every CPU: its ``results.jsonl`` under two torch thread counts and instruction sets.

A float32 forward pass of the networks differs between instruction sets (ATen's kernels, oneDNN's convolutions)
and thread counts in its last bits; a rollout turned such a difference in a pick point into another grasp and
then into another rollout.  The predictions now compute in double precision, a heatmap's near-tied cells are
taken in a fixed order, the strategy acts on the whole pixel and the checker decides on its recorded precision.
The settings compared: the machine's best instruction set (``torch.backends.cpu.get_cpu_capability()``) with one
torch thread, against ``ATEN_CPU_CAPABILITY=default`` (and, on x86-64, oneDNN held to SSE4.1) with two.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from learning_data import tiny_checkpoint
from pickpoint_scenes import BED, render

from bedtask.checkers import make_checker
from bedtask.learning.heads import HeatmapHead
from bedtask.learning.model import SCORE_TIE
from bedtask.pickpoints import make_strategy
from bedtask.types import Side

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _settings() -> dict[str, tuple[dict, int]]:
    """Two settings of the CPU: (environment, torch threads)."""
    low = {"ATEN_CPU_CAPABILITY": "default"}
    if platform.machine().lower() in ("x86_64", "amd64"):
        low["ONEDNN_MAX_CPU_ISA"] = "SSE41"  # oneDNN's convolutions without AVX
    return {"best": ({}, 1), "default": (low, 2)}


def _env(extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA")}
    env.setdefault("MUJOCO_GL", "egl")
    return {**env, **extra}


def _side_by_side(cmds: dict[str, tuple[list[str], dict]], cwd: Path, timeout: float) -> dict[str, tuple]:
    """Run each ``name: (command, extra environment)`` at once, in processes of their own (the settings are the
    processes' own); ``name: (exit status, stdout, stderr)``."""
    procs = {name: subprocess.Popen(cmd, env=_env(env), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    cwd=cwd) for name, (cmd, env) in cmds.items()}
    try:
        outs = {name: p.communicate(timeout=timeout) for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    return {name: (procs[name].returncode, *outs[name]) for name in procs}


def test_the_two_settings_are_two_instruction_sets():
    """The subprocesses below do run on other kernels: ATen reports the capability it was given."""
    code = "import torch; print(torch.backends.cpu.get_cpu_capability())"
    caps = {name: subprocess.run([sys.executable, "-c", code], env=_env(env), capture_output=True, text=True,
                                 check=True, timeout=120).stdout.strip()
            for name, (env, _) in _settings().items()}
    assert caps["default"] == "DEFAULT"
    assert caps["best"] == torch.backends.cpu.get_cpu_capability()


_PREDICT = """
import json, sys
import numpy as np, torch
sys.path.insert(0, {tests!r})
from test_learning_shipped import _depths
from bedtask.learning.model import load_model
torch.set_num_threads({threads})
d = _depths()
g, s = load_model(kind="grasp"), load_model(kind="success")
print(json.dumps({{"points": g.predict_points(d).tolist(), "covered": s.predict_covered(d).tolist(),
                   "peak": g.predict_scores(d).max(axis=(1, 2)).tolist()}}))
"""


@pytest.mark.slow
def test_the_shipped_networks_predict_the_same_under_both_settings():
    out = {}
    for name, (code, stdout, stderr) in _side_by_side(
            {name: ([sys.executable, "-c", _PREDICT.format(tests=str(TESTS), threads=threads)], env)
             for name, (env, threads) in _settings().items()}, ROOT, 300).items():
        assert code == 0, stderr[-2000:]
        out[name] = {k: np.asarray(v) for k, v in json.loads(stdout.strip().splitlines()[-1]).items()}
    a, b = out["best"], out["default"]
    # far below what the task rounds to (0.01 px in the record, the whole pixel acted on, 1e-6 probabilities)
    np.testing.assert_allclose(a["points"], b["points"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a["covered"], b["covered"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["peak"], b["peak"], rtol=1e-9, atol=0)
    assert np.array_equal(np.round(a["points"], 2), np.round(b["points"], 2))
    assert np.array_equal(np.round(a["covered"], 6), np.round(b["covered"], 6))


@pytest.mark.slow
def test_a_learned_runs_results_are_byte_identical_under_both_settings(tmp_path, cores_to_ourselves, short_trees):
    """The learned tree with one grasp attempt a side (``short_trees``): every decision still by the networks."""
    cmds = {name: ([sys.executable, "-m", "bedtask.cli", "run", str(short_trees / "bed_making_learned.yaml"),
                    "--driver", "sim-hsr", "--rollouts", "2", "--workers", "1", "--quiet", "--out",
                    str(tmp_path / name), "--param", f"threads={threads}"], env)
            for name, (env, threads) in _settings().items()}
    results = {}
    for name, (code, _, stderr) in _side_by_side(cmds, tmp_path, 600).items():
        assert code == 0, stderr[-2000:]
        results[name] = (tmp_path / name / "results.jsonl").read_bytes()
    rows = [json.loads(line) for line in results["best"].splitlines()]
    assert len(rows) == 2 and all(a["strategy"] == "learned" for r in rows for a in r["attempts"])
    assert any(a["check"] and a["check"]["checker"] == "learned" for r in rows for a in r["attempts"])
    assert results["best"] == results["default"]


# ----------------------------------------------------------------------------- the decisions, perturbed


def test_near_tied_cells_are_taken_in_row_major_order_whatever_the_noise():
    """Two far-apart cells that score the same up to rounding: with :data:`SCORE_TIE` the first (row-major) wins
    under every perturbation of all scores by up to a hundredth of the tie (still far above the rounding of a
    double-precision forward pass), ten times their own difference; by the plain argmax the noise picks the cell."""
    head = HeatmapHead(8, (28, 28)).double()
    noise = SCORE_TIE / 100
    base = torch.full((1, 28, 28), -5.0, dtype=torch.float64)
    base[0, 4, 20], base[0, 22, 3] = 2.0, 2.0 + noise / 10  # the second a hair higher
    first = ((20 + 0.5) / 28 - 0.5, (4 + 0.5) / 28 - 0.5)
    rng = np.random.default_rng(0)
    plain = set()
    for _ in range(200):
        s = base + torch.from_numpy(rng.uniform(-noise, noise, base.shape))
        p = head.decode(s, tie=SCORE_TIE)[0]
        assert abs(float(p[0]) - first[0]) < 0.02 and abs(float(p[1]) - first[1]) < 0.02
        plain.add(int(head.decode(s)[0, 1] > 0))  # which cell the plain argmax took: the upper or the lower one
    assert plain == {0, 1}
    # a clear winner is still the winner
    base[0, 22, 3] = 2.0 + 10 * SCORE_TIE
    assert float(head.decode(base, tie=SCORE_TIE)[0, 1]) > 0


def test_the_strategy_acts_on_the_whole_pixel_under_a_perturbation(tmp_path):
    """Outputs 1e-4 px apart give the same pick point: the whole pixel (the raw point is in ``info``)."""
    obs = render(Side.BOTTOM, bumps=[(0.1, -0.15, 0.08, 0.05)])
    points = set()
    for k, du in enumerate((-1e-4, 0.0, 1e-4)):
        u, v = 384.3 + du, 144.6 - du
        ckpt = tiny_checkpoint(tmp_path / f"g{k}.pt", "grasp", (u / 640 - 0.5, v / 480 - 0.5))
        r = make_strategy("learned", {"model": str(ckpt), "reach": "ignore", "snap": 0}, bed=BED).select(obs,
                                                                                                       Side.BOTTOM)
        assert r.ok and r.info["raw"] == pytest.approx([384.3, 144.6], abs=0.01)
        points.add((r.point.u, r.point.v))
    assert points == {(384.0, 145.0)}


@pytest.mark.parametrize("p,value,passed", [(0.4999996, 0.5, True), (0.4999994, 0.499999, False),
                                            (0.5, 0.5, True), (0.12345678, 0.123457, False)])
def test_the_learned_checker_decides_on_the_probability_it_records(tmp_path, monkeypatch, p, value, passed):
    checker = make_checker("learned", model=str(tiny_checkpoint(tmp_path / "s.pt", "success", (0.0,))))
    monkeypatch.setattr(checker.model, "predict_covered", lambda depths: np.array([p]))
    r = checker.check(render(Side.BOTTOM), Side.BOTTOM, BED)
    assert (r.value, r.passed) == (value, passed)
    d = r.to_dict()
    assert d["value"] == value and d["passed"] is passed
