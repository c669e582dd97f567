"""``bedtask reproduce`` end to end at a tiny size: every experiment runs, the report names each, and a
second run reruns nothing (resumable)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("cores_to_ourselves")  # both cores: not beside the ROS tests
pytest.importorskip("ray")
pytest.importorskip("mujoco")
pytest.importorskip("torch")
pytest.importorskip("scipy")

from bedtask.errors import ConfigError  # noqa: E402
from bedtask.learning.dataset import Dataset  # noqa: E402
from bedtask.reproduce.figures import headline_table  # noqa: E402
from bedtask.reproduce.plan import (  # noqa: E402
    EXPERIMENTS,
    UNSEEN_SEED,
    Reproduction,
    Sizes,
    check_unseen_seeds,
    runs_of,
    used_rollouts,
)
from bedtask.reproduce.report import write_report  # noqa: E402
from bedtask.run.parallel import Engine  # noqa: E402

TINY = Sizes(main={"hsr": 1}, transfer=1, rgb=1, frames=8, unseen=2,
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
    assert sizes.unseen == 120 and Sizes.quick().unseen < 20 and sizes.scaled(None, None, 30).unseen == 30
    with pytest.raises(ConfigError, match="--unseen-frames"):
        sizes.scaled(None, None, 1)


def test_the_unseen_seeds_lie_beyond_every_rollout_the_shipped_networks_name():
    """The test set's seeds start above every seed the shipped checkpoints trained, validated or held out on,
    and a seed as high as the first is refused, naming where it is used."""
    models = Path(__file__).resolve().parents[1] / "bedtask" / "models"
    used = used_rollouts(None, models)
    assert set(used) == {str(models / "grasp.pt"), str(models / "success.pt")}
    assert all(len(v) > 700 for v in used.values())
    check_unseen_seeds(UNSEEN_SEED, used)
    check_unseen_seeds(UNSEEN_SEED, {"data/d": ["hsr-00000", f"fetch-{UNSEEN_SEED - 1:05d}"]})
    with pytest.raises(ConfigError, match=f"data/d already uses seed {UNSEEN_SEED} .rollout fetch-0{UNSEEN_SEED}"):
        check_unseen_seeds(UNSEEN_SEED, {"data/d": ["hsr-00000", f"fetch-{UNSEEN_SEED:05d}"]})
    with pytest.raises(ConfigError, match="uses seed 392"):
        check_unseen_seeds(300, used)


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
        # the test set from unseen seeds: collected from UNSEEN_SEED on, evaluated with --frames unseen
        unseen = json.loads((out / "evaluate-unseen" / "evaluation.json").read_text())
        assert unseen["frames"] == "unseen" and unseen["test_frames"] == 2 * TINY.unseen
        assert "--frames unseen" in unseen["command"] and "data-unseen" in unseen["command"]
        seeds = {int(r.rsplit("-", 1)[1]) for r in Dataset.open(out / "data-unseen").rollouts()}
        assert seeds and min(seeds) == UNSEEN_SEED
        assert plan["learning"]["unseen"] == {"data": str(out / "data-unseen"), "frames": TINY.unseen,
                                              "seed": UNSEEN_SEED, "evaluate": "evaluate-unseen"}
        made = ["results.jsonl", "evaluation.json", "manifest.csv", "grasp.pt"]
        before = {p: p.stat().st_mtime_ns for name in made for p in out.rglob(name)}
        assert len([p for p in before if p.name == "evaluation.json"]) == 2
        messages.clear()
        Reproduction(out, TINY, EXPERIMENTS, engine, size_name="test", say=messages.append, quiet=True,
                     trees=short_trees).run()
        assert all("done" in m for m in messages if m.startswith(("main/", "transfer/", "rgb/"))), messages
        assert any(m.startswith("learning: evaluation on unseen seeds done") for m in messages), messages
        assert not any("unseen seeds in" in m or "--frames unseen on" in m for m in messages), messages
        assert {p: p.stat().st_mtime_ns for name in made for p in out.rglob(name)} == before
    doc = tmp_path / "docs" / "reproduction.md"
    text = write_report(out, doc, tmp_path / "docs" / "images" / "reproduction")
    for heading in ("Main result", "Other blankets", "RGB", "The networks", "Timing"):
        assert heading.lower() in text.lower(), heading
    # the RGB network is compared with a depth network trained the same way, and the report says so
    assert "trained with the same training settings as the depth network" in text
    for method in ("analytic", "oracle (paper: human)", "learned"):
        for check in ("net", "image"):
            assert f"| HSR | {method} | {check} | 1 |" in text, (method, check)
    # the headline's pick-point error is the one on unseen seeds, the held-out one right after it
    figs = json.loads((doc.parent / "figures" / "reproduction.json").read_text())["figures"]
    fig = figs["pixel_error_unseen"]
    assert fig["n"] == str(unseen["grasp"]["all"]["grasp_error_px"]["n"]) and fig["paper"] == "30 px"
    assert fig["text"].startswith(f"{unseen['grasp']['all']['grasp_error_px']['mean']:.1f} ±")
    head = [line.split(" | ")[0] for line in headline_table(figs)]
    i = head.index("| grasp network, pixel error on unseen seeds")
    assert head[i + 1] == "| grasp network, pixel error on held-out rollouts of its own collection"
    assert "\n".join(headline_table(figs)) in text
    assert "| grasp network, error on unseen seeds |" in text
