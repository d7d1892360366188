"""The fast engine's build steps (docs/design.md, section 4, "Building the engine"), each
against a direct computation on a tiny map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tiny_maps import grid_map, odd_room

from lmplace.sensing._kernels import beam_penalty
from lmplace.uniqueness import FastEngine, build_problem
from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness.fast import (
    base_state,
    beam_offsets,
    build_raster,
    inverted_index,
    landmark_disc,
    padded_cells,
)


@pytest.fixture(scope="module")
def built():
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=13, max_range_m=4.0)
    problem = build_problem(grid_map(odd_room(), yaw=0.3), sensor)
    field = sensor.gaussian_field()
    grid = problem.map.distance_grid(working=True)
    ras = build_raster(problem, grid, field, max(field.sigma_range_m, field.sigma_landmark_m))
    return problem, field, grid, ras


def test_raster_pads_beyond_every_beam_and_tabulates_the_penalty(built):
    problem, field, grid, ras = built
    geo, r = ras.geo, grid.raster
    longest = float(ras.ranges[ras.ok].max())
    assert geo.border * geo.resolution_m >= max(longest, field.max_dist_m)
    assert geo.cols_padded == r.cols + 2 * geo.border
    real = ras.real.reshape(-1, geo.cols_padded)
    assert real.sum() == r.rows * r.cols and not real[:geo.border].any()
    inner = padded_cells(geo, np.arange(r.rows * r.cols))
    np.testing.assert_array_equal(ras.pen_r[inner],
                                  beam_penalty(grid.obstacle_m.ravel(), field.sigma_range_m,
                                               field.max_dist_m))
    assert np.all(ras.pen_r[~ras.real] == beam_penalty(field.max_dist_m, field.sigma_range_m,
                                                        field.max_dist_m))
    # states in their cells; hit cells are the sites' cells
    row, col, _ = r.cell_of(ras.xy)
    np.testing.assert_array_equal(ras.base, padded_cells(geo, row * r.cols + col))
    sites = problem.scans.hit_ids[ras.ok]
    np.testing.assert_array_equal(ras.hit[ras.ok],
                                  padded_cells(geo, problem.map.site_cells(sites)))


def test_offsets_land_where_the_endpoint_formula_does(built):
    problem, _, grid, ras = built
    geo, r = ras.geo, grid.raster
    ucos, usin = problem.directions
    off = beam_offsets(ras, (np.ascontiguousarray(ucos), np.ascontiguousarray(usin)), 16)
    m = len(ras.heading)
    checked = 0
    for x in range(0, m, 7):
        assert list(off.validk[x, :off.nvalid[x]]) == list(np.flatnonzero(ras.ok[x]))
        for t in range(0, m, 5):
            j = ras.heading[t]
            for k in np.flatnonzero(ras.ok[x]):
                d = off.delta[x, j, k]
                if d == K.AMBIGUOUS:
                    continue
                e = ras.xy[t] + ras.ranges[x, k] * np.array([ucos[j, k], usin[j, k]])
                rr, cc, inside = r.cell_of(e[None])
                if inside[0]:
                    assert ras.base[t] + d == padded_cells(geo, rr * r.cols + cc)[0]
                    checked += 1
    assert checked > 100
    assert sorted(set(off.order[0, 0, :off.nvalid[0]])) == list(np.flatnonzero(ras.ok[0]))


def test_inverted_index_lists_every_valid_beam_under_its_hit_cell(built):
    _, _, _, ras = built
    inv_ptr, inv_row, inv_beam = inverted_index(ras.hit, ras.ok, len(ras.real))
    assert inv_ptr[-1] == ras.ok.sum()
    for c in np.unique(ras.hit[ras.ok]):
        rows, beams = inv_row[inv_ptr[c]:inv_ptr[c + 1]], inv_beam[inv_ptr[c]:inv_ptr[c + 1]]
        assert np.all(ras.hit[rows, beams] == c)
        assert np.all(np.diff(rows) >= 0)  # rows ascending within a cell
        assert len(rows) == np.sum(ras.hit[ras.ok] == c)


def test_disc_holds_the_offsets_within_max_dist():
    dr, dc, dist = landmark_disc(1.0, 0.25)
    assert np.all(dist < 1.0)
    np.testing.assert_allclose(dist, np.hypot(dr, dc) * 0.25)
    assert len(dr) == sum(1 for a in range(-4, 5) for b in range(-4, 5)
                          if math.hypot(a, b) * 0.25 < 1.0)


def test_base_state_is_the_landmark_free_model(built):
    problem, field, _, _ = built
    engine = FastEngine(problem)
    st = engine.arrays
    pairs = type("Pairs", (), {})()  # the screened values, replaced by the exact ones
    pairs.rel = np.zeros(engine.n_pairs)
    pairs.erel = np.ones(engine.n_pairs)
    every = np.arange(engine.n_states, dtype=np.int64)
    base = base_state(st, engine.params, engine.grid, pairs, every)
    # rel of every pair from the endpoint cells, directly
    for x in range(0, engine.n_states, 11):
        for p in range(st.row_ptr[x], st.row_ptr[x + 1]):
            t = st.tilde[p]
            cells = [K._pc.py_func(x, t, k, st.heading, st.base, st.delta, st.xy, st.ranges,
                                   st.ucos, st.usin, engine.grid)
                     for k in st.validk[x, :st.nvalid[x]]]
            assert base.rel[p] == pytest.approx(-st.pen_r[cells].sum(), abs=1e-12)
        lo, hi = st.row_ptr[x], st.row_ptr[x + 1]
        assert base.S[x] == pytest.approx(np.exp(base.rel[lo:hi]).sum(), rel=1e-12)
        assert base.C[x] == pytest.approx(st.nvalid[x] * engine.params.c_r, rel=1e-14)
    np.testing.assert_allclose(base.rel, engine._base.rel, atol=1e-12)
    assert not base.is_lm.any() and np.all(np.isinf(base.dlm))
