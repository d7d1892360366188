"""Mount points: snapped to a wall face at native resolution, normals into free space, clutter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wall_maps import NATIVE, room, sensor

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED, OccupancyGrid, OccupancyGridMap
from lmplace.maps.raycast import cast_ray_reference
from lmplace.placement.mounts import (
    RAY_NUDGE_PX,
    SIDE_NORMALS,
    MountOptions,
    mount_points,
    native_beam_hits,
    stripe_width_m,
    wall_site_mask,
)
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.types import Raster
from lmplace.uniqueness import build_problem


def native_hits_reference(problem, site_ids):
    """Slow, obvious native re-cast: one exact slab traversal per beam, then the entry face."""
    m = problem.map
    r = m.grid.raster
    res = r.resolution_m
    out = set()
    max_t = (problem.sensor.max_range_m + math.sqrt(2.0) * m.working_resolution_m) / res
    for s in range(len(problem.states)):
        for k in range(problem.n_beams):
            site = int(problem.scans.hit_ids[s, k])
            if site not in site_ids:
                continue
            o = r.to_local(problem.states.xy[s]) / res
            a = problem.states.theta[s] + problem.scans.bearings_rad[k] - r.yaw_rad
            d = (math.cos(a), math.sin(a))
            if min(abs(d[0]), abs(d[1])) < 1e-9:  # along a pixel line: to the ray's left
                o = (o[0] - RAY_NUDGE_PX * d[1], o[1] + RAY_NUDGE_PX * d[0])
            hit, t_in, _ = cast_ray_reference(np.asarray(m.grid.cells), o[0], o[1], d[0], d[1],
                                              max_t)
            if hit < 0 or m.native_to_working.ravel()[hit] != site:
                continue
            row, col = divmod(hit, r.cols)
            p = (o[0] + t_in * d[0], o[1] + t_in * d[1])
            sides = [(abs(p[0] - col), 0, d[0] > 0), (abs(p[0] - col - 1), 1, d[0] < 0),
                     (abs(p[1] - row), 2, d[1] > 0), (abs(p[1] - row - 1), 3, d[1] < 0)]
            side = min((g, sd) for g, sd, ok in sides if ok)[1]
            dr, dc = {0: (0, -1), 1: (0, 1), 2: (-1, 0), 3: (1, 0)}[side]
            nr, nc = row + dr, col + dc
            if 0 <= nr < r.rows and 0 <= nc < r.cols and m.grid.cells[nr, nc] == FREE:
                out.add((site, row, col, side))
    return out


def check_on_face(m: OccupancyGridMap, mount) -> None:
    """The mount point lies on an occupied|free pixel boundary, its normal looks into free."""
    r = m.grid.raster
    res = r.resolution_m
    p = r.to_local([mount.x_m, mount.y_m]) / res
    frac = np.abs(p - np.round(p))
    # on a pixel edge: one coordinate on a grid line, the other at a pixel's half
    on_x = frac[0] < 1e-6 and abs(frac[1] - 0.5) < 1e-6
    on_y = frac[1] < 1e-6 and abs(frac[0] - 0.5) < 1e-6
    assert on_x or on_y
    axis = np.array([1.0, 0.0]) if on_x else np.array([0.0, 1.0])
    a = r.to_map((p + 0.25 * axis) * res)
    b = r.to_map((p - 0.25 * axis) * res)
    cells = {int(m.grid.cells[rr, cc]) for rr, cc, _ in [r.cell_of(a), r.cell_of(b)]}
    assert cells == {OCCUPIED, FREE}
    n = np.array([mount.normal_x, mount.normal_y])
    assert abs(np.hypot(*n) - 1) < 1e-9
    outside = np.array([mount.x_m, mount.y_m]) + 0.25 * res * n
    inside = np.array([mount.x_m, mount.y_m]) - 0.25 * res * n
    assert m.is_free(outside[None])[0]
    row, col, _ = r.cell_of(inside)
    assert m.grid.cells[row, col] == OCCUPIED
    # the occupied pixel belongs to the landmark's site
    assert m.native_to_working[row, col] == mount.site_id


def test_fast_native_hits_match_the_reference():
    m = room(30, 24, blobs=[(8, 9)], yaw=0.3)
    problem = build_problem(m, LikelihoodFieldSensor(n_beams=15, max_range_m=4.0), n_theta=4)
    sites = set(int(s) for s in problem.candidates.ids)
    fast = native_beam_hits(problem, sorted(sites))
    got = set(zip(fast.site.tolist(), fast.row.tolist(), fast.col.tolist(), fast.side.tolist(),
                  strict=True))
    assert got == native_hits_reference(problem, sites)
    assert len(got) > 20


def test_axis_aligned_wall_mounts_face_the_room():
    m = room()
    problem = build_problem(m, sensor())
    ids = problem.candidates.ids[wall_site_mask(problem, problem.candidates.ids)]
    mounts = mount_points(problem, ids)
    centre = np.array([-1.0 + 2.0, 2.0 + 1.5])
    for mount in mounts:
        check_on_face(m, mount)
        # every wall of a closed room faces its inside: the normal points towards the centre
        to_centre = centre - (mount.x_m, mount.y_m)
        assert np.dot(to_centre, (mount.normal_x, mount.normal_y)) > 0
        assert min(abs(mount.normal_x), abs(mount.normal_y)) < 1e-9  # axis-aligned walls
        assert mount.beams > 0 and mount.range_min_m <= mount.range_max_m


def test_clutter_sites_are_excluded_unless_allowed():
    from lmplace.placement.problem import build_placement_problem
    from lmplace.uniqueness.objectives import AverageUniqueness

    m = room(blobs=[(15, 20)])  # one pixel in the middle of the room
    blob_site = int(m.native_to_working[15, 20])
    problem = build_problem(m, sensor())
    assert blob_site in problem.candidates.ids  # the working grid sees it as an obstacle
    keep = wall_site_mask(problem, problem.candidates.ids)
    assert not keep[list(problem.candidates.ids).index(blob_site)]
    # the room's corner cells are seen on the working grid, but natively the beams end on the
    # neighbouring walls first: no face of theirs is seen, so they are not mountable either
    corners = {0, 7, 40, 47}
    assert set(problem.candidates.ids[~keep].tolist()) == {blob_site} | corners
    placed = build_placement_problem(m, sensor(), objective=AverageUniqueness())
    assert blob_site not in placed.candidates.ids
    assert placed.uniqueness.info["n_clutter"] == 5
    allowed = build_placement_problem(m, sensor(), objective=AverageUniqueness(),
                                      allow_clutter=True)
    assert blob_site in allowed.candidates.ids
    # placed anyway, the blob still gets a mount on its face; a corner has none
    check_on_face(m, mount_points(problem, [blob_site])[0])
    with pytest.raises(InputError, match="no wall face"):
        mount_points(problem, [0])
    assert mount_points(problem, [0], strict=False) == [None]


def test_a_blob_big_enough_is_a_wall():
    """A 0.4 m pillar holds the stripe (0.13 m at 5 m) plus its margin; a 0.2 m one does not."""
    big = [(r, c) for r in range(13, 17) for c in range(18, 22)]
    m = room(blobs=big)
    problem = build_problem(m, sensor())
    site = int(m.native_to_working[15, 20])
    assert wall_site_mask(problem, [site])[0]
    check_on_face(m, mount_points(problem, [site])[0])
    m = room(blobs=[(15, 20), (15, 21), (16, 20), (16, 21)])
    problem = build_problem(m, sensor())
    assert not wall_site_mask(problem, [int(m.native_to_working[15, 20])])[0]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(3, 26), st.integers(3, 36)), min_size=0, max_size=30),
       st.floats(-math.pi, math.pi), st.integers(1, 3))
def test_random_maps_mounts_lie_on_faces(blobs, yaw, wall_px):
    m = room(blobs=blobs, wall_px=wall_px, yaw=yaw)
    problem = build_problem(m, LikelihoodFieldSensor(n_beams=19, max_range_m=4.0))
    ids = problem.candidates.ids[wall_site_mask(problem, problem.candidates.ids)]
    for mount in mount_points(problem, ids):
        check_on_face(m, mount)


def test_staircase_wall_normal_is_the_walls_normal():
    # a 45 degree wall: occupied below the diagonal
    n = 40
    rows, cols = np.mgrid[0:n, 0:n]
    cells = np.where(rows < cols - 5, OCCUPIED, FREE).astype(np.int8)
    cells[:2, :] = cells[-2:, :] = cells[:, :2] = cells[:, -2:] = OCCUPIED
    m = OccupancyGridMap(OccupancyGrid(cells, Raster(0, 0, 0, NATIVE, n, n)), 0.5)
    problem = build_problem(m, sensor())
    site = int(m.native_to_working[18, 25])  # on the diagonal, far from the corners
    mount = mount_points(problem, [site])[0]
    check_on_face(m, mount)
    assert np.allclose([mount.normal_x, mount.normal_y], [-math.sqrt(0.5), math.sqrt(0.5)],
                       atol=0.2)


@given(st.integers(1, 8), st.floats(0.5, 30.0), st.floats(0.1, 5.0), st.floats(0, 1))
def test_stripe_width_gives_k_hits_for_any_beam_phase(k, range_m, resolution_deg, phase):
    dtheta = math.radians(resolution_deg)
    width = stripe_width_m(k, range_m, dtheta)
    half_angle = math.atan(0.5 * width / range_m)
    bearings = (np.arange(-400, 401) + phase) * dtheta
    hits = np.sum((bearings >= -half_angle - 1e-12) & (bearings < half_angle - 1e-12))
    assert hits >= k


def test_side_normals_are_unit_and_opposite_in_pairs():
    assert np.allclose(SIDE_NORMALS[0], -SIDE_NORMALS[1])
    assert np.allclose(SIDE_NORMALS[2], -SIDE_NORMALS[3])


def test_mount_options_are_validated():
    with pytest.raises(InputError, match="height_m"):
        MountOptions(height_m=-1)
    with pytest.raises(InputError, match="k_hits"):
        MountOptions(k_hits=0)


def test_wall_ends_reach_the_room_corners():
    from lmplace.placement.mounts import wall_ends

    m = room()  # inside: x in [-0.8, 2.8], y in [2.2, 4.8] (2-pixel walls, origin (-1, 2))
    problem = build_problem(m, sensor())
    ids = problem.candidates.ids[wall_site_mask(problem, problem.candidates.ids)]
    for mount in mount_points(problem, ids):
        left, right = wall_ends(m.grid, mount)
        assert left.kind == right.kind == "corner"
        # facing the wall, the right hand is (-n_y, n_x); the corners bound the inside
        t = np.array([-mount.normal_y, mount.normal_x])
        p = np.array([mount.x_m, mount.y_m])
        for end, sign in ((left, -1), (right, 1)):
            e = np.array([end.x_m, end.y_m])
            assert np.dot(e - p, t) * sign > 0
            assert -0.8 - 1e-9 <= e[0] <= 2.8 + 1e-9 and 2.2 - 1e-9 <= e[1] <= 4.8 + 1e-9
        inside = 3.6 if mount.normal_x == 0 else 2.6
        assert left.distance_m + right.distance_m == pytest.approx(inside, abs=1e-6)


def test_wall_ends_find_a_door_edge_and_follow_a_staircase():
    from lmplace.placement.mounts import MountPoint, WallEnd, face_at, wall_ends

    # bottom wall with a door gap at columns 20-24, and a one-pixel step at column 10
    cells = np.zeros((30, 40), dtype=np.int8)
    cells[:2, :] = cells[-2:, :] = cells[:, :2] = cells[:, -2:] = OCCUPIED
    cells[:2, 20:25] = FREE
    cells[2, 10:] = OCCUPIED  # the wall steps one pixel up at x = 10 px
    cells[2, 20:25] = FREE
    grid = OccupancyGrid(cells, Raster(0, 0, 0, NATIVE, 30, 40))
    mount = MountPoint(0, 0.65, 0.2, 0.0, 1.0, 0.3, 0.5, 0.1, 1, 1, 1)
    assert face_at(grid, 0.65, 0.2) == (1, 6, 3)
    left, right = wall_ends(grid, mount)
    # facing the wall (south), right is west: the corner at x = 0.2; left is east: the step is
    # followed up to the door edge at x = 2.0
    assert right == WallEnd(pytest.approx(0.45), "corner", pytest.approx(0.2), pytest.approx(0.2))
    assert left.kind == "opening"
    assert left.x_m == pytest.approx(2.0) and left.y_m == pytest.approx(0.3)
    assert wall_ends(grid, MountPoint(0, 0.6, 0.2, 0, 1, 0.3, 0.5, 0.1, 1, 1, 1)) is None


def test_wall_ends_cross_ragged_walls_and_unknown_fronts():
    from lmplace.maps.grid import UNKNOWN
    from lmplace.placement.mounts import MountPoint, wall_ends

    cells = np.zeros((30, 40), dtype=np.int8)
    cells[:2, :] = cells[-2:, :] = cells[:, :2] = cells[:, -2:] = OCCUPIED
    cells[2, 12:14] = OCCUPIED  # a 1-pixel bump
    cells[2:4, 20] = OCCUPIED  # a 2-pixel spike
    cells[2, 25:28] = UNKNOWN  # unmapped pixels in front of the wall
    grid = OccupancyGrid(cells, Raster(0, 0, 0, NATIVE, 30, 40))
    mount = MountPoint(0, 0.65, 0.2, 0.0, 1.0, 0.3, 0.5, 0.1, 1, 1, 1)
    left, right = wall_ends(grid, mount)
    assert left.kind == right.kind == "corner"
    assert left.x_m == pytest.approx(3.8) and right.x_m == pytest.approx(0.2)
    cells[2:5, 20] = OCCUPIED  # 3 pixels: more than the 2-pixel tolerance, a corner
    left, _ = wall_ends(OccupancyGrid(cells, grid.raster), mount)
    assert left.kind == "corner" and left.x_m == pytest.approx(2.0)
