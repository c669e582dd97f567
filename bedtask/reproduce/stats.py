"""The statistics of the reproduction report: bootstrap intervals, the paper's Mann-Whitney test, the
project's paired test on the same seeds, and the verdict against a paper's figure.

* :func:`estimate`: mean, standard deviation and a 95 % **percentile** bootstrap interval of the mean
  (:func:`scipy.stats.bootstrap`, 10 000 resamples, seeded), the interval ``docs/reference/comparison.md`` draws.
  ``None`` values (an unmeasured coverage) are left out and counted.
* :func:`mann_whitney`: the two-sided Mann-Whitney U test the paper used (:func:`scipy.stats.mannwhitneyu`).
* :func:`paired_test`: the paired comparison ``experiments/paired_differences.py`` makes of two runs on the
  same seeds: the mean ± standard error of the per-seed difference, the seeds on which the first is higher,
  and the two-sided Wilcoxon signed-rank p (:func:`wilcoxon_p`, the same method as that script's).
* :func:`verdict`: "within the paper's error" when ``|ours - paper| <= paper's std``, else
  "differs by X (k × the paper's std)"; and whether the paper's mean lies in our interval.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

#: the bootstrap's resamples and its interval method
N_RESAMPLES = 10_000
CI_METHOD = "percentile"
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Estimate:
    """A sample's mean with its spread and bootstrap interval (``None`` where the sample is too small)."""

    n: int
    missing: int = 0
    mean: float | None = None
    std: float | None = None
    low: float | None = None
    high: float | None = None
    median: float | None = None

    @property
    def has_ci(self) -> bool:
        return self.low is not None and self.high is not None


def clean(values: Iterable) -> tuple[np.ndarray, int]:
    """The finite numbers of ``values`` as an array, and how many were ``None`` or not finite."""
    vals, missing = [], 0
    for v in values:
        if v is None or isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) \
                or not math.isfinite(float(v)):
            missing += 1
        else:
            vals.append(float(v))
    return np.asarray(vals, float), missing


