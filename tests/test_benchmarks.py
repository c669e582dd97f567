"""The statistics of ``experiments/paired_differences.py`` (the comparison's paired tests)."""

from __future__ import annotations

import importlib.util
import itertools
import json
import math
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "experiments" / "paired_differences.py"
_spec = importlib.util.spec_from_file_location("paired_differences", _PATH)
pd = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pd)


def _brute_force_p(d):
    """Two-sided exact Wilcoxon p by enumerating every sign assignment (zeros dropped, mean ranks)."""
    d = [x for x in d if x != 0]
    mags = sorted(abs(x) for x in d)
    rank = {m: (2 * mags.index(m) + 1 + mags.count(m)) / 2 for m in mags}
    ranks = [rank[abs(x)] for x in d]
    w = sum(r for r, x in zip(ranks, d, strict=True) if x > 0)
    total = sum(ranks)
    lo = min(w, total - w)
    n_le = sum(sum(r for r, s in zip(ranks, signs, strict=True) if s) <= lo + 1e-9
               for signs in itertools.product([0, 1], repeat=len(ranks)))
    return min(1.0, 2 * n_le / 2 ** len(ranks))


@pytest.mark.parametrize("d", [
    [1, 2, 3, 4, 5],
    [1, -2, 3, 4, 5, 6, 7, 8],
    [2, 2, -2, 3, 0, 5, -1, 1, 4],  # ties and a zero
    [-0.5, 1.5, 2.5, -3.5, 4.5, 5.5, 6.5, -7.5, 8.5, 9.5],
])
def test_wilcoxon_p_matches_enumeration(d):
    assert pd.wilcoxon_p(d) == pytest.approx(_brute_force_p(d))


def test_wilcoxon_p_known_values():
    assert pd.wilcoxon_p([1, 2, 3, 4, 5]) == pytest.approx(0.0625)  # all positive, n = 5: 2/32
    assert pd.wilcoxon_p([]) == 1.0
    assert pd.wilcoxon_p([1, -1]) == pytest.approx(1.0)


