"""lmplace.study.statistics against scipy and against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from lmplace.study.statistics import (
    ALPHA,
    bootstrap_ci,
    converged_share,
    holm,
    paired_test,
    welch_test,
)

# Ten paired runs: fraction within the radius with and without landmarks.
A = np.array([0.9, 0.8, 1.0, 0.7, 0.95, 0.6, 0.85, 0.9, 0.75, 0.8])
D = np.array([0.4, 0.1, 0.3, -0.02, 0.55, 0.05, -0.07, 0.6, 0.15, 0.2])  # distinct |D|
B = A - D


def test_paired_test_equals_scipy_and_the_textbook_formula():
    got = paired_test(A, B)
    d = A - B
    # by hand: t = mean(d) / (sd(d) / sqrt(n)), n - 1 degrees of freedom
    t_hand = d.mean() / (d.std(ddof=1) / math.sqrt(len(d)))
    p_hand = 2 * stats.t.sf(abs(t_hand), len(d) - 1)
    assert got.n == 10
    assert got.mean_difference == pytest.approx(d.mean())
    assert got.t == pytest.approx(t_hand, rel=1e-12)
    assert got.p_t == pytest.approx(p_hand, rel=1e-10)
    ref_t = stats.ttest_rel(A, B)
    assert (got.t, got.p_t) == pytest.approx((ref_t.statistic, ref_t.pvalue), rel=1e-12)
    ref_w = stats.wilcoxon(A - B)
    assert (got.w, got.p_w) == pytest.approx((ref_w.statistic, ref_w.pvalue), rel=1e-12)
    # by hand: the ranks of |d| with d < 0 are 1 (-0.02) and 3 (-0.07): W = min(W+, W-) = 4,
    # and with n = 10 and no ties the exact two-sided p is 2 * #{W <= 4} / 2^10 = 14 / 1024
    assert got.w == 4.0
    assert got.p_w == pytest.approx(14 / 1024)
    assert welch_test(A, B) == pytest.approx(
        tuple(stats.ttest_ind(A, B, equal_var=False)), rel=1e-12)


def test_paired_test_degenerate_cases():
    same = paired_test(A, A)
    assert (same.p_t, same.p_w, same.mean_difference) == (1.0, 1.0, 0.0)
    assert math.isnan(paired_test([1.0], [0.0]).p_w)
    shifted = paired_test(A, A - 0.1)  # constant difference: t undefined, Wilcoxon is not
    assert math.isnan(shifted.t) and shifted.p_w < ALPHA
    with pytest.raises(ValueError, match="equal lengths"):
        paired_test(A, B[:3])


def test_holm_on_a_hand_example():
    # sorted p: 0.01, 0.02, 0.03, 0.04 (m = 4) -> 0.04, 0.06, 0.06, 0.06 (running maximum)
    p = [0.03, 0.01, 0.04, 0.02]
    assert holm(p) == pytest.approx([0.06, 0.04, 0.06, 0.06])
    # nan stays out of the family (m = 3 here): 0.01 * 3, 0.6 * 2 (capped at 1), 0.7 * 1 (but
    # never below the running maximum)
    got = holm([0.6, math.nan, 0.01, 0.7])
    assert math.isnan(got[1])
    assert got[[0, 2, 3]] == pytest.approx([1.0, 0.03, 1.0])
    assert holm([]).shape == (0,)
    # rejects what Bonferroni rejects, and sometimes more
    p = np.array([0.001, 0.012, 0.02, 0.5])
    assert (holm(p) < ALPHA).sum() >= (p * len(p) < ALPHA).sum()


def test_bootstrap_is_seeded_reproducible_and_covers_the_mean():
    x = np.random.default_rng(1).normal(3.0, 1.0, 40)
    a = bootstrap_ci(x, seed=12)
    assert a == bootstrap_ci(x, seed=12)
    assert a != bootstrap_ci(x, seed=13)
    lo, hi = a
    assert lo < x.mean() < hi
    # about ±1.96 standard errors wide
    se = x.std(ddof=1) / math.sqrt(len(x))
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.2)
    med = bootstrap_ci(x, seed=12, statistic=lambda r: np.median(r, axis=1))
    assert med[0] < np.median(x) < med[1]
    assert all(math.isnan(v) for v in bootstrap_ci([1.0], seed=0))


def test_converged_share():
    assert converged_share([0.0, 0.5, 0.49, 1.0]) == 0.5
    assert converged_share([0.2, 0.3], threshold=0.25) == 0.5
