"""Exact grid traversal (Amanatides-Woo) against brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lmplace.sensing.raycast import cast_ray, cast_ray_reference, cast_rays, march_ray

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
        assert got[2] > got[1]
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
    # a corner touch is not a hit: the ray passes exactly between (1, 2) and (2, 1)
    cells = np.zeros((4, 4), np.int8)
    cells[1, 2] = 1
    assert cast_ray(cells, 0.5, 0.5, c, s, 20.0)[0] == -1
    cells[3, 3] = 1
    assert cast_ray(cells, 0.5, 0.5, c, s, 20.0)[0] == 15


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
