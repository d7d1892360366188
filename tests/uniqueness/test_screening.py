"""Block screening keeps exactly the pairs that pair-by-pair screening keeps."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.synthetic import make_environment
from lmplace.uniqueness import ENGINES, build_problem


@pytest.mark.parametrize("tau", [1e-12, 1e-3])
def test_tiles_equal_pairs(small_map, small_sensor, tau):
    problem = build_problem(small_map, small_sensor)
    tiles = ENGINES["fast"](problem, tau=tau, screening="tiles")
    pairs = ENGINES["fast"](problem, tau=tau, screening="pairs")
    assert np.array_equal(tiles._row_ptr, pairs._row_ptr)
    assert np.array_equal(tiles._st[11], pairs._st[11])  # x~ of every surviving pair
    assert np.array_equal(tiles._base.rel, pairs._base.rel)
    np.testing.assert_array_equal(tiles.evaluate(()).log_un, pairs.evaluate(()).log_un)


def test_tiles_equal_pairs_on_the_office(small_sensor):
    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    tiles = ENGINES["fast"](problem, screening="tiles")
    pairs = ENGINES["fast"](problem, screening="pairs")
    assert np.array_equal(tiles._st[11], pairs._st[11])
    assert np.array_equal(tiles._base.rel, pairs._base.rel)


def test_unknown_screening_is_refused(small_map, small_sensor):
    with pytest.raises(ValueError, match="screening"):
        ENGINES["fast"](build_problem(small_map, small_sensor), screening="blocks")
