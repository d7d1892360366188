"""Open3D map kinds against the occupancy grid of the same environment, and their contracts."""

from __future__ import annotations

import numpy as np
import pytest
from lmplace_open3d.convert import grid_to_mesh, grid_to_points
from lmplace_open3d.maps import MeshMap, PointCloudMap
from scipy import ndimage

from lmplace.maps.grid import OccupancyGridMap
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.testing import check_map_model, check_sensor_model, make_tiny_grid


def _same_cell(a_raster, a_ids, b_raster, b_ids):
    """Do two rasters' cells (by centre) coincide?"""
    return np.abs(a_raster.centres(a_ids) - b_raster.centres(b_ids)).max(axis=1) < 1e-9


def _free_rays(grid_map, n, seed):
    rng = np.random.default_rng(seed)
    free = grid_map.free_space()
    o = free.positions[rng.integers(len(free), size=n)] + rng.uniform(-0.25, 0.25, (n, 2))
    a = rng.uniform(-np.pi, np.pi, n)
    keep = grid_map.is_free(o)
    return o[keep], a[keep]


@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_sites_and_free_space_match_the_grid(symmetric_maps, kind):
    grid, m = symmetric_maps["grid"], symmetric_maps[kind]
    g_sites = {tuple(p) for p in np.round(grid.working.raster.centres(grid.candidates().ids), 6)}
    m_sites = {tuple(p) for p in np.round(m.working_raster.centres(m.candidates().ids), 6)}
    assert g_sites == m_sites
    g_free = {tuple(p) for p in np.round(grid.free_space().positions, 6)}
    m_free = {tuple(p) for p in np.round(m.free_space().positions, 6)}
    assert g_free == m_free


@pytest.mark.parametrize("kind,native_share", [("points", 0.95), ("mesh", 0.99)])
def test_full_fidelity_rays_agree_with_the_grid(symmetric_maps, kind, native_share):
    """Ranges within one cell of the grid's: >= 99 % of beams within a working cell (0.5 m),
    and within a native cell (0.05 m) for >= 99 % (mesh) / >= 95 % (points: discs bulge at
    grazing angles); hit sites in the same working cell for >= 98 %."""
    grid, m = symmetric_maps["grid"], symmetric_maps[kind]
    o, a = _free_rays(grid, 6000, seed=1)
    rg, ig = grid.raycast(o, a, 10.0)
    r, i = m.raycast(o, a, 10.0)
    both = np.isfinite(rg) & np.isfinite(r)
    assert np.mean(np.isfinite(rg) == np.isfinite(r)) >= 0.99
    err = np.abs(r[both] - rg[both])
    assert np.mean(err <= 0.5) >= 0.99
    assert np.mean(err <= 0.05) >= native_share
    same = _same_cell(grid.working.raster, ig[both], m.working_raster, i[both])
    assert same.mean() >= 0.98


@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_working_rays_equal_the_grids(symmetric_maps, kind):
    """The default working model (docs/design.md, section 3) is the grid's: same hits and
    ranges."""
    grid, m = symmetric_maps["grid"], symmetric_maps[kind]
    o, a = _free_rays(grid, 3000, seed=2)
    rg, ig = grid.raycast(o, a, 10.0, working=True)
    r, i = m.raycast(o, a, 10.0, working=True)
    assert np.array_equal(np.isfinite(rg), np.isfinite(r))
    hit = np.isfinite(r)
    np.testing.assert_allclose(r[hit], rg[hit], atol=1e-9)
    assert _same_cell(grid.working.raster, ig[hit], m.working_raster, i[hit]).all()


