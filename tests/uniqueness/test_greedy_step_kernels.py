"""The greedy step's bookkeeping kernels equal the numpy computations they replaced, bit for
bit: the important-entry rule (per pair, in entry order, as a weighted ``bincount``) and the
endpoint index by cell (a stable counting sort, as a stable ``argsort``)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness.fast import FastEngine


def _important_numpy(pairs, cells, rel, pen_l, log_threshold):
    uniq, which = np.unique(pairs, return_inverse=True)
    reach = np.bincount(which, weights=pen_l[cells], minlength=len(uniq))
    return rel[pairs] + reach[which] >= log_threshold


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n_pairs=st.integers(1, 40),
       n_entries=st.integers(0, 200), n_cells=st.integers(1, 30))
def test_important_entries_equal_the_bincount_rule(seed, n_pairs, n_entries, n_cells):
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, n_pairs, n_entries).astype(np.int32)
    cells = rng.integers(0, n_cells, n_entries).astype(np.int64)
    rel = -rng.exponential(5.0, n_pairs)
    pen_l = rng.exponential(2.0, n_cells) * (rng.random(n_cells) < 0.8)
    log_thr = math.log(1e-3)
    reach = np.zeros(n_pairs)
    got = K.important_entries(pairs, cells, rel, pen_l, log_thr, reach)
    np.testing.assert_array_equal(got, _important_numpy(pairs, cells, rel, pen_l, log_thr))
    assert not reach.any()  # the scratch row is zero again


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 300), n_cells=st.integers(1, 50))
def test_index_by_cell_is_the_stable_sort(seed, n, n_cells):
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, 1000, n).astype(np.int32)
    cells = rng.integers(0, n_cells, n).astype(np.int64)
    ptr, sorted_pairs = FastEngine._by_cell(pairs, cells, n_cells)
    srt = np.argsort(cells, kind="stable")
    np.testing.assert_array_equal(sorted_pairs, pairs[srt])
    expected = np.zeros(n_cells + 1, np.int64)
    np.cumsum(np.bincount(cells, minlength=n_cells), out=expected[1:])
    np.testing.assert_array_equal(ptr, expected)
    assert sorted_pairs.dtype == np.int32
