"""A test of the test: simulated studies with a known intra-trajectory correlation.

Each simulated study has ``N_TRAJ`` trajectories x ``RUNS`` runs; the paired difference of run
``j`` on trajectory ``i`` is ``u_i + e_ij`` with ``u_i ~ N(0, ICC)`` (what the trajectory's
path and scans do to the two layouts) and ``e_ij ~ N(0, 1 - ICC)`` (the filter seed), so two
runs of one trajectory correlate with ``ICC``. With no true effect, a level-0.05 test must reject
in about 5 % of the studies: the trajectory-level tests the reports use do, the old run-level
test (every run a unit: pseudo-replication) does not — which shows that this test can fail. With
a true effect the trajectory-level test has power. Everything is seeded.

The rates are computed vectorized over all simulated studies (scipy's Wilcoxon along an axis,
:func:`signflip_p` on a batch); :func:`_check_against_the_report` shows on a sample of the
studies that these are the p-values of :func:`clustered_paired_test` (what the reports call)
and of :func:`paired_test` (the old run-level test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from lmplace.study.statistics import (
    ALPHA,
    bootstrap_ci,
    cluster_bootstrap_ci,
    clustered_paired_test,
    intraclass_correlation,
    paired_test,
    signflip_p,
)

N_TRAJ, RUNS, ICC = 12, 5, 0.4
REPLICATES = 2000
#: 4 binomial standard deviations of a rejection rate of 0.05 over REPLICATES studies.
TOLERANCE = 4 * math.sqrt(ALPHA * (1 - ALPHA) / REPLICATES)


def _studies(replicates: int, effect: float = 0.0, seed: int = 0, n_traj: int = N_TRAJ,
             runs: int = RUNS, icc: float = ICC) -> np.ndarray:
    """Paired differences ``(replicates, n_traj, runs)``."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0.0, math.sqrt(icc), (replicates, n_traj, 1))
    e = rng.normal(0.0, math.sqrt(1 - icc), (replicates, n_traj, runs))
    return effect + u + e


def _trajectory_p(d: np.ndarray, seed: int = 0) -> dict[str, np.ndarray]:
    """p-values of the trajectory-level tests of every study ``d[k]`` (vectorized)."""
    means = d.mean(axis=-1)
    return {"wilcoxon": stats.wilcoxon(means, axis=-1).pvalue,
            "signflip": signflip_p(means, seed=seed),
            "t": stats.ttest_1samp(means, 0.0, axis=-1).pvalue}


def _run_level_p(d: np.ndarray) -> np.ndarray:
    return stats.wilcoxon(d.reshape(len(d), -1), axis=-1).pvalue


def _check_against_the_report(d: np.ndarray, p: dict, run_level: np.ndarray,
                              sample: int = 25) -> None:
    for k in range(sample):
        t = clustered_paired_test(list(d[k]), seed=0)
        assert (t.units, t.runs_min, t.runs_max) == (d.shape[1], d.shape[2], d.shape[2])
        assert t.p_w == pytest.approx(p["wilcoxon"][k], rel=1e-9)
        assert t.p_t == pytest.approx(p["t"][k], rel=1e-9)
        if d.shape[1] <= 16:  # exact: no Monte-Carlo stream to share
            assert t.p_signflip == pytest.approx(p["signflip"][k], rel=1e-9)
        old = paired_test(d[k].ravel(), np.zeros(d[k].size))
        assert old.n == d[k].size and old.p_w == pytest.approx(run_level[k], rel=1e-9)


def test_the_simulation_has_the_intended_correlation():
    d = _studies(400, n_traj=50)
    icc = np.mean([intraclass_correlation(list(s)) for s in d])
    assert icc == pytest.approx(ICC, abs=0.03)


def test_trajectory_level_tests_hold_the_nominal_false_positive_rate():
    """The report's test (clustered_paired_test, called as the report calls it) rejects a true
    null in 5 % of the studies, within the binomial tolerance; so does the sign-flip test."""
    d = _studies(REPLICATES, seed=1)
    p = _trajectory_p(d)
    _check_against_the_report(d, p, _run_level_p(d))
    rates = {k: float(np.mean(v < ALPHA)) for k, v in p.items()}
    for rate in rates.values():
        assert abs(rate - ALPHA) <= TOLERANCE, rates


def test_run_level_test_is_pseudo_replication():
    """The same studies tested with every run as a unit (the reports before #22): the
    design effect 1 + (RUNS - 1) ICC = 2.6 makes it reject a true null far more often."""
    d = _studies(REPLICATES, seed=1)
    run_level = np.mean(_run_level_p(d) < ALPHA)
    assert run_level > ALPHA + 3 * TOLERANCE
    assert run_level > 0.15  # about P(|Z| > 1.96 / sqrt(2.6)) = 0.22
    # without correlation both tests are fine: the failure is the correlation's
    independent = _studies(REPLICATES, seed=2, icc=0.0)
    assert abs(np.mean(_run_level_p(independent) < ALPHA) - ALPHA) <= TOLERANCE


