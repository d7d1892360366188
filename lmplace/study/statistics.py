"""The statistics of study reports: paired and unpaired tests, Holm's correction, bootstrap
intervals and the share of converged runs (docs/studies.md, "Statistics").

A study is a paired design: every layout of an environment is localized along the same
trajectories with the same filter seeds (:mod:`lmplace.study.runner`), so two placers are
compared on matched trials. The runs of one trajectory are *not* independent: they share its
path, odometry and scans, only the filter seed differs, so their paired differences are
correlated (intra-trajectory correlation 0.2-0.4 in ``paper-global``). The unit of every
study test is therefore the trajectory (or, on a log, the part of the log):
:func:`clustered_paired_test` averages the paired differences of each unit's runs and tests the
unit means (Wilcoxon signed-rank test, t-test and an exact or seeded Monte-Carlo sign-flip
permutation test, :func:`signflip_p`); :func:`cluster_bootstrap_ci` resamples units, not runs.
Treating the runs as independent (:func:`paired_test` on all runs) is pseudo-replication: its
false-positive rate exceeds α (``tests/study/test_test_of_the_test.py`` shows both).
:func:`welch_test` is the unpaired test for samples that are not matched. Each report family
(the comparisons of one environment, or of one log source) is corrected with :func:`holm`;
"better" means the Holm-adjusted p of the Wilcoxon test on the unit means is below
:data:`ALPHA` and the mean paired difference is positive. Not rejecting is not equality: a large
p says only that the trials did not show a difference.

References
----------
S. Holm, "A Simple Sequentially Rejective Multiple Test Procedure", Scandinavian Journal of
Statistics 6(2), 1979.
F. Wilcoxon, "Individual Comparisons by Ranking Methods", Biometrics Bulletin 1(6), 1945.
B. Efron and R. Tibshirani, *An Introduction to the Bootstrap*, Chapman & Hall 1993, ch. 13
(percentile intervals).
S. H. Hurlbert, "Pseudoreplication and the Design of Ecological Field Experiments", Ecological
Monographs 54(2), 1984.
R. A. Fisher, *The Design of Experiments*, 1935, sec. 21 (the sign-flip randomization test).
A. C. Davison and D. V. Hinkley, *Bootstrap Methods and their Application*, Cambridge 1997,
sec. 3.8 (resampling clusters).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

__all__ = ["ALPHA", "CONVERGED_FRACTION", "BOOTSTRAP_RESAMPLES", "SIGNFLIP_RESAMPLES",
           "EXACT_SIGNFLIP_UNITS", "PairedTest", "ClusteredTest", "welch_test", "paired_test",
           "clustered_paired_test", "unit_means", "signflip_p", "intraclass_correlation",
           "holm", "bootstrap_ci", "cluster_bootstrap_ci", "converged_share"]

#: Significance level of every test in the reports (family-wise, after Holm's correction).
ALPHA = 0.05
#: A run counts as converged at a step when at least this fraction of the particle weight is
#: within the radius of the true pose.
CONVERGED_FRACTION = 0.5
#: Bootstrap resamples of :func:`bootstrap_ci` (percentile interval).
BOOTSTRAP_RESAMPLES = 2000
#: Random sign vectors of the Monte-Carlo sign-flip test (:func:`signflip_p`).
SIGNFLIP_RESAMPLES = 20000
#: Up to this many units the sign-flip test enumerates all ``2^n`` sign vectors (exact p).
EXACT_SIGNFLIP_UNITS = 16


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


# -- the trajectory as the unit ------------------------------------------------------------------

def unit_means(groups: Sequence[Sequence[float]]) -> np.ndarray:
    """The mean of each unit's values (one entry per unit; a unit with no values is an error)."""
    means = []
    for g in groups:
        g = np.asarray(g, dtype=np.float64).ravel()
        if not len(g):
            raise ValueError("a unit without values")
        means.append(g.mean())
    return np.asarray(means, dtype=np.float64)


def intraclass_correlation(groups: Sequence[Sequence[float]]) -> float:
    """One-way ANOVA estimate ICC(1) of the correlation between two values of one unit.

    ``(MSB - MSW) / (MSB + (k0 - 1) MSW)`` with ``k0`` the ANOVA's average group size for
    unequal groups; ``nan`` with fewer than two units, no unit of two or more values, or no
    variance at all. The design effect of treating the values as independent is about
    ``1 + (k - 1) ICC`` (Kish 1965).
    """
    gs = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    gs = [g for g in gs if len(g)]
    sizes = np.array([len(g) for g in gs])
    n, a = int(sizes.sum()), len(gs)
    if a < 2 or n <= a:
        return math.nan
    grand = np.concatenate(gs).mean()
    ssb = float(sum(len(g) * (g.mean() - grand) ** 2 for g in gs))
    ssw = float(sum(((g - g.mean()) ** 2).sum() for g in gs))
    msb, msw = ssb / (a - 1), ssw / (n - a)
    k0 = (n - (sizes ** 2).sum() / n) / (a - 1)
    denominator = msb + (k0 - 1) * msw
    return float((msb - msw) / denominator) if denominator > 0 else math.nan