def bootstrap_ci(x: np.ndarray, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
                 seed: int = 0) -> tuple[float, float] | None:
    """The percentile bootstrap interval of the mean of ``x`` (``None`` for fewer than 2 values; the value
    itself, twice, when all are equal)."""
    from scipy import stats

    x = np.asarray(x, float)
    if x.size < 2:
        return None
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    res = stats.bootstrap((x,), np.mean, n_resamples=n_resamples, confidence_level=confidence,
                          method=CI_METHOD, vectorized=True, rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def estimate(values: Iterable, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
             seed: int = 0) -> Estimate:
    """Mean, sample standard deviation, median and bootstrap interval of the numbers in ``values``."""
    x, missing = clean(values)
    if x.size == 0:
        return Estimate(0, missing)
    ci = bootstrap_ci(x, confidence, n_resamples, seed)
    return Estimate(int(x.size), missing, float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else None,
                    ci[0] if ci else None, ci[1] if ci else None, float(np.median(x)))


def counts_estimate(k: int, n: int, seed: int = 0) -> Estimate:
    """The estimate of a rate from ``k`` events in ``n`` trials: the bootstrap over the ``n`` 0/1 outcomes."""
    k, n = int(k), int(n)
    return estimate([1.0] * k + [0.0] * (n - k), seed=seed)


@dataclass(frozen=True)
class TestResult:
    """A two-sample test: its p-value (``None`` when a sample is empty), statistic and sample sizes."""

    p: float | None
    statistic: float | None
    n_a: int
    n_b: int
    note: str = ""


def mann_whitney(a: Iterable, b: Iterable) -> TestResult:
    """The two-sided Mann-Whitney U test of ``a`` against ``b`` (``None`` values left out); scipy's default
    method (exact for small samples without ties, else the normal approximation)."""
    from scipy import stats

    xa, _ = clean(a)
    xb, _ = clean(b)
    if xa.size == 0 or xb.size == 0:
        return TestResult(None, None, int(xa.size), int(xb.size), "a sample is empty")
    if np.all(np.concatenate([xa, xb]) == xa[0]):
        return TestResult(1.0, float(xa.size * xb.size / 2), int(xa.size), int(xb.size), "all values equal")
    res = stats.mannwhitneyu(xa, xb, alternative="two-sided")
    p = float(res.pvalue)
    return TestResult(None if math.isnan(p) else min(1.0, p), float(res.statistic), int(xa.size), int(xb.size))


@dataclass(frozen=True)
class Paired:
    """The paired comparison of two runs on their common seeds (differences scaled, e.g. to pp)."""

    n: int
    mean: float | None
    se: float | None
    wins: int
    p: float | None


#: up to this many non-zero differences :func:`wilcoxon_p` is exact; above, the normal approximation
EXACT_MAX = 50
#: with tied magnitudes, up to this many differences every sign assignment is enumerated
ENUMERATE_MAX = 16


def wilcoxon_p(d: Iterable[float]) -> float:
    """Two-sided p of the Wilcoxon signed-rank test of the differences ``d`` (zeros dropped; also the one
    ``experiments/paired_differences.py`` and the scripts beside it use): exact for at most :data:`EXACT_MAX`
    differences without tied magnitudes, by enumerating every sign assignment for at most :data:`ENUMERATE_MAX` with
    ties, else the normal approximation with the tie and continuity corrections."""
    from scipy import stats

    d = np.asarray([x for x in d if x != 0], float)
    n = len(d)
    if n == 0:
        return 1.0
    ties = len(np.unique(np.abs(d))) < n
    if n <= EXACT_MAX and not ties:
        method = "exact"
    elif ties and n <= min(ENUMERATE_MAX, EXACT_MAX):
        method = stats.PermutationMethod(n_resamples=2 ** n)
    else:
        method = "asymptotic"
    res = stats.wilcoxon(d, zero_method="wilcox", correction=True, method=method)
    return float(min(1.0, res.pvalue))


def paired_test(a: Mapping[int, float | None], b: Mapping[int, float | None], scale: float = 100.0) -> Paired:
    """``a - b`` on the seeds both measured (``{seed: value}``; ``None`` values left out), times ``scale``
    (100: percentage points), rounded to 9 places so that equal differences tie exactly."""
    seeds = sorted(s for s in set(a) & set(b) if a[s] is not None and b[s] is not None)
    d = [round(scale * (float(a[s]) - float(b[s])), 9) for s in seeds]
    n = len(d)
    if n == 0:
        return Paired(0, None, None, 0, None)
    se = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else None
    return Paired(n, float(np.mean(d)), se, sum(x > 0 for x in d), wilcoxon_p(d))


@dataclass(frozen=True)
class Verdict:
    """Our figure against the paper's: ``within`` (``None`` when the paper gives no spread or we have no
    figure), the difference ``ours - paper`` in the figure's units, ``k`` = |difference| / paper's std, and
    whether the paper's mean lies in our interval (``None`` without an interval)."""

    text: str
    within: bool | None
    difference: float | None
    k: float | None
    paper_in_ci: bool | None

    @property
    def differs(self) -> bool:
        """Beyond the paper's std; or, where the paper gives no std, the paper's value outside our interval."""
        if self.within is not None:
            return not self.within
        return self.paper_in_ci is False


def _num(x: float, digits: int) -> str:
    """``x`` with its sign (a minus sign, not a hyphen); no sign where it rounds to zero."""
    if round(x, digits) == 0:
        return f"{0:.{digits}f}"
    return f"{x:+.{digits}f}".replace("-", "−")


def verdict(ours: Estimate | float | None, paper_mean: float, paper_std: float | None = None, *,
            scale: float = 1.0, unit: str = "", digits: int = 1) -> Verdict:
    """Judge ``ours`` (an :class:`Estimate`, a bare number, or ``None``) against the paper's mean and std.

    ``scale`` and ``unit`` only format the text (``scale=100, unit=" pp"`` for coverage fractions)."""
    est = ours if isinstance(ours, Estimate) else None
    mean = est.mean if est is not None else ours
    if mean is None:
        return Verdict("not measured", None, None, None, None)
    diff = float(mean) - paper_mean
    d = f"{_num(scale * diff, digits)}{unit}"
    in_ci = None
    if est is not None and est.has_ci:
        in_ci = bool(est.low <= paper_mean <= est.high)
    ci_text = ("" if in_ci is None else
               f"; the paper's value is {'inside' if in_ci else 'outside'} our 95 % CI")
    if est is not None and not est.has_ci:
        ci_text = f"; no CI (n = {est.n})"
    if paper_std is None:
        return Verdict(f"the paper gives no spread: ours − paper = {d}{ci_text}", None, diff, None, in_ci)
    if abs(diff) <= paper_std:
        return Verdict(f"within the paper's error ({d}; its std {scale * paper_std:.{digits}f}{unit}){ci_text}",
                       True, diff, abs(diff) / paper_std if paper_std > 0 else 0.0, in_ci)
    k = abs(diff) / paper_std if paper_std > 0 else math.inf
    ktext = f"{k:.1f} × the paper's std" if math.isfinite(k) else "the paper's std is 0"
    return Verdict(f"differs by {d} ({ktext}){ci_text}", False, diff, k, in_ci)


def significant(p: float | None, alpha: float = 0.05) -> bool | None:
    return None if p is None else p < alpha
