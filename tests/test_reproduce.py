"""``bedtask reproduce`` end to end at a tiny size: every experiment runs, the report names each, and a
second run reruns nothing (resumable)."""

from __future__ import annotations

import json
import tempfile

import pytest

pytestmark = pytest.mark.usefixtures("cores_to_ourselves")  # both cores: not beside the ROS tests
pytest.importorskip("ray")
pytest.importorskip("mujoco")
pytest.importorskip("torch")
pytest.importorskip("scipy")

from bedtask.reproduce.plan import EXPERIMENTS, Reproduction, Sizes, runs_of  # noqa: E402
from bedtask.reproduce.report import write_report  # noqa: E402
from bedtask.run.parallel import Engine  # noqa: E402

TINY = Sizes(main={"hsr": 1}, transfer=1, rgb=1, frames=12,
             train=["--folds", "2", "--lrs", "1e-3", "--regs", "1e-4", "--cv-steps", "1", "--steps", "5",
                    "--threads", "1"],
             evaluate=["--frozen-steps", "2", "--frozen-batch", "2", "--size-steps", "2", "--threads", "1"])


def test_the_plan_has_every_experiment_at_the_papers_sizes():
    sizes = Sizes()
    main = runs_of("main", sizes, None)
    assert len(main) == 2 * 3 * 2  # robots x methods x checks
    assert {r.rollouts for r in main if r.robot == "hsr"} == {24} and {r.rollouts for r in main
                                                                       if r.robot == "fetch"} == {20}
    assert [r.blanket for r in runs_of("transfer", sizes, None)] == ["yb", "teal"]
    assert [r.model for r in runs_of("rgb", sizes, "m.pt")] == ["m.pt"] * 3
    scaled = sizes.scaled(40, None)
    assert {r.rollouts for e in ("main", "transfer", "rgb") for r in runs_of(e, scaled, "m")} == {40}


@pytest.mark.slow
def test_every_experiment_runs_small_and_a_rerun_reruns_nothing(tmp_path, short_trees):
    out = tmp_path / "repro"
    messages: list[str] = []
    with Engine(workers=2, temp_dir=tempfile.mkdtemp(prefix="ray", dir="/tmp")) as engine:
        Reproduction(out, TINY, EXPERIMENTS, engine, size_name="test", say=messages.append, quiet=True,
                     trees=short_trees).run()
        plan = json.loads((out / "plan.json").read_text())
        assert set(plan["runs"]) == {r.key for e in EXPERIMENTS for r in runs_of(e, TINY, "m")}
        for key, run in plan["runs"].items():
            rows = (out / run["dir"] / "results.jsonl").read_text().splitlines()
            assert len(rows) == 1, key
        assert (out / "evaluate" / "evaluation.json").is_file() and (out / "rgb-train" / "grasp.pt").is_file()
        rgb = json.loads((out / "runs/rgb/hsr/teal/results.jsonl").read_text())
        assert rgb["attempts"][0]["strategy_info"].get("input") == "rgb"
        before = {p: p.stat().st_mtime_ns for p in out.rglob("results.jsonl")}
        messages.clear()
        Reproduction(out, TINY, EXPERIMENTS, engine, size_name="test", say=messages.append, quiet=True,
                     trees=short_trees).run()
        assert all("done" in m for m in messages if m.startswith(("main/", "transfer/", "rgb/"))), messages
        assert {p: p.stat().st_mtime_ns for p in out.rglob("results.jsonl")} == before
    doc = tmp_path / "docs" / "reproduction.md"
    text = write_report(out, doc, tmp_path / "docs" / "images" / "reproduction")
    for heading in ("Main result", "Other blankets", "RGB", "The networks", "Timing"):
        assert heading.lower() in text.lower(), heading
    # the RGB network is compared with a depth network trained the same way, and the report says so
    assert "trained with the same training settings as the depth network" in text
    for method in ("analytic", "oracle (paper: human)", "learned"):
        for check in ("net", "image"):
            assert f"| HSR | {method} | {check} | 1 |" in text, (method, check)