def signflip_p(means, *, seed: int = 0, n_resamples: int = SIGNFLIP_RESAMPLES) -> np.ndarray:
    """Two-sided sign-flip permutation p of ``mean(d) = 0`` along the last axis.

    Under the null hypothesis each unit's mean difference is symmetric about 0, so flipping
    its sign leaves the distribution unchanged (Fisher 1935). With at most
    :data:`EXACT_SIGNFLIP_UNITS` units all ``2^n`` sign vectors are enumerated (exact p, the
    observed one included); beyond, ``n_resamples`` random sign vectors from
    ``numpy.random.default_rng(seed)`` give ``(1 + #{|T*| >= |T|}) / (1 + n_resamples)``, a
    valid p. ``T`` is the sum of the unit means. Leading axes are independent problems
    (vectorized, one set of sign vectors for all). Fewer than one unit gives ``nan``.
    """
    d = np.asarray(means, dtype=np.float64)
    n = d.shape[-1]
    if n == 0:
        return np.full(d.shape[:-1], np.nan)
    observed = np.abs(d.sum(axis=-1))
    # ties of |T*| with |T| differ by rounding only: compare with a relative tolerance
    tol = 1e-9 * np.maximum(np.abs(d).sum(axis=-1), 1e-300)
    if n <= EXACT_SIGNFLIP_UNITS:
        codes = np.arange(2 ** n, dtype=np.int64)[:, None]
        signs = 1.0 - 2.0 * ((codes >> np.arange(n)) & 1)
    else:
        rng = np.random.default_rng(seed)
        signs = 1.0 - 2.0 * rng.integers(0, 2, size=(int(n_resamples), n))
    flat = d.reshape(-1, n)
    limit, cut = observed.reshape(-1) - tol.reshape(-1), np.empty(len(flat))
    chunk = max(1, 2 ** 22 // len(signs))  # bound the (chunk, signs) matrix to 32 MB
    for i in range(0, len(flat), chunk):
        flipped = np.abs(flat[i:i + chunk] @ signs.T)
        cut[i:i + chunk] = (flipped >= limit[i:i + chunk, None]).sum(axis=-1)
    cut = cut.reshape(d.shape[:-1])
    if n <= EXACT_SIGNFLIP_UNITS:
        return cut / len(signs)
    return (1.0 + cut) / (1.0 + n_resamples)


@dataclass(frozen=True)
class ClusteredTest:
    """Paired comparison with the unit (a trajectory) as the independent observation.

    Attributes
    ----------
    unit : str
        What a unit is (``"trajectory"``, ``"part of the log"``, ``"filter run"``).
    units : int
        Number of units with a paired difference.
    runs_min, runs_max : int
        Fewest and most paired runs of a unit (equal in a complete study).
    pairs : int
        All paired runs.
    mean_difference : float
        Mean of the unit means of ``a - b`` (every unit weighs the same).
    t, p_t : float
        One-sample t-test of the unit means.
    w, p_w : float
        Wilcoxon signed-rank test of the unit means (zero means dropped, two-sided).
    p_signflip : float
        Sign-flip permutation test of the unit means (:func:`signflip_p`).
    icc : float
        Intra-unit correlation of the paired differences (:func:`intraclass_correlation`;
        ``nan`` with one run per unit).

    All differences zero gives ``p = 1``; fewer than two units give ``nan`` p-values.
    """

    unit: str
    units: int
    runs_min: int
    runs_max: int
    pairs: int
    mean_difference: float
    t: float
    p_t: float
    w: float
    p_w: float
    p_signflip: float
    icc: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def clustered_paired_test(differences: Sequence[Sequence[float]], *, seed: int = 0,
                          unit: str = "trajectory") -> ClusteredTest:
    """Test the paired differences ``a - b`` grouped by unit (one sequence per unit).

    The runs of a unit are averaged first; the unit means are the independent observations of
    the t-test, the Wilcoxon signed-rank test and the sign-flip test (two-sided, ``seed`` for
    the Monte-Carlo sign flips). See the module docstring for why.
    """
    groups = [np.asarray(g, dtype=np.float64).ravel() for g in differences]
    groups = [g for g in groups if len(g)]
    sizes = [len(g) for g in groups]
    k = len(groups)
    common = dict(unit=unit, units=k, runs_min=min(sizes, default=0),
                  runs_max=max(sizes, default=0), pairs=int(sum(sizes)))
    icc = intraclass_correlation(groups)
    if k == 0:
        return ClusteredTest(**common, mean_difference=math.nan, t=math.nan, p_t=math.nan,
                             w=math.nan, p_w=math.nan, p_signflip=math.nan, icc=icc)
    m = unit_means(groups)
    mean = float(m.mean())
    if k < 2:
        return ClusteredTest(**common, mean_difference=mean, t=math.nan, p_t=math.nan,
                             w=math.nan, p_w=math.nan, p_signflip=math.nan, icc=icc)
    if np.all(m == 0):
        return ClusteredTest(**common, mean_difference=0.0, t=0.0, p_t=1.0, w=0.0, p_w=1.0,
                             p_signflip=1.0, icc=icc)
    if np.ptp(m) == 0:
        t, p_t = math.nan, math.nan
    else:
        res = stats.ttest_1samp(m, 0.0)
        t, p_t = float(res.statistic), float(res.pvalue)
    res = stats.wilcoxon(m, zero_method="wilcox", alternative="two-sided")
    return ClusteredTest(**common, mean_difference=mean, t=t, p_t=p_t, w=float(res.statistic),
                         p_w=float(res.pvalue), p_signflip=float(signflip_p(m, seed=seed)),
                         icc=icc)


def cluster_bootstrap_ci(groups: Sequence[Sequence[float]], *, seed: int, level: float = 0.95,
                         n_resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """Percentile cluster-bootstrap interval of the mean of the unit means.

    Whole units are resampled with replacement (Davison and Hinkley 1997, sec. 3.8): the
    runs of a unit stay together, so their correlation is kept. The statistic weighs every
    unit the same, so resampling units and averaging their runs equals the ordinary bootstrap
    of the unit means (:func:`bootstrap_ci`). Fewer than two units give ``(nan, nan)``.
    """
    groups = [g for g in groups if len(np.asarray(g).ravel())]
    return bootstrap_ci(unit_means(groups), seed=seed, level=level, n_resamples=n_resamples)
