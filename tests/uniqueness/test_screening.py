"""Every screening scheme keeps exactly the pairs that pair-by-pair screening keeps."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, odd_room

from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.synthetic import make_environment
from lmplace.uniqueness import ENGINES, build_problem, fast
from lmplace.uniqueness import _kernels as K


def _same_pairs(a, b):
    assert np.array_equal(a._row_ptr, b._row_ptr)
    assert np.array_equal(a._st[11], b._st[11])  # x~ of every surviving pair
    assert np.array_equal(a._base.rel, b._base.rel)


@pytest.mark.parametrize("screening", ["quadtree", "tiles"])
@pytest.mark.parametrize("tau", [1e-12, 1e-3])
def test_block_screening_equals_pairs(small_map, small_sensor, tau, screening):
    problem = build_problem(small_map, small_sensor)
    blocks = ENGINES["fast"](problem, tau=tau, screening=screening)
    pairs = ENGINES["fast"](problem, tau=tau, screening="pairs")
    _same_pairs(blocks, pairs)
    np.testing.assert_array_equal(blocks.evaluate(()).log_un, pairs.evaluate(()).log_un)


@pytest.mark.parametrize(("kind", "max_block_m"),
                         [("office", 0.0), ("irregular", 2.0), ("office-tiled-2", 1e9)])
def test_quadtree_equals_pairs_on_synthetic_maps(small_sensor, kind, max_block_m,
                                                 monkeypatch):
    # 1e9: every level of the quadtree is bounded (the root's blocks span the whole raster)
    monkeypatch.setattr(fast, "QUADTREE_MAX_BLOCK_M", max_block_m)
    problem = build_problem(OccupancyGridMap(make_environment(kind), 0.5), small_sensor)
    _same_pairs(ENGINES["fast"](problem, screening="quadtree"),
                ENGINES["fast"](problem, screening="pairs"))


def test_quadtree_equals_pairs_rotated_raster_and_eight_headings(small_sensor, monkeypatch):
    monkeypatch.setattr(fast, "QUADTREE_MAX_BLOCK_M", 1e9)
    m = grid_map(odd_room(), origin=(1.3, -0.7), yaw=0.4)
    problem = build_problem(m, small_sensor, n_theta=8)
    _same_pairs(ENGINES["fast"](problem, screening="quadtree"),
                ENGINES["fast"](problem, screening="pairs"))


def test_quadtree_blocks_are_nested_ranges():
    rng = np.random.default_rng(3)
    cols_p = 37
    cells = rng.choice(30 * cols_p, size=200, replace=False)
    heading = np.repeat(np.arange(2), 100)
    tree, n_levels = K.state_quadtree(heading, cells, 2, cols_p)
    roots, level, lo, hi, anchor, key, child_lo, child_hi, states, code = tree
    assert sorted(states) == list(range(200))
    for b in range(len(level)):
        members = states[lo[b]:hi[b]]
        assert len(set(heading[members])) == 1
        r, c = np.divmod(cells[members], cols_p)
        ar, ac = divmod(int(anchor[b]), cols_p)
        side = 1 << int(level[b])
        assert np.all((r >= ar) & (r < ar + side) & (c >= ac) & (c < ac + side))
        if level[b]:
            kids = range(child_lo[b], child_hi[b])
            assert lo[child_lo[b]] == lo[b] and hi[child_hi[b] - 1] == hi[b]
            assert all(level[k] == level[b] - 1 for k in kids)
    assert all(lo[r] == 100 * j and hi[r] == 100 * (j + 1) for j, r in enumerate(roots))


def test_unknown_screening_is_refused(small_map, small_sensor):
    with pytest.raises(ValueError, match="screening"):
        ENGINES["fast"](build_problem(small_map, small_sensor), screening="blocks")