@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_geometry_working_rays_keep_the_endpoint_in_the_hit_cell(symmetric_grid, kind):
    if kind == "points":
        m = PointCloudMap(grid_to_points(symmetric_grid), working_rays="geometry")
    else:
        m = MeshMap(*grid_to_mesh(symmetric_grid), working_rays="geometry")
    free = m.free_space()
    rng = np.random.default_rng(3)
    o = free.positions[rng.integers(len(free), size=4000)]
    a = rng.uniform(-np.pi, np.pi, len(o))
    r, i = m.raycast(o, a, 10.0, working=True)
    rf, i_f = m.raycast(o, a, 10.0, working=False)
    hit = i >= 0
    ends = o[hit] + r[hit, None] * np.stack([np.cos(a[hit]), np.sin(a[hit])], -1)
    row, col, inside = m.working_raster.cell_of(ends)
    assert inside.all()
    assert np.array_equal(row * m.working_raster.cols + col, i[hit])
    assert m.obstacle_distance(ends, working=True).max() == 0.0
    # the geometry decides the hit: the same site as the full-fidelity cast for most rays
    assert np.mean(i[hit] == i_f[hit]) >= 0.98


@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_working_distance_raster_is_the_edt_of_the_sites(symmetric_maps, kind):
    """Open3D KD-tree distances between cell centres == scipy's exact EDT (the reference)."""
    m = symmetric_maps[kind]
    dg = m.distance_grid(working=True)
    ref = ndimage.distance_transform_edt(~m.site_mask, sampling=m.working_resolution_m)
    np.testing.assert_allclose(dg.obstacle_m, ref, atol=1e-9)
    lm = m.candidates().ids[[0, 7, 40]]
    mask = np.zeros(m.working_raster.size, bool)
    mask[lm] = True
    ref_lm = ndimage.distance_transform_edt(~mask.reshape(m.working_raster.shape),
                                            sampling=m.working_resolution_m)
    np.testing.assert_allclose(m.landmark_distance_grid(lm, working=True), ref_lm, atol=1e-9)
    assert np.isinf(m.landmark_distance_grid([], working=True)).all()


def test_exact_distances_of_a_point_cloud_are_kd_minus_radius():
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    ring = np.array([[np.cos(t), np.sin(t)] for t in np.linspace(0, 2 * np.pi, 400)]) * 3 + 0.5
    m = PointCloudMap(np.vstack([pts, ring]), surface_radius_m=0.1, resolution_m=0.05)
    q = np.array([[0.5, 0.0], [0.0, 0.5]])
    brute = np.min(np.linalg.norm(q[:, None] - m.surface_xy[None], axis=2), axis=1) - 0.1
    np.testing.assert_allclose(m.obstacle_distance(q), np.maximum(brute, 0), atol=1e-9)
    # a ray along the x axis from the middle hits the second disc's prism at ~0.5 - 0.1
    r, _ = m.raycast(np.array([[0.5, 0.0]]), np.array([0.0]), 5.0)
    assert abs(r[0] - 0.4) < 1e-5


