"""Every screening scheme keeps exactly the pairs that pair-by-pair screening keeps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tiny_maps import grid_map, odd_room

from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.synthetic import make_environment
from lmplace.uniqueness import ENGINES, build_problem
from lmplace.uniqueness import _screening as S
from lmplace.uniqueness._screening import SweepScreening


def _same_pairs(a, b):
    assert np.array_equal(a._row_ptr, b._row_ptr)
    assert np.array_equal(a._st[11], b._st[11])  # x~ of every surviving pair
    assert np.array_equal(a._base.rel, b._base.rel)


@pytest.mark.parametrize("screening", ["sweep", "tiles"])
@pytest.mark.parametrize("tau", [1e-12, 1e-3])
def test_screenings_equal_pairs(small_map, small_sensor, tau, screening):
    problem = build_problem(small_map, small_sensor)
    screened = ENGINES["fast"](problem, tau=tau, screening=screening)
    pairs = ENGINES["fast"](problem, tau=tau, screening="pairs")
    _same_pairs(screened, pairs)
    np.testing.assert_array_equal(screened.evaluate(()).log_un, pairs.evaluate(()).log_un)


@pytest.mark.parametrize("kind", ["symmetric", "office", "irregular", "office-tiled-2"])
def test_sweep_equals_pairs_on_synthetic_maps(small_sensor, kind):
    problem = build_problem(OccupancyGridMap(make_environment(kind), 0.5), small_sensor)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"),
                ENGINES["fast"](problem, screening="pairs"))


def test_sweep_equals_pairs_rotated_raster_and_eight_headings(small_sensor):
    # a yawed raster: every offset is ambiguous (the floating-point path); eight headings
    m = grid_map(odd_room(), origin=(1.3, -0.7), yaw=0.4)
    problem = build_problem(m, small_sensor, n_theta=8)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"),
                ENGINES["fast"](problem, screening="pairs"))


def test_sweep_in_several_calls_equals_one(small_sensor, monkeypatch):
    # the survivor masks of a few rows at a time (a large map) give the same pairs
    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    one = ENGINES["fast"](problem, screening="sweep")
    monkeypatch.setattr(SweepScreening, "rows_per_call", lambda self, m: 300)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"), one)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 80), st.floats(1e-15, 0.5))
def test_filter_threshold_keeps_every_exact_survivor(seed, n_beams, tau):
    # float32 sums of float32-rounded penalties stay above the filter threshold whenever the
    # float64 sum in the same order stays above log tau (sums near the threshold on purpose)
    rng = np.random.default_rng(seed)
    log_tau = np.log(tau)
    pen_max = 32.0
    pen = rng.random((500, n_beams)) * rng.random((500, 1)) * pen_max
    pen *= (-log_tau / pen.sum(axis=1))[:, None] * rng.uniform(0.98, 1.0, (500, 1))
    pen = np.minimum(pen, pen_max)
    exact = np.zeros(500)
    approx = np.zeros(500, np.float32)
    for k in range(n_beams):
        exact -= pen[:, k]
        approx -= pen[:, k].astype(np.float32)
    thr = S.filter_threshold(log_tau, pen_max, n_beams)
    assert np.all(approx[exact >= log_tau] >= thr)


def test_state_tiles_partition_the_states_by_heading():
    rng = np.random.default_rng(3)
    cols_p = 37
    cells = rng.choice(30 * cols_p, size=300, replace=False)
    heading = rng.integers(0, 3, size=300)
    tile_state, tile_head = S.state_tiles(heading, cells, 3, cols_p)
    members = tile_state[tile_state >= 0]
    assert sorted(members) == list(range(300))
    for t, j in zip(tile_state, tile_head, strict=True):
        assert np.all(heading[t[t >= 0]] == j)
    # at most one partly filled tile per heading
    assert np.sum((tile_state < 0).any(axis=1)) <= 3


def test_unknown_screening_is_refused(small_map, small_sensor):
    with pytest.raises(ValueError, match="screening"):
        ENGINES["fast"](build_problem(small_map, small_sensor), screening="blocks")
