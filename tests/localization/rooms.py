"""Small hand-made maps for the localization tests (symmetric and asymmetric rooms)."""

from __future__ import annotations

import numpy as np

from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.types import Raster

RES = 0.1
ROWS, COLS = 40, 70  # 4 m x 7 m, walls 0.5 m thick, free interior [0.5, 6.5] x [0.5, 3.5]
CENTRE = np.array([3.5, 2.0])


def room_cells(asymmetric: bool) -> np.ndarray:
    cells = np.ones((ROWS, COLS), dtype=np.int8)
    cells[5:35, 5:65] = 0
    if asymmetric:
        cells[5:15, 45:55] = 1  # a 1 m x 1 m box near the lower right corner
        cells[25:35, 12:15] = 1  # and a short wall stub on the upper left
    return cells


def make_room(asymmetric: bool) -> OccupancyGridMap:
    raster = Raster(0.0, 0.0, 0.0, RES, ROWS, COLS)
    return OccupancyGridMap(OccupancyGrid(room_cells(asymmetric), raster), 0.5)


def mirror(pose: np.ndarray) -> np.ndarray:
    """The pose related by the room's 180° symmetry about its centre."""
    p = np.asarray(pose, dtype=float)
    out = p.copy()
    out[..., :2] = 2 * CENTRE - p[..., :2]
    out[..., 2] = (p[..., 2] + 2 * np.pi) % (2 * np.pi) - np.pi
    return out


#: Working cell on the left wall at y in [2.0, 2.5] (row 4, col 0 of the 8 x 14 working grid).
LEFT_WALL_SITE = 4 * 14 + 0
