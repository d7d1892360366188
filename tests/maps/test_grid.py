"""OccupancyGrid, resampling, and the OccupancyGridMap model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.distance import cdist

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, OccupancyGridMap
from lmplace.maps.raycast import cast_ray_reference
from lmplace.types import Raster

cells_st = st.tuples(st.integers(1, 23), st.integers(1, 23)).flatmap(
    lambda shape: arrays(np.int8, shape, elements=st.sampled_from([-1, 0, 1])))


def _grid(cells, res=0.05, ox=0.0, oy=0.0, yaw=0.0):
    cells = np.asarray(cells, np.int8)
    return OccupancyGrid(cells, Raster(ox, oy, yaw, res, *cells.shape))


def resample_brute(cells, res, wres):
    """Per working cell: collect the source cells whose centres fall inside it."""
    rows, cols = cells.shape
    wrows = math.ceil(round(rows * res / wres, 9))
    wcols = math.ceil(round(cols * res / wres, 9))
    out = np.empty((wrows, wcols), np.int8)
    for i in range(wrows):
        for j in range(wcols):
            tol = 1e-9 * wres  # a centre on a boundary belongs to the upper cell
            members = [cells[r, c] for r in range(rows) for c in range(cols)
                       if i * wres - tol <= (r + 0.5) * res < (i + 1) * wres - tol
                       and j * wres - tol <= (c + 0.5) * res < (j + 1) * wres - tol]
            m = np.array(members)
            if len(m) == 0:  # a sliver at the far edge holding no source centre
                out[i, j] = -1
            elif (m == 1).any():
                out[i, j] = 1
            elif 2 * (m == 0).sum() >= len(m):
                out[i, j] = 0
            else:
                out[i, j] = -1
    return out


@settings(max_examples=120, deadline=None)
@given(cells=cells_st, res=st.sampled_from([0.05, 0.1, 0.25]),
       ratio=st.sampled_from([1.0, 2.0, 3.0, 4.0, 1.5, 2.5, 10 / 3, 3.7]))
def test_resample_matches_brute_force(cells, res, ratio):
    wres = res * ratio
    g = _grid(cells, res, 1.5, -2.0, 0.3)
    w = g.resample(wres)
    assert w.raster.origin_x_m == 1.5 and w.raster.origin_y_m == -2.0
    assert w.raster.yaw_rad == 0.3 and w.raster.resolution_m == wres
    np.testing.assert_array_equal(w.cells, resample_brute(g.cells, res, wres))


def test_resample_rule_examples():
    # 2x2 blocks: any occupied -> occupied; half free -> free; less -> unknown
    cells = np.array([[1, -1, 0, -1, 0, -1],
                      [-1, -1, 0, -1, -1, -1]], np.int8)
    w = _grid(cells, 0.05).resample(0.1)
    np.testing.assert_array_equal(w.cells, [[1, 0, -1]])
    # partial edge cell: 5 columns at 0.1 -> 3 columns at 0.2, the last holding one column
    cells = np.array([[0, 0, -1, -1, 0]], np.int8)
    w = _grid(cells, 0.1).resample(0.2)
    assert w.shape == (1, 3)
    np.testing.assert_array_equal(w.cells, [[0, -1, 0]])
    # exact multiples do not create an empty extra row (580 * 0.05 / 0.5 = 58.000000000000001)
    assert _grid(np.zeros((580, 20)), 0.05).resample(0.5).shape == (58, 2)


def test_resample_finer_takes_source_at_centre():
    g = _grid([[1, 0], [-1, 0]], 0.5)
    w = g.resample(0.25)
    np.testing.assert_array_equal(w.cells, np.kron(g.cells, np.ones((2, 2), np.int8)))


@settings(max_examples=100, deadline=None)
@given(ox=st.floats(-50, 50), oy=st.floats(-50, 50), yaw=st.floats(-math.pi, math.pi),
       res=st.floats(0.01, 1.0), rows=st.integers(1, 40), cols=st.integers(1, 40),
       pts=arrays(np.float64, (5, 2), elements=st.floats(-100, 100)))
def test_raster_transforms_invert(ox, oy, yaw, res, rows, cols, pts):
    r = Raster(ox, oy, yaw, res, rows, cols)
    np.testing.assert_allclose(r.to_map(r.to_local(pts)), pts, atol=1e-9)
    np.testing.assert_allclose(r.to_local(r.to_map(pts)), pts, atol=1e-9)
    ids = np.arange(r.size)
    row, col, inside = r.cell_of(r.centres(ids))
    assert inside.all()
    np.testing.assert_array_equal(row * cols + col, ids)


def test_grid_validation_and_equality():
    r = Raster(0, 0, 0, 0.1, 2, 3)
    with pytest.raises(ValueError, match="shape"):
        OccupancyGrid(np.zeros((3, 2), np.int8), r)
    with pytest.raises(ValueError, match="-1, 0, 1"):
        OccupancyGrid(np.full((2, 3), 2), r)
    with pytest.raises(ValueError, match="integers"):
        OccupancyGrid(np.zeros((2, 3), float), r)
    g = OccupancyGrid(np.zeros((2, 3), np.int64), r)
    assert g.cells.dtype == np.int8 and not g.cells.flags.writeable
    assert g == OccupancyGrid(np.zeros((2, 3), np.int8), r)
    assert g != OccupancyGrid(np.ones((2, 3), np.int8), r)
    assert g != OccupancyGrid(np.zeros((2, 3), np.int8), Raster(0, 0, 0.1, 0.1, 2, 3))
    assert g.free.all() and not g.occupied.any() and not g.unknown.any()


def _room(res=0.1, yaw=0.0, ox=0.0, oy=0.0, n=40):
    cells = np.zeros((n, n), np.int8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = OCCUPIED
    cells[10:13, 25:27] = OCCUPIED
    cells[30:, 30:] = UNKNOWN
    cells[30:, 30] = OCCUPIED
    return _grid(cells, res, ox, oy, yaw)


def test_map_validation():
    g = _room()
    with pytest.raises(InputError, match="working_resolution_m"):
        OccupancyGridMap(g, -1.0)
    with pytest.raises(InputError, match="at least"):
        OccupancyGridMap(g, 0.05)
    with pytest.raises(InputError, match="no free cell"):
        OccupancyGridMap(_grid(np.ones((4, 4), np.int8), 0.1), 0.2)
    with pytest.raises(ValueError):
        OccupancyGridMap(np.zeros((3, 3)), 0.5)


def test_free_space_candidates_is_free():
    m = OccupancyGridMap(_room(yaw=0.4, ox=2.0, oy=-1.0), 0.5)
    w = m.working
    fs = m.free_space()
    np.testing.assert_array_equal(fs.cell_ids, np.flatnonzero(w.cells.ravel() == FREE))
    np.testing.assert_allclose(fs.positions, w.raster.centres(fs.cell_ids))
    sites = m.candidates()
    np.testing.assert_array_equal(sites.ids, np.flatnonzero(w.cells.ravel() == OCCUPIED))
    assert len(sites) == int(w.occupied.sum())
    np.testing.assert_array_equal(m.site_cells(sites.ids), sites.ids)
    # is_free at native fidelity, in the map frame (yaw applied)
    r = m.grid.raster
    ids = np.arange(r.size)
    np.testing.assert_array_equal(m.is_free(r.centres(ids)), m.grid.cells.ravel() == FREE)
    assert not m.is_free(np.array([[-100.0, -100.0]])).any()
    s = m.summary()
    assert s["states"] == 4 * len(fs) and s["sites"] == len(sites)


@pytest.mark.parametrize("working", [False, True])
def test_distance_grids_brute_force(working):
    m = OccupancyGridMap(_room(yaw=-0.7), 0.5)
    g = m.working if working else m.grid
    dg = m.distance_grid(working=working)
    assert dg.raster == g.raster
    ids = np.arange(g.raster.size)
    centres = g.raster.centres(ids)
    obst = centres[g.occupied.ravel()]
    want = cdist(centres, obst).min(1)
    np.testing.assert_allclose(dg.obstacle_m.ravel(), want, atol=1e-9)
    np.testing.assert_allclose(m.obstacle_distance(centres, working=working), want, atol=1e-9)
    assert m.obstacle_distance(np.array([[1e4, 1e4]]), working=working)[0] == np.inf
    # landmarks: two sites
    sites = m.candidates().ids[[0, 7]]
    if working:
        lm = m.working.raster.centres(sites)
    else:
        mask = np.isin(m.native_to_working.ravel(), sites) & m.grid.occupied.ravel()
        lm = centres[mask]
    want_lm = cdist(centres, lm).min(1)
    np.testing.assert_allclose(m.landmark_distance_grid(sites, working=working).ravel(), want_lm,
                               atol=1e-9)
    np.testing.assert_allclose(m.landmark_distance(centres, sites, working=working), want_lm,
                               atol=1e-9)
    assert np.isinf(m.landmark_distance(centres[:3], [], working=working)).all()
    free_id = m.free_space().cell_ids[0]
    with pytest.raises(ValueError, match="not sites"):
        m.landmark_distance(centres[:3], [free_id], working=working)


def test_native_cells_map_to_working_cells_by_centre():
    m = OccupancyGridMap(_room(res=0.05, n=47), 0.3)  # non-integer ratio
    r, w = m.grid.raster, m.working.raster
    ids = np.arange(r.size)
    row, col, inside = w.cell_of(r.centres(ids))
    row, col = np.minimum(row, w.rows - 1), np.minimum(col, w.cols - 1)
    np.testing.assert_array_equal(m.native_to_working.ravel(), row * w.cols + col)
    # every occupied native cell lies in an occupied working cell
    assert m.working.occupied.ravel()[m.native_to_working[m.grid.occupied]].all()


@settings(max_examples=60, deadline=None)
@given(cells=st.tuples(st.integers(2, 16), st.integers(2, 16)).flatmap(
           lambda s: arrays(np.int8, s, elements=st.sampled_from([-1, 0, 0, 1]))),
       yaw=st.floats(-math.pi, math.pi), ox=st.floats(-5, 5), oy=st.floats(-5, 5),
       seed=st.integers(0, 2**31))
def test_raycast_map_frame_against_reference(cells, yaw, ox, oy, seed):
    cells = cells.copy()
    cells[:2, :2] = FREE  # one free working cell
    g = _grid(cells, 0.25, ox, oy, yaw)
    m = OccupancyGridMap(g, 0.5)
    rng = np.random.default_rng(seed)
    n = 20
    local = rng.uniform(-0.5, 4.5, size=(n, 2))
    origins = g.raster.to_map(local)
    angles = rng.uniform(-np.pi, np.pi, n)
    for working in (False, True):
        grid = m.working if working else m.grid
        res = grid.resolution_m
        ranges, ids = m.raycast(origins, angles, 3.0, working=working)
        for i in range(n):
            lo = grid.raster.to_local(origins[i]) / res
            a = angles[i] - yaw
            h, t_in, t_out = cast_ray_reference(grid.cells, lo[0], lo[1], math.cos(a),
                                                math.sin(a), 3.0 / res)
            if h < 0:
                assert ids[i] == -1 and ranges[i] == np.inf
                continue
            if working:
                assert ids[i] == h
                assert ranges[i] == pytest.approx(0.5 * (t_in + t_out) * res, abs=1e-9)
                end = origins[i] + ranges[i] * np.array([math.cos(angles[i]),
                                                         math.sin(angles[i])])
                row, col, inside = grid.raster.cell_of(end)
                assert inside and row * grid.raster.cols + col == h
            else:
                assert ids[i] == m.native_to_working.ravel()[h]
                assert ranges[i] == pytest.approx(t_in * res, abs=1e-9)


def test_working_endpoints_strictly_inside_hit_cell_on_states():
    """Ideal beams from every state: the endpoint falls in its own hit cell (d = 0)."""
    from lmplace.maps.synthetic import make_environment

    m = OccupancyGridMap(make_environment("office"), 0.5)
    fs = m.free_space()
    bearings = np.deg2rad(np.linspace(-90, 90, 61))
    heads = np.arange(4) * np.pi / 2
    origins = np.repeat(fs.positions, 4, axis=0)[:, None, :]
    angles = np.tile(heads, len(fs))[:, None] + bearings[None, :]
    ranges, ids = m.raycast(origins, angles, 10.0, working=True)
    assert ranges.shape == ids.shape == angles.shape
    ok = ids >= 0
    assert ok.mean() > 0.9
    ends = np.broadcast_to(origins, (*angles.shape, 2))[ok] + ranges[ok][:, None] * np.stack(
        [np.cos(angles[ok]), np.sin(angles[ok])], -1)
    w = m.working.raster
    row, col, inside = w.cell_of(ends)
    assert inside.all()
    np.testing.assert_array_equal(row * w.cols + col, ids[ok])
    assert (m.obstacle_distance(ends, working=True) == 0).all()
    # never on a cell edge
    local = w.to_local(ends) / w.resolution_m
    frac = local - np.floor(local)
    assert ((frac > 1e-9) & (frac < 1 - 1e-9)).all()


def test_native_raycast_on_office():
    from lmplace.maps.synthetic import make_environment

    m = OccupancyGridMap(make_environment("office"), 0.5)
    # from a room centre straight down to the outer wall at y in [0.15, 0.35]
    ranges, ids = m.raycast(np.array([[3.0, 2.0]]), np.array([-np.pi / 2]), 10.0)
    assert ranges[0] == pytest.approx(2.0 - 0.35, abs=1e-9)
    assert ids[0] == m.working.raster.cols * 0 + 6
    ranges, ids = m.raycast(np.array([[3.0, 2.0]]), np.array([-np.pi / 2]), 1.0)
    assert ranges[0] == np.inf and ids[0] == -1
