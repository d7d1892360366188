"""Exact grid traversal (Amanatides-Woo) against brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lmplace.maps.raycast import (
    cast_beam_supersampled,
    cast_ray,
    cast_ray_reference,
    cast_rays,
    march_ray,
)

grids = st.tuples(st.integers(1, 12), st.integers(1, 12)).flatmap(
    lambda shape: arrays(np.int8, shape, elements=st.sampled_from([-1, 0, 0, 0, 1])))


def _ray(draw_origin, angle):
    return draw_origin[0], draw_origin[1], math.cos(angle), math.sin(angle)


@settings(max_examples=300, deadline=None)
@given(cells=grids, fx=st.floats(-0.3, 1.3), fy=st.floats(-0.3, 1.3),
       angle=st.floats(-math.pi, math.pi), max_t=st.floats(0.0, 30.0))
def test_matches_exact_brute_force(cells, fx, fy, angle, max_t):
    rows, cols = cells.shape
    ox, oy, dx, dy = _ray((fx * cols, fy * rows), angle)
    got = cast_ray(cells, ox, oy, dx, dy, max_t)
    want = cast_ray_reference(cells, ox, oy, dx, dy, max_t)
    assert got[0] == want[0]
    if want[0] >= 0:
        assert got[1] == pytest.approx(want[1], abs=1e-9)
        assert got[2] == pytest.approx(want[2], abs=1e-9)
        assert got[1] <= max_t
        assert got[2] >= got[1]
    else:
        assert got[1] == math.inf and got[2] == math.inf


@settings(max_examples=150, deadline=None)
@given(cells=grids, fx=st.floats(0.0, 1.0, exclude_max=True),
       fy=st.floats(0.0, 1.0, exclude_max=True), angle=st.floats(-math.pi, math.pi))
def test_matches_fine_step_marcher(cells, fx, fy, angle):
    step = 1e-3
    rows, cols = cells.shape
    ox, oy, dx, dy = _ray((fx * cols, fy * rows), angle)
    max_t = 40.0
    # a ray a rounding error off a grid line and almost parallel to it crosses the line where
    # the marcher's rounding (not the geometry) decides: skip
    def near_line(o):
        return abs(o - round(o)) < 1e-9

    assume(not ((0 < abs(dy) < 1e-9 and near_line(oy)) or (0 < abs(dx) < 1e-9
                                                            and near_line(ox))))
    got = cast_ray(cells, ox, oy, dx, dy, max_t)
    # the marcher can miss cells crossed over less than a few steps: skip such rays
    probe = np.zeros_like(cells)
    t, short = 0.0, False
    for _ in range(rows + cols + 2):
        probe[:] = 1
        h, a, b = cast_ray_reference(probe, ox + t * dx, oy + t * dy, dx, dy, max_t)
        if h < 0:
            break
        short |= (b - a) < 5 * step
        if got[0] >= 0 and t + a >= got[1] - 1e-12:
            break
        probe[:] = 0
        t += b
    assume(not short)
    want = march_ray(cells, ox, oy, dx, dy, max_t, step=step)
    assert got[0] == want[0]
    if want[0] >= 0:
        assert abs(got[1] - want[1]) <= step
        assert abs(got[2] - want[2]) <= step


def test_axis_aligned_exact():
    cells = np.zeros((5, 7), np.int8)
    cells[2, 5] = 1
    cells[4, 2] = 1
    cells[0, 0] = -1
    # from the centre of (2, 1) to the right: enters (2, 5) at x = 5
    assert cast_ray(cells, 1.5, 2.5, 1.0, 0.0, 10.0) == (2 * 7 + 5, 3.5, 4.5)
    # upward from (0, 2): hits (4, 2)
    assert cast_ray(cells, 2.5, 0.5, 0.0, 1.0, 10.0) == (4 * 7 + 2, 3.5, 4.5)
    # leftward: nothing (unknown is transparent), leaves the grid
    assert cast_ray(cells, 4.5, 0.5, -1.0, 0.0, 10.0)[0] == -1
    # range limit on the entry distance
    assert cast_ray(cells, 1.5, 2.5, 1.0, 0.0, 3.5)[0] == 2 * 7 + 5
    assert cast_ray(cells, 1.5, 2.5, 1.0, 0.0, 3.49)[0] == -1
    # starting inside an occupied cell
    assert cast_ray(cells, 5.25, 2.5, 1.0, 0.0, 10.0) == (2 * 7 + 5, 0.0, 0.75)
    # from outside the grid
    assert cast_ray(cells, -3.0, 2.5, 1.0, 0.0, 100.0) == (2 * 7 + 5, 8.0, 9.0)


def test_diagonal_exact():
    cells = np.zeros((6, 6), np.int8)
    cells[4, 4] = 1
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    hit, t_in, t_out = cast_ray(cells, 0.5, 0.5, c, s, 20.0)
    assert hit == 4 * 6 + 4
    assert t_in == pytest.approx(3.5 * math.sqrt(2), abs=1e-12)
    assert t_out == pytest.approx(4.5 * math.sqrt(2), abs=1e-12)
    # a corner between two cells seals the ray: it passes exactly between (1, 2) and (2, 1)
    cells = np.zeros((4, 4), np.int8)
    cells[3, 3] = 1
    assert cast_ray(cells, 0.5, 0.5, c, s, 20.0)[0] == 15
    # grazing one wall cell's corner passes (a side cell is free)...
    for side in ((1, 2), (2, 1)):
        cells[:] = 0
        cells[side] = 1
        assert cast_ray(cells, 0.5, 0.5, c, s, 20.0)[0] == -1
        assert cast_ray_reference(cells, 0.5, 0.5, c, s, 20.0)[0] == -1
    # ...two wall cells joined at the corner seal it: a corner hit on the x-side cell (1, 2)
    cells[1, 2] = cells[2, 1] = 1
    hit, t_in, t_out = cast_ray(cells, 0.5, 0.5, c, s, 20.0)
    assert hit == 1 * 4 + 2
    assert t_in == t_out == pytest.approx(1.5 * math.sqrt(2), abs=1e-12)
    assert cast_ray_reference(cells, 0.5, 0.5, c, s, 20.0)[:2] == pytest.approx((hit, t_in))
    # the range limit applies to the vertex distance
    assert cast_ray(cells, 0.5, 0.5, c, s, 1.5 * math.sqrt(2) - 1e-6)[0] == -1
    # an occupied diagonal cell behind the vertex is an ordinary hit instead
    cells[2, 2] = 1
    assert cast_ray(cells, 0.5, 0.5, c, s, 20.0)[0] == 2 * 4 + 2


def test_45_degree_beam_into_a_straight_wall_is_an_ordinary_hit():
    """At the vertex where a 45° beam meets a straight wall, the side cell in the wall and the
    diagonal cell it enters tie; the entered cell wins, so the endpoint (midpoint of the
    segment) lies inside a wall cell, as the likelihood model needs (docs/uniqueness.md)."""
    cells = np.zeros((6, 8), np.int8)
    cells[4, :] = 1  # a horizontal wall
    c = math.cos(math.pi / 4)
    hit, t_in, t_out = cast_ray(cells, 1.5, 0.5, c, c, 20.0)
    # from (1.5, 0.5) the beam reaches y = 4 at x = 5: vertex (5, 4); it enters cell (4, 5)
    assert hit == 4 * 8 + 5
    assert t_in == pytest.approx(3.5 * math.sqrt(2))
    assert t_out == pytest.approx(4.5 * math.sqrt(2))
    assert cast_ray_reference(cells, 1.5, 0.5, c, c, 20.0)[0] == hit


def _diagonal_wall(n: int = 40) -> np.ndarray:
    """An n x n grid with a one-cell staircase wall along the anti-diagonal, cells joined only at
    their corners (row + col = n - 1): from either side a 45° ray crosses it at a vertex."""
    cells = np.zeros((n, n), np.int8)
    k = np.arange(n)
    cells[k, n - 1 - k] = 1
    return cells


def _wall_rays(cells, angle_deg):
    """Every ray at ``angle_deg`` from the centre of a free cell below the wall."""
    n = cells.shape[0]
    a = math.radians(angle_deg)
    rows, cols = np.nonzero((cells == 0) & (np.add.outer(np.arange(n), np.arange(n)) < n - 1))
    return cols + 0.5, rows + 0.5, math.cos(a), math.sin(a)


@pytest.mark.parametrize("angle_deg", [45.0, 44.0, 46.0])
def test_diagonal_wall_is_sealed(angle_deg):
    cells = _diagonal_wall()
    n = cells.shape[0]
    ox, oy, dx, dy = _wall_rays(cells, angle_deg)
    hit, t_in, _ = cast_rays(cells, ox, oy, np.full(len(ox), dx), np.full(len(ox), dy), 1e3)
    # every ray ends on the wall, at the wall: none gets through to the far side
    assert (hit >= 0).all()
    assert (cells.ravel()[hit] == 1).all()
    ex, ey = ox + t_in * dx, oy + t_in * dy
    assert (ex + ey <= n + 1e-9).all()  # the far side of the wall is x + y > n
    for i in range(len(ox)):
        assert (hit[i], t_in[i]) == pytest.approx(
            cast_ray_reference(cells, ox[i], oy[i], dx, dy, 1e3)[:2], abs=1e-9)
        assert t_in[i] == pytest.approx(
            cast_beam_supersampled(cells, ox[i], oy[i], dx, dy, 1e3), abs=1e-5)
    if angle_deg == 45.0:
        # rays through centres on the wall's diagonals enter a wall cell (x + y = n - 1 at its
        # lower-left corner); the others meet the vertex where two wall cells join (x + y = n)
        # and used to pass through it
        through_vertex = (np.floor(ox) + np.floor(oy)) % 2 != (n - 1) % 2
        assert through_vertex.sum() > 0
        assert np.allclose(ex + ey, np.where(through_vertex, n, n - 1))
        _, t_in2, t_out2 = cast_rays(cells, ox, oy, np.full(len(ox), dx), np.full(len(ox), dy),
                                     1e3)
        assert (t_out2[through_vertex] == t_in2[through_vertex]).all()


def test_diagonal_wall_44_46_match_plain_traversal():
    """Off 45° no ray passes through a vertex, so the corner rule changes nothing."""
    # a 20-cell wall (190 rays per angle): the fine-step reference samples each ray every
    # 1e-4 cells, and the rays that pass closest to a vertex start next to the wall, which
    # a 40-cell wall (780 rays, 14 CPU s) only adds longer, easier rays to
    cells = _diagonal_wall(20)
    for angle_deg in (44.0, 46.0):
        ox, oy, dx, dy = _wall_rays(cells, angle_deg)
        for i in range(len(ox)):
            got = cast_ray(cells, ox[i], oy[i], dx, dy, 1e3)
            assert got[2] - got[1] > 1e-6  # a real traversal, not a corner hit
            assert got == pytest.approx(march_ray(cells, ox[i], oy[i], dx, dy, 1e3, 1e-4)[:3],
                                        abs=2e-4)


def _vertex_gap(ox, oy, dx, dy, rows, cols, t_max):
    """Smallest positive distance from a grid vertex to the ray segment (0 excluded)."""
    vx, vy = np.meshgrid(np.arange(cols + 1.0), np.arange(rows + 1.0))
    rx, ry = vx - ox, vy - oy
    t = np.clip(rx * dx + ry * dy, 0.0, t_max)
    d = np.hypot(rx - t * dx, ry - t * dy)
    d = d[d > 1e-12]
    return d.min() if d.size else np.inf


@settings(max_examples=200, deadline=None)
@given(cells=grids, cx=st.integers(0, 11), cy=st.integers(0, 11),
       octant=st.integers(0, 7), jitter_deg=st.sampled_from([0.0, 0.0, 1.0, -1.0, 17.0]))
def test_no_ray_passes_a_sealing_cell(cells, cx, cy, octant, jitter_deg):
    """From cell centres at multiples of 45° (and off them), the caster stops where a thin
    supersampled beam (no corner rule, independent code) is stopped: no ray gets past a cell
    it should have been stopped by, and none stops short."""
    rows, cols = cells.shape
    ox, oy = cx % cols + 0.5, cy % rows + 0.5
    a = math.radians(45.0 * octant + jitter_deg)
    dx, dy = math.cos(a), math.sin(a)
    max_t = 30.0
    width = 1e-6
    assume(_vertex_gap(ox, oy, dx, dy, rows, cols, max_t) > 10 * width)
    hit, t_in, t_out = cast_ray(cells, ox, oy, dx, dy, max_t)
    want = cast_beam_supersampled(cells, ox, oy, dx, dy, max_t, width=width)
    ref = cast_ray_reference(cells, ox, oy, dx, dy, max_t)
    if want == math.inf:
        assert hit == -1 and ref[0] == -1
        return
    assert math.isfinite(t_in), "the ray got past a sealing cell"
    assert hit >= 0 and cells.flat[hit] == 1
    assert t_in == pytest.approx(want, abs=10 * width)
    assert t_in == pytest.approx(ref[1], abs=1e-9)
    assert t_out >= t_in


def test_corners_grazed_on_both_sides_stop_the_ray():
    """A 45° ray touching a wall corner on its left and, later, one on its right: a beam of any
    width is stopped at the second (found by the property test above)."""
    cells = np.full((5, 12), -1, np.int8)
    cells[3, 6] = cells[4, 9] = 1
    ox, oy, d = 4.5, 0.5, math.sqrt(0.5)
    hit, t_in, t_out = cast_ray(cells, ox, oy, d, d, 30.0)
    want = cast_beam_supersampled(cells, ox, oy, d, d, 30.0, width=1e-6)
    assert hit == 4 * 12 + 9 and t_in == pytest.approx(want, abs=1e-5) and t_out == t_in
    assert cast_ray_reference(cells, ox, oy, d, d, 30.0)[0] == hit
    cells[4, 9] = -1  # one side only: the ray passes
    assert cast_ray(cells, ox, oy, d, d, 30.0)[0] == -1


def test_batch_matches_single():
    rng = np.random.default_rng(3)
    cells = rng.choice(np.array([-1, 0, 0, 1], np.int8), size=(20, 30))
    n = 500
    ox, oy = rng.uniform(-2, 32, n), rng.uniform(-2, 22, n)
    a = rng.uniform(-np.pi, np.pi, n)
    hit, t_in, t_out = cast_rays(cells, ox, oy, np.cos(a), np.sin(a), 15.0)
    for i in range(n):
        assert (hit[i], t_in[i], t_out[i]) == cast_ray(cells, ox[i], oy[i], math.cos(a[i]),
                                                       math.sin(a[i]), 15.0)


def test_working_ranges_drop_corner_hits():
    """Ideal scans use the midpoint range; a beam stopped at a sealed corner has no point inside
    its hit cell and is returned as no return (it still does not leak)."""
    from lmplace.maps.raycast import working_ranges

    cells = _diagonal_wall(10)
    ox, oy, dx, dy = _wall_rays(cells, 45.0)
    n = len(ox)
    hit, t_in, t_out = cast_rays(cells, ox, oy, np.full(n, dx), np.full(n, dy), 1e3)
    ranges, ids = working_ranges(hit, t_in, t_out, 0.5)
    corner = t_out == t_in
    assert corner.any() and (~corner).any()
    assert (ids[corner] == -1).all() and np.isinf(ranges[corner]).all()
    np.testing.assert_allclose(ranges[~corner], 0.25 * (t_in + t_out)[~corner])
    assert (ids[~corner] == hit[~corner]).all()
