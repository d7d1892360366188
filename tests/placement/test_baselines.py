"""Baseline samplers and the equal-count search."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.placement.baselines import (
    contour_sampling,
    random_sampling,
    search_count,
    space_sampling,
)


def _ring(n=40, radius=5.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a)])


def test_contour_walks_to_nearest_and_excludes_radius():
    pts = np.column_stack([np.arange(10.0), np.zeros(10)])
    assert contour_sampling(pts, 1.5, first=0) == [0, 2, 4, 6, 8]
    assert contour_sampling(pts, 0.5, first=3) == [3, 2, 1, 0, 4, 5, 6, 7, 8, 9]


def test_random_sampling_respects_radius():
    pts = _ring()
    order = np.random.default_rng(1).permutation(len(pts))
    picks = random_sampling(pts, 1.6, order)
    d = np.linalg.norm(pts[picks][:, None] - pts[picks][None], axis=-1)
    assert np.all(d[~np.eye(len(picks), dtype=bool)] > 1.6)


def test_space_sampling_one_per_nonempty_region_nearest_centre():
    pts = np.array([[0.1, 0.1], [0.9, 0.9], [0.6, 0.4], [2.5, 0.5], [2.1, 0.2]])
    picks = space_sampling(pts, 1.0, (0.0, 0.0, 3.0, 1.0))
    assert picks == [2, 3]


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 60), st.integers(1, 60), st.integers(0, 2**16))
def test_search_hits_exact_count_when_feasible(n, count, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 20, size=(n, 2))
    count = min(count, n)
    order = rng.permutation(n)
    picks, radius, exact = search_count(lambda r: random_sampling(pts, r, order), count,
                                        1e-6, 60.0)
    assert len(picks) == count
    if exact:
        assert len(random_sampling(pts, radius, order)) == count


def test_search_says_when_not_exact():
    # Four points in two tight pairs: radius exclusion can give 1, 2 or 4 picks, never 3.
    pts = np.array([[0, 0], [0.01, 0], [10, 0], [10.01, 0]], dtype=float)
    order = np.arange(4)
    picks, _, exact = search_count(lambda r: random_sampling(pts, r, order), 3, 1e-6, 50.0)
    assert len(picks) == 3 and not exact


@pytest.mark.parametrize("count", [1, 5, 13, 40])
def test_contour_search_on_ring(count):
    pts = _ring()
    picks, _, exact = search_count(lambda r: contour_sampling(pts, r, 0), count, 1e-6, 30.0)
    assert len(picks) == count and exact
