"""The statistics of study reports: paired and unpaired tests, Holm's correction, bootstrap
intervals and the share of converged runs (docs/studies.md, "Report").

A study is a paired design: every layout of an environment is localized along the same
trajectories with the same filter seeds (:mod:`lmplace.study.runner`), so two placers are
compared on matched trials with :func:`paired_test` (paired t-test and Wilcoxon signed-rank
test). :func:`welch_test` is the unpaired test for samples that are not matched. Each report
family (the comparisons of one environment, or of one log source) is corrected with
:func:`holm`; "better" means the Holm-adjusted p of the Wilcoxon test is below :data:`ALPHA` and
the mean paired difference is positive. Not rejecting is not equality: a large p says only that
the trials did not show a difference.

References
----------
S. Holm, "A Simple Sequentially Rejective Multiple Test Procedure", Scandinavian Journal of
Statistics 6(2), 1979.
F. Wilcoxon, "Individual Comparisons by Ranking Methods", Biometrics Bulletin 1(6), 1945.
B. Efron and R. Tibshirani, *An Introduction to the Bootstrap*, Chapman & Hall 1993, ch. 13
(percentile intervals).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

__all__ = ["ALPHA", "CONVERGED_FRACTION", "BOOTSTRAP_RESAMPLES", "PairedTest", "welch_test",
           "paired_test", "holm", "bootstrap_ci", "converged_share"]

#: Significance level of every test in the reports (family-wise, after Holm's correction).
ALPHA = 0.05
#: A run counts as converged at a step when at least this fraction of the particle weight is
#: within the radius of the true pose.
CONVERGED_FRACTION = 0.5
#: Bootstrap resamples of :func:`bootstrap_ci` (percentile interval).
BOOTSTRAP_RESAMPLES = 2000


@dataclass(frozen=True)
class PairedTest:
    """Paired comparison of ``a`` against ``b`` (differences ``a - b``).

    Attributes
    ----------
    n : int
        Number of pairs.
    mean_difference : float
        Mean of ``a - b``.
    t, p_t : float
        Paired t statistic and its two-sided p (``scipy.stats.ttest_rel``).
    w, p_w : float
        Wilcoxon signed-rank statistic and two-sided p (``scipy.stats.wilcoxon``, zero
        differences dropped, Wilcox's method).

    All differences zero gives ``p = 1`` (no evidence of a difference); fewer than two pairs,
    or constant non-zero differences for the t-test, give ``nan``.
    """

    n: int
    mean_difference: float
    t: float
    p_t: float
    w: float
    p_w: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def _pair(a, b) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal lengths, got {len(a)} and {len(b)}")
    return a - b


def paired_test(a: Sequence[float], b: Sequence[float]) -> PairedTest:
    """Paired t-test and Wilcoxon signed-rank test of ``a`` against ``b`` (two-sided)."""
    d = _pair(a, b)
    n = len(d)
    mean = float(d.mean()) if n else math.nan
    if n < 2:
        return PairedTest(n, mean, math.nan, math.nan, math.nan, math.nan)
    if np.all(d == 0):
        return PairedTest(n, 0.0, 0.0, 1.0, 0.0, 1.0)
    if np.ptp(d) == 0:
        t, p_t = math.nan, math.nan
    else:
        res = stats.ttest_rel(a, b)
        t, p_t = float(res.statistic), float(res.pvalue)
    res = stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided")
    return PairedTest(n, mean, t, p_t, float(res.statistic), float(res.pvalue))


def welch_test(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Welch's unequal-variance t-test ``(t, p)``, two-sided; ``nan`` when undefined (fewer
    than two values in a sample, or both samples constant)."""
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if len(a) < 2 or len(b) < 2 or (np.ptp(a) == 0 and np.ptp(b) == 0):
        return math.nan, math.nan
    res = stats.ttest_ind(a, b, equal_var=False)
    return float(res.statistic), float(res.pvalue)


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values of one family (``nan`` entries are left out of the
    family and stay ``nan``).

    The ``k``-th smallest of ``m`` p-values is multiplied by ``m - k + 1`` (``k`` from 1), the
    running maximum is taken and the result capped at 1; rejecting where the adjusted p is below
    α controls the family-wise error rate at α.
    """
    p = np.asarray(p_values, dtype=np.float64).ravel()
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = len(ok)
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    scaled = p[order] * (m - np.arange(m))
    out[order] = np.minimum(np.maximum.accumulate(scaled), 1.0)
    return out


def bootstrap_ci(values: Sequence[float], *, seed: int,
                 statistic: Callable[[np.ndarray], np.ndarray] | None = None,
                 level: float = 0.95,
                 n_resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` (default: the mean) of ``values``.

    ``statistic`` maps resamples ``(n_resamples, n)`` to ``(n_resamples,)`` (an ``axis=1``
    reduction). Resampling uses ``numpy.random.default_rng(seed)``, so the interval is
    reproducible. Fewer than two values give ``(nan, nan)``.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if len(x) < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(int(n_resamples), len(x)))
    resampled = x[idx]
    est = resampled.mean(axis=1) if statistic is None else np.asarray(statistic(resampled))
    lo, hi = np.quantile(est, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def converged_share(fractions: Sequence[float], threshold: float = CONVERGED_FRACTION) -> float:
    """Share of runs whose fraction of particles within the radius is at least ``threshold``."""
    f = np.asarray(fractions, dtype=np.float64).ravel()
    return float(np.mean(f >= threshold)) if len(f) else math.nan