def test_mesh_distances_are_planar(symmetric_maps):
    """compute_distance on the vertical quads is the planar distance to the cross-section."""
    m = symmetric_maps["mesh"]
    rng = np.random.default_rng(4)
    q = m.free_space().positions[rng.integers(len(m.free_space()), size=200)]
    a, b = m.segments
    ab = b - a
    f = np.clip(np.einsum("qsk,sk->qs", q[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
    closest = a[None] + f[..., None] * ab[None]
    brute = np.linalg.norm(q[:, None] - closest, axis=2).min(1)
    np.testing.assert_allclose(m.obstacle_distance(q), brute, atol=2e-5)


def test_ideal_scans_score_zero_distance_at_the_true_pose(symmetric_maps):
    sensor = LikelihoodFieldSensor()
    for kind in ("points", "mesh"):
        m = symmetric_maps[kind]
        free = m.free_space()
        poses = np.column_stack([free.positions[::50], np.zeros(len(free.positions[::50]))])
        scans = sensor.ideal_scans(m, poses, [])
        for s in range(len(poses)):
            scan = scans.scan(s)
            ll = sensor.log_likelihood(m, [], scan, poses[s:s + 1], working=True)
            n = np.isfinite(scan.ranges).sum()
            assert ll[0] == pytest.approx(n * sensor.const_range)


def test_landmark_distances_at_full_fidelity(symmetric_maps):
    m = symmetric_maps["points"]
    lm = m.candidates().ids[[3, 50]]
    q = m.free_space().positions[:100]
    d_l = m.landmark_distance(q, lm)
    d_o = m.obstacle_distance(q)
    assert (d_l >= d_o - 1e-9).all()
    pick = np.isin(m.surface_cell, lm)
    brute = np.linalg.norm(q[:, None] - m.surface_xy[pick][None], axis=2).min(1)
    np.testing.assert_allclose(d_l, np.maximum(brute - m.surface_radius_m, 0), atol=1e-9)
    fine = m.landmark_distance_grid(lm, working=False)
    assert fine.shape == m.fine_raster.shape and (fine == 0).any()


@pytest.mark.parametrize("factory", ["points", "mesh", "points-geometry", "mesh-geometry"])
def test_contracts(factory):
    g = make_tiny_grid()
    rays = "geometry" if factory.endswith("geometry") else "raster"
    if factory.startswith("points"):
        m = PointCloudMap(grid_to_points(g), working_rays=rays)
    else:
        m = MeshMap(*grid_to_mesh(g), working_rays=rays)
    check_map_model(m)
    check_sensor_model(LikelihoodFieldSensor(n_beams=19, max_range_m=6.0), m)


def _two_rooms():
    """Two closed square rooms side by side (2-D point cloud, 0.05 m spacing)."""
    pts = []
    for x0 in (0.0, 5.0):
        s = np.arange(0, 4.0001, 0.05)
        pts += [np.column_stack([x0 + s, np.zeros_like(s)]),
                np.column_stack([x0 + s, np.full_like(s, 4.0)]),
                np.column_stack([np.full_like(s, x0), s]),
                np.column_stack([np.full_like(s, x0 + 4.0), s])]
    return np.vstack(pts)


def test_free_space_rules():
    pts = _two_rooms()
    m = PointCloudMap(pts)
    free = m.free_space()
    assert np.all((free.positions[:, 0] < 4) | (free.positions[:, 0] > 5))
    left = PointCloudMap(pts, start_xy_m=(2.0, 2.0))
    assert 0 < len(left.free_space()) < len(free)
    assert (left.free_space().positions[:, 0] < 4).all()
    clear = PointCloudMap(pts, clearance_m=1.0)
    d = clear.obstacle_distance(clear.free_space().positions)
    assert len(clear.free_space()) < len(free) and (d >= 1.0).all()
    assert m.is_free(np.array([[2.0, 2.0], [4.0, 2.0], [4.5, 2.0], [-3.0, 0.0]])).tolist() == [
        True, False, False, False]


def test_mesh_solids_hold_no_free_space(symmetric_maps):
    """A thick closed solid's interior is not free (crossing parity)."""
    from lmplace.maps.grid import OCCUPIED, OccupancyGrid

    g = make_tiny_grid()
    cells = np.array(g.cells)
    cells[20:60, 80:110] = OCCUPIED  # a 1.5 x 2 m block
    g2 = OccupancyGrid(cells, g.raster)
    m = MeshMap(*grid_to_mesh(g2))
    assert m.closed_section
    gm = OccupancyGridMap(g2, 0.5)
    m_free = {tuple(p) for p in np.round(m.free_space().positions, 6)}
    g_free = {tuple(p) for p in np.round(gm.free_space().positions, 6)}
    assert m_free == g_free


def test_open_cloud_needs_a_start_point():
    from lmplace.errors import InputError

    line = np.column_stack([np.arange(0, 5, 0.05), np.zeros(100)])
    with pytest.raises(InputError, match="start_xy_m"):
        PointCloudMap(line)
    m = PointCloudMap(line, start_xy_m=(2.0, 1.0))
    assert len(m.free_space()) > 0
    with pytest.raises(InputError, match="start_xy_m: .* not in free space"):
        PointCloudMap(line, start_xy_m=(2.0, 0.0))
