"""The compiled resamplers against filterpy's loops for the same uniform draws."""

import numpy as np
import pytest
from filterpy.monte_carlo import stratified_resample, systematic_resample
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.localization.resample import (
    RESAMPLERS,
    resample_indices,
    stratified_indices,
    systematic_indices,
)

weights_strategy = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=1, max_size=300).filter(
    lambda w: sum(w) > 1e-9)


@settings(max_examples=200, deadline=None)
@given(weights_strategy, st.integers(0, 2**32 - 1))
def test_systematic_equals_filterpy_for_the_same_draw(weights, seed):
    w = np.asarray(weights) / np.sum(weights)
    np.random.seed(seed)  # noqa: NPY002 - filterpy draws from the global state
    expected = np.minimum(systematic_resample(w), len(w) - 1)
    np.random.seed(seed)  # noqa: NPY002
    u = np.random.random()  # noqa: NPY002 - the draw filterpy made
    assert np.array_equal(systematic_indices(w, u), expected)


@settings(max_examples=100, deadline=None)
@given(weights_strategy, st.integers(0, 2**32 - 1))
def test_stratified_equals_filterpy_for_the_same_draws(weights, seed):
    w = np.asarray(weights) / np.sum(weights)
    np.random.seed(seed)  # noqa: NPY002
    expected = np.minimum(stratified_resample(w), len(w) - 1)
    np.random.seed(seed)  # noqa: NPY002
    u = np.random.random(len(w))  # noqa: NPY002
    assert np.array_equal(stratified_indices(w, u), expected)


def test_indices_follow_the_weights():
    w = np.array([0.0, 0.5, 0.0, 0.5])
    idx = systematic_indices(w, 0.25)
    assert idx.tolist() == [1, 1, 3, 3]
    big = np.random.default_rng(0).random(10_000)
    big /= big.sum()
    counts = np.bincount(systematic_indices(big, 0.5), minlength=len(big))
    # systematic resampling keeps every count within one of N * w
    assert np.all(np.abs(counts - big * len(big)) < 1.0 + 1e-9)


@pytest.mark.parametrize("name", ["systematic", "stratified"])
def test_compiled_resamplers_give_filterpys_indices_for_the_same_generator(name):
    w = np.random.default_rng(3).random(2000)
    w /= w.sum()
    a = resample_indices(name, w, np.random.default_rng(11))
    b = resample_indices(f"filterpy-{name}", w, np.random.default_rng(11))
    assert np.array_equal(a, b)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_every_resampler_is_seeded_by_the_generator(name):
    w = np.random.default_rng(1).random(500)
    w /= w.sum()
    a = resample_indices(name, w, np.random.default_rng(7))
    b = resample_indices(name, w, np.random.default_rng(7))
    assert np.array_equal(a, b)
    assert a.dtype == np.int64 and a.min() >= 0 and a.max() < len(w)