def test_trajectory_level_test_has_power_against_a_real_effect():
    d = _studies(REPLICATES, effect=0.8, seed=3)
    p = _trajectory_p(d)
    _check_against_the_report(d, p, _run_level_p(d), sample=5)
    for v in p.values():
        assert np.mean(v < ALPHA) > 0.7
    # and the sign of the verdict is right
    assert np.all(d.mean(axis=(1, 2))[p["wilcoxon"] < ALPHA] > 0)


def test_binary_outcomes_keep_the_level():
    """Runs that converge or not (the fraction within the radius is nearly 0 or 1): layout A
    and B converge on trajectory ``i`` with probabilities ``logit^-1(a_i +- v_i)``; under the
    null the interaction ``v_i`` is symmetric. Many trajectory means tie or are 0."""
    rng = np.random.default_rng(4)
    r = 1500
    a = rng.normal(0.0, 1.5, (r, 20, 1))
    v = rng.normal(0.0, 1.0, (r, 20, 1))
    pa, pb = 1 / (1 + np.exp(-(a + v))), 1 / (1 + np.exp(-(a - v)))
    d = (rng.random((r, 20, RUNS)) < pa).astype(float) - (rng.random((r, 20, RUNS)) < pb)
    p = _trajectory_p(d, seed=4)
    run_level = _run_level_p(d)
    _check_against_the_report(d, p, run_level, sample=10)
    tol = 4 * math.sqrt(ALPHA * (1 - ALPHA) / r)
    assert np.mean(p["signflip"] < ALPHA) <= ALPHA + tol
    assert np.mean(p["wilcoxon"] < ALPHA) <= ALPHA + tol
    assert np.mean(run_level < ALPHA) > ALPHA + tol


def test_cluster_bootstrap_covers_and_the_run_bootstrap_does_not():
    d = _studies(300, seed=5, n_traj=30)
    cluster = [cluster_bootstrap_ci(list(s), seed=k, n_resamples=500) for k, s in enumerate(d)]
    runs = [bootstrap_ci(s.ravel(), seed=k, n_resamples=500) for k, s in enumerate(d)]
    cover = np.mean([lo <= 0 <= hi for lo, hi in cluster])
    cover_runs = np.mean([lo <= 0 <= hi for lo, hi in runs])
    assert cover >= 0.92  # nominal 0.95 (percentile intervals run a little short at n = 30)
    assert cover_runs < 0.85  # about P(|Z| < 1.96 / sqrt(2.6)) = 0.78
    width = np.mean([hi - lo for lo, hi in cluster]) / np.mean([hi - lo for lo, hi in runs])
    assert width == pytest.approx(math.sqrt(1 + (RUNS - 1) * ICC), rel=0.1)


def test_signflip_exact_and_monte_carlo_against_enumeration():
    rng = np.random.default_rng(6)
    m = rng.normal(0.3, 1.0, 10)
    # by hand: all 1024 sign vectors
    signs = np.array([[1 - 2 * ((c >> i) & 1) for i in range(10)] for c in range(1024)])
    want = np.mean(np.abs(signs @ m) >= abs(m.sum()) - 1e-12)
    assert signflip_p(m) == pytest.approx(want)
    assert signflip_p(m[None, :])[0] == pytest.approx(want)
    # beyond EXACT_SIGNFLIP_UNITS: Monte Carlo, seeded, close to the exact value
    big = rng.normal(0.0, 1.0, 18)
    signs = 1.0 - 2.0 * ((np.arange(2 ** 18)[:, None] >> np.arange(18)) & 1)
    exact = np.mean(np.abs(signs @ big) >= abs(big.sum()) - 1e-12)
    mc = float(signflip_p(big, seed=3))
    assert mc == float(signflip_p(big, seed=3))
    assert mc == pytest.approx(exact, abs=4 * math.sqrt(exact * (1 - exact) / 20000) + 1e-4)
    # the smallest p of 5 units (the paper's 5 parts of a log): 2 / 32
    assert signflip_p(np.ones(5)) == pytest.approx(1 / 16)
    assert stats.wilcoxon(np.arange(1.0, 6.0)).pvalue == pytest.approx(1 / 16)


def test_clustered_test_degenerate_cases():
    zero = clustered_paired_test([[0.0, 0.0], [0.0]])
    assert (zero.p_w, zero.p_signflip, zero.units, zero.runs_min, zero.pairs) == (
        1.0, 1.0, 2, 1, 3)
    one = clustered_paired_test([[0.1, 0.2]])
    assert one.units == 1 and math.isnan(one.p_w) and one.mean_difference == pytest.approx(0.15)
    empty = clustered_paired_test([])
    assert empty.units == 0 and math.isnan(empty.mean_difference)
    assert math.isnan(clustered_paired_test([[1.0], [2.0], [0.5]]).icc)  # one run per unit
    # unequal runs: every unit weighs the same
    t = clustered_paired_test([[1.0, 1.0, 1.0], [-1.0], [0.5, 0.5]])
    assert t.mean_difference == pytest.approx(0.5 / 3)