def test_paired_matches_seeds_and_cli_reads_results(tmp_path, capsys):
    for strategy, ends in (("oracle", [0.9, 0.8, 0.95]), ("analytic", [0.7, 0.85, 0.75])):
        d = tmp_path / f"hsr-{strategy}"
        d.mkdir()
        rows = [{"seed": s, "coverage_end": e} for s, e in enumerate(ends)]
        (d / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    n, mean, se, wins, p = pd.paired(*[pd.load(tmp_path)[("hsr", s)] for s in ("oracle", "analytic")])
    assert (n, wins) == (3, 2) and mean == pytest.approx((20 - 5 + 20) / 3)
    assert pd.main([str(tmp_path), "--pairs", "oracle:analytic"]) == 0
    assert "| hsr | oracle − analytic | 3 | +11.7" in capsys.readouterr().out
    assert pd.main([str(tmp_path), "--pairs", "oracle-analytic"]) == 2


def test_wilcoxon_p_is_the_normal_approximation_for_many_differences():
    import random

    rng = random.Random(0)
    d = [round(rng.gauss(0.4, 1.0), 1) for _ in range(80)]  # rounded: ties among the magnitudes
    approx = pd.wilcoxon_p(d)
    exact = 0.01763696218786322  # counting every sign assignment's rank sum (mean ranks for the ties)
    assert approx == pytest.approx(exact, abs=0.005)
    assert approx == pytest.approx(0.018285021058815677, rel=1e-9)  # the tie- and continuity-corrected normal
    assert pd.wilcoxon_p([float(x) for x in range(1, 200)]) < 1e-30


_PE_PATH = _PATH.with_name("paired_errors.py")
_pe_spec = importlib.util.spec_from_file_location("paired_errors", _PE_PATH)
pe = importlib.util.module_from_spec(_pe_spec)
_pe_spec.loader.exec_module(pe)


def _per_image(folder: Path, rows) -> Path:
    folder.mkdir()
    lines = ["sample,robot,rollout,pull,error_px"]
    lines += [f"{robot}-{r:05d}_p{pull:02d},{robot},{robot}-{r:05d},{pull},{err}" for robot, r, pull, err in rows]
    (folder / "per_image.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_paired_errors_match_frames_and_break_them_down(tmp_path, capsys):
    a = _per_image(tmp_path / "a", [("hsr", 1, 0, 10.0), ("hsr", 1, 1, 100.0), ("fetch", 2, 0, 5.0),
                                    ("fetch", 2, 4, 7.0), ("hsr", 3, 0, 1.0)])
    b = _per_image(tmp_path / "b", [("hsr", 1, 0, 40.0), ("hsr", 1, 1, 60.0), ("fetch", 2, 0, 5.0),
                                    ("fetch", 2, 4, 8.0)])
    fa, fb = pe.load(a), pe.load(b)
    common = sorted(set(fa) & set(fb))
    r = pe.compare(fa, fb, common)
    assert r["frames"] == 4 and r["diff"] == pytest.approx((-30 + 40 + 0 - 1) / 4)
    assert (r["better"], r["worse"]) == (1, 1)
    # clustered by rollout: rollout 1's deviations sum to (-30 - 2.25) + (40 - 2.25) = 5.5, rollout 2's to -5.5
    assert r["se_rollout"] == pytest.approx(math.sqrt(2 / 1 * (5.5**2 + 5.5**2)) / 4)
    names = [name for name, _ in pe.groups({s: fa[s] for s in common})]
    assert names == ["all", "fetch", "hsr", "pull 0", "pull 1", "pulls 3+"]  # no pull-2 frame: no row
    assert pe.main([str(a), str(b)]) == 0
    out, err = capsys.readouterr()
    assert "| all | 4 | 30.5 | 28.2 | +2.2 ± 14.4 | 2.8 |" in out and "| pull 0 | 2 | 7.5 | 22.5 | -15.0 ±" in out
    assert "left out: 1 frames only in" in err
    c = _per_image(tmp_path / "c", [("hsr", 9, 0, 1.0)])
    assert pe.main([str(a), str(c)]) == 2
    assert "no frame in common" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="no such file"):
        pe.main([str(a), str(tmp_path / "missing")])


_PO_PATH = _PATH.with_name("pooled_errors.py")
_po_spec = importlib.util.spec_from_file_location("pooled_errors", _PO_PATH)
po = importlib.util.module_from_spec(_po_spec)
_po_spec.loader.exec_module(po)


def test_pooled_errors_weigh_every_frame_alike_and_refuse_a_frame_twice(tmp_path, capsys):
    a = _per_image(tmp_path / "a", [("hsr", 1, 0, 10.0), ("hsr", 1, 1, 30.0)])
    b = _per_image(tmp_path / "b", [("fetch", 7, 0, 60.0), ("fetch", 7, 1, 0.0), ("fetch", 7, 3, 20.0),
                                    ("hsr", 8, 0, 2.0)])
    pooled, parts = po.pool([a, b])
    assert len(pooled) == 6 and [len(rows) for _, rows in parts] == [2, 4]
    s = po.summary([r["error"] for r in pooled.values()])
    assert s["mean"] == pytest.approx(122 / 6)  # frame by frame, not the mean of the two means (20 and 20.5)
    assert s["within_20px"] == pytest.approx(4 / 6) and s["over_50px"] == pytest.approx(1 / 6)
    assert s["median"] == pytest.approx(15.0)
    # by rollout: three rollouts (hsr 1, fetch 7, hsr 8) whose summed deviations from the mean are
    # 40 - 2m, 80 - 3m and 2 - m; cluster-robust, with the 3/2 correction
    m = 122 / 6
    dev = [40 - 2 * m, 80 - 3 * m, 2 - m]
    c = po.summary([r["error"] for r in pooled.values()], [r["rollout"] for r in pooled.values()])
    assert c["se_rollout"] == pytest.approx((1.5 * sum(d * d for d in dev)) ** 0.5 / 6)
    assert math.isnan(po.summary([1.0, 3.0], ["x", "x"])["se_rollout"])  # one rollout: no standard error
    assert po.main([str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert f"| pooled, all | 6 | {122 / 6:.1f} ±" in out and "| pooled, fetch | 3 | 26.7 ±" in out
    assert f"| {a} | 2 | 20.0 ±" in out and "| pooled, pulls 3+ | 1 |" in out
    with pytest.raises(SystemExit, match="counted twice|count them twice"):
        po.main([str(a), str(b), str(a)])


_CV_PATH = _PATH.with_name("paired_cv.py")
_cv_spec = importlib.util.spec_from_file_location("paired_cv", _CV_PATH)
pcv = importlib.util.module_from_spec(_cv_spec)
_cv_spec.loader.exec_module(pcv)


def _train_json(folder: Path, settings: list[tuple[float, float, list[float]]], train=("hsr-00000", "hsr-00001"),
                seed: int = 0) -> Path:
    folder.mkdir(parents=True)
    cv = [{"kind": "success", "lr": lr, "reg": reg, "folds": len(f), "mean": sum(f) / len(f), "std": 0.01,
           "per_fold": f} for lr, reg, f in settings]
    rec = {"config": {"folds": len(settings[0][2]), "seed": seed}, "split": {"train": list(train), "test": []},
           "success": {"cv": cv, "held_out": {"accuracy": 0.5}}}
    (folder / "train.json").write_text(json.dumps(rec))
    return folder


def test_paired_cv_pairs_the_winners_fold_by_fold_and_refuses_other_folds(tmp_path, capsys):
    a = _train_json(tmp_path / "a", [(1e-3, 1e-4, [0.90, 0.95, 0.92]), (3e-4, 1e-4, [0.80, 0.80, 0.80])])
    b = _train_json(tmp_path / "b", [(1e-3, 1e-5, [0.89, 0.93, 0.92])])
    r = pcv.compare(pcv.load(a, "success"), pcv.load(b, "success"), "success")
    assert r["a"]["lr"] == 1e-3 and r["b"]["reg"] == 1e-5  # the better mean wins, as in `bedtask train`
    # per fold +0.01, +0.02 and 0
    assert r["diff"] == pytest.approx(0.01) and r["se"] == pytest.approx(0.01 / math.sqrt(3))
    assert r["a_better"] == 2 and r["folds"] == 3
    # for the grasp network a lower CV error wins and a negative difference is A's gain
    from bedtask.learning.train import best_setting

    assert best_setting([{"mean": 30.0}, {"mean": 25.0}], "grasp")["mean"] == 25.0
    assert pcv.main([str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "A - B over the 3 folds: +0.0100 ± 0.0058 (+1.7 s.e.; higher is better); A better on 2 of 3" in out
    assert "held" not in out and "0.5" not in out  # the held-out accuracy is neither read nor shown
    other = _train_json(tmp_path / "c", [(1e-3, 1e-5, [0.9, 0.9, 0.9])], train=("hsr-00000", "hsr-00002"))
    with pytest.raises(SystemExit, match="folds differ"):
        pcv.compare(pcv.load(a, "success"), pcv.load(other, "success"), "success")
    with pytest.raises(SystemExit, match="no grasp network"):
        pcv.load(a, "grasp")
    with pytest.raises(SystemExit, match="no such file"):
        pcv.load(tmp_path / "missing", "success")
