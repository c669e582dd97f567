"""``experiments/pixel_gap.py``: the held-out rollouts it remakes, the join of an evaluation to its dataset, and
the breakdown of the gap between two sets of pixel errors."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "experiments" / "pixel_gap.py"
_spec = importlib.util.spec_from_file_location("pixel_gap", _PATH)
pg = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pg)

RECORD = {"split": {"train": ["hsr-00001", "fetch-00002"], "test": ["hsr-00002", "fetch-00010", "hsr-00300"]},
          "validation": ["fetch-00001"]}


def _frame(error, robot="hsr", rollout="r0", **kw):
    f = {"error": float(error), "robot": robot, "rollout": rollout, "seed": 0, "pull": 0, "side": "bottom",
         "visible": True, "label_error": 5.0, "coverage": 0.6, "centre_px": 100.0, "twin": "unseen",
         "sample": f"{rollout}_{error}"}
    f.update(kw)
    return f


def test_held_out_rollouts_are_the_checkpoints_test_split_below_the_seed():
    assert pg.held_out_rollouts(RECORD, None) == [("fetch", 10), ("hsr", 2), ("hsr", 300)]
    assert pg.held_out_rollouts(RECORD, 200) == [("fetch", 10), ("hsr", 2)]
    with pytest.raises(SystemExit):
        pg.held_out_rollouts({"split": {"train": ["hsr-00001"]}}, None)


def test_twin_status_names_how_the_checkpoint_used_each_rollout():
    t = pg.twin_status(RECORD)
    assert t["hsr-00001"] == "train" and t["fetch-00001"] == "validation" and t["hsr-00002"] == "held-out"
    assert "hsr-00999" not in t


def test_decompose_splits_the_gap_into_mix_and_within():
    # held-out: 3 easy frames (10 px) and 1 hard (100 px); unseen: 1 easy (10 px), 3 hard (100 px)
    held = [_frame(10, visible=True)] * 3 + [_frame(100, visible=False)]
    unseen = [_frame(10, visible=True)] + [_frame(100, visible=False)] * 3
    d = pg.decompose(held, unseen, lambda f: f["visible"])
    assert d["gap"] == pytest.approx(45.0)  # 77.5 - 32.5
    assert d["mix"] == pytest.approx(45.0) and d["within"] == pytest.approx(0.0)  # the mix explains it all
    # the same mix, but every unseen frame 20 px worse: all of that is within the strata
    worse = [dict(f, error=f["error"] + 20) for f in held]
    d = pg.decompose(held, worse, lambda f: f["visible"])
    assert d["mix"] == pytest.approx(0.0) and d["within"] == pytest.approx(20.0)
    assert d["strata"][True]["held_out"]["share"] == pytest.approx(0.75)
    assert d["strata"][False]["unseen"]["over_50px"] == 1


def test_decompose_adds_up_with_a_stratum_one_set_lacks():
    rng = np.random.default_rng(0)
    held = [_frame(x, twin=t) for x, t in zip(rng.gamma(1, 20, 40), ["train", "held-out"] * 20, strict=True)]
    unseen = [_frame(x, twin="unseen") for x in rng.gamma(1, 30, 30)]
    for _name, _what, stratum in pg.FACTORS:
        d = pg.decompose(held, unseen, stratum)
        assert d["mix"] + d["within"] == pytest.approx(d["gap"])
    d = pg.decompose(held, unseen, dict((n, s) for n, _, s in pg.FACTORS)["twin"])
    assert set(d["strata"]) == {"trained on", "not trained on"}
    assert d["strata"]["not trained on"]["unseen"]["share"] == 1.0


def test_summary_tail_and_the_interval_over_rollouts():
    # rollouts r0 and r1: the two robots' rollouts of seed 0; r2 seed 1
    frames = [_frame(e, rollout=f"r{i // 3}", seed=i // 6) for i, e in enumerate([5, 6, 7, 8, 9, 10, 200, 210, 220])]
    s = pg.summary(frames)
    assert (s["n"], s["rollouts"], s["over_50px"]) == (9, 3, 3)
    assert s["tail_adds_px"] == pytest.approx(630 / 9) and s["mean_without_tail"] == pytest.approx(7.5)
    lo, hi = s["ci_rollouts"]
    # resampling whole rollouts: a resample of the bad rollout alone has mean 210, of the good ones 6 or 9
    assert lo < s["mean"] < hi and hi == pytest.approx(210.0) and lo == pytest.approx(6.0)
    # resampling whole seeds (both robots' rollouts of a seed together): the good seed alone has mean 7.5
    assert s["seeds"] == 2 and s["ci_seeds"] == [pytest.approx(7.5), pytest.approx(210.0)]
    assert pg.cluster_ci([1.0, 2.0], ["r", "r"]) is None


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_load_frames_joins_the_evaluation_to_its_manifest(tmp_path):
    data, ev = tmp_path / "data", tmp_path / "eval"
    data.mkdir()
    ev.mkdir()
    man = {"sample": "hsr-00002_p01", "robot": "hsr", "seed": "2", "rollout": "hsr-00002", "pull": "1",
           "side": "top", "true_visible": "0", "label_error_px": "31.5", "side_coverage": "0.42"}
    _write_csv(data / "manifest.csv", [man, dict(man, sample="hsr-00002_p02", pull="2")])
    _write_csv(ev / "per_image.csv", [{"sample": "hsr-00002_p01", "error_px": "12.5", "label_u": "323",
                                       "label_v": "244"}])
    (ev / "evaluation.json").write_text(json.dumps({"data": str(data), "command": "bedtask evaluate X"}),
                                        encoding="utf-8")
    (data / "meta.json").write_text(json.dumps({"command": "bedtask collect --seed 5000"}), encoding="utf-8")
    assert pg.provenance(ev) == {"evaluation": str(ev), "evaluate": "bedtask evaluate X", "data": str(data),
                                 "collect": "bedtask collect --seed 5000"}
    (f,) = pg.load_frames(ev, pg.twin_status(RECORD))
    assert f["error"] == 12.5 and f["pull"] == 1 and f["side"] == "top" and not f["visible"]
    assert f["label_error"] == 31.5 and f["coverage"] == 0.42 and f["centre_px"] == pytest.approx(5.0)
    assert f["twin"] == "train"  # the Fetch's rollout of seed 2 is a training rollout
    man2 = dict(man, sample="hsr-00007_p00", seed="7", rollout="hsr-00007")
    _write_csv(data / "manifest.csv", [man, man2])
    _write_csv(ev / "per_image.csv", [{"sample": "hsr-00007_p00", "error_px": "1", "label_u": "0", "label_v": "0"}])
    assert pg.load_frames(ev, pg.twin_status(RECORD))[0]["twin"] == "unseen"


def test_twin_agreement_counts_the_seeds_whose_robots_saw_the_same_coverage():
    rows = [{"seed": "1", "pull": "0", "robot": "hsr", "side_coverage": "0.50"},
            {"seed": "1", "pull": "0", "robot": "fetch", "side_coverage": "0.505"},
            {"seed": "2", "pull": "0", "robot": "hsr", "side_coverage": "0.30"},
            {"seed": "2", "pull": "0", "robot": "fetch", "side_coverage": "0.60"},
            {"seed": "3", "pull": "0", "robot": "hsr", "side_coverage": "0.70"},  # the Fetch has none
            {"seed": "1", "pull": "1", "robot": "hsr", "side_coverage": ""}]
    a = pg.twin_agreement(rows)
    assert a == {"0": {"seeds": 2, "same_coverage": 1, "median_abs_diff": pytest.approx((0.005 + 0.3) / 2)}}


def test_held_out_rollouts_with_untrained_twins_only():
    # hsr-00002's twin fetch-00002 is a training rollout; fetch-00010's and hsr-00300's twins are not
    assert pg.held_out_rollouts(RECORD, None, untrained_twins=True) == [("fetch", 10), ("hsr", 300)]
    assert pg.held_out_rollouts(RECORD, None, start=100) == [("hsr", 300)]


def test_twin_comparison_groups_the_held_out_frames_by_their_twin():
    held = [_frame(5, twin="train", rollout="a"), _frame(7, twin="train", rollout="b"),
            _frame(60, twin="held-out", rollout="c"), _frame(80, twin="validation", rollout="d")]
    t = pg.twin_comparison(held, [_frame(70, rollout="u1"), _frame(90, rollout="u2")])
    assert t["twin trained on"]["mean"] == pytest.approx(6.0)
    assert t["twin not trained on"]["mean"] == pytest.approx(70.0) and t["unseen"]["n"] == 2
    assert set(t["mann_whitney"]) == {"twin trained on vs twin not trained on", "twin trained on vs unseen",
                                      "twin not trained on vs unseen"}


def test_gap_by_seed_and_the_tail_by_seed():
    held = [_frame(e, seed=s) for s, e in [(0, 5), (0, 7), (1, 6), (2, 8)]]
    unseen = [_frame(e, seed=s) for s, e in [(10, 5), (10, 200), (11, 6), (12, 90), (12, 80)]]
    g = pg.gap_by_seed(held, unseen)
    assert g["gap"] == pytest.approx(381 / 5 - 6.5) and g["seeds"] == [3, 3]
    lo, hi = g["ci"]
    assert lo < g["gap"] < hi and hi <= 200 - 5
    assert 0 < g["mann_whitney_seeds_p"] <= 1
    assert pg.tail_seeds(unseen) == {"seeds_with_tail": 2, "seeds": 3, "tail_frames": 3, "worst_5_seeds_frames": 3}


def test_robots_agree_on_a_seed():
    fr = [_frame(e, robot=r, seed=s) for s, r, e in [(0, "hsr", 5), (0, "fetch", 6), (1, "hsr", 300), (1, "fetch", 250),
                                                     (2, "hsr", 60), (2, "fetch", 10), (3, "hsr", 20)]]
    a = pg.robots_agree(fr)
    assert a["seeds"] == 3 and a["spearman"] == pytest.approx(1.0) and (a["both_tail"], a["one_tail"]) == (1, 1)
