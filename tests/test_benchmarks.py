"""The statistics of ``benchmarks/paired_differences.py`` (the comparison's paired tests)."""

from __future__ import annotations

import importlib.util
import itertools
import json
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "paired_differences.py"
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
