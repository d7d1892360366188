"""Tiny maps for placement tests (a few metres across, so literal Algorithm 1 stays cheap)."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.types import Raster


def grid_from_rows(rows: list[str], resolution_m: float = 0.5) -> OccupancyGrid:
    """ASCII art, top row first: '#' occupied, '.' free, ' ' unknown."""
    code = {"#": 1, ".": 0, " ": -1}
    cells = np.array([[code[c] for c in row] for row in reversed(rows)], dtype=np.int8)
    return OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, resolution_m, *cells.shape))


#: Two identical rooms joined by a door: ambiguous until a landmark breaks the symmetry.
TWIN_ROOMS = [
    "###########",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
]

#: An L-shaped room with a pillar: partly unique.
L_ROOM = [
    "#########",
    "#.......#",
    "#..#....#",
    "#.......#",
    "#...#####",
    "#...#    ",
    "#####    ",
]

#: A featureless corridor: every state looks alike.
CORRIDOR = [
    "##############",
    "#............#",
    "#............#",
    "##############",
]


@pytest.fixture(params=["twin", "l_room", "corridor"])
def small_map(request) -> OccupancyGridMap:
    rows = {"twin": TWIN_ROOMS, "l_room": L_ROOM, "corridor": CORRIDOR}[request.param]
    return OccupancyGridMap(grid_from_rows(rows), working_resolution_m=0.5)


@pytest.fixture
def small_sensor():
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    return LikelihoodFieldSensor(n_beams=21, max_range_m=6.0)


@pytest.fixture
def twin_map() -> OccupancyGridMap:
    return OccupancyGridMap(grid_from_rows(TWIN_ROOMS), working_resolution_m=0.5)
