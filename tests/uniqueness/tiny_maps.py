"""Tiny maps (a few metres across) for the uniqueness tests."""

from __future__ import annotations

import numpy as np

from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.types import Raster


def grid_map(cells, *, res: float = 0.5, origin=(0.0, 0.0), yaw: float = 0.0):
    """An OccupancyGridMap whose native grid is ``cells`` at ``res`` (working = native)."""
    cells = np.asarray(cells, dtype=np.int8)
    raster = Raster(origin[0], origin[1], yaw, res, *cells.shape)
    return OccupancyGridMap(OccupancyGrid(cells, raster), res)


def room(rows: int, cols: int) -> np.ndarray:
    """Free rectangle with a one-cell wall around it."""
    c = np.zeros((rows, cols), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    return c


def symmetric_room() -> np.ndarray:
    """8 x 12 cells, mirror-symmetric about the vertical axis, with two pillars."""
    c = room(8, 12)
    c[3:5, 3] = 1
    c[3:5, 8] = 1
    return c


def odd_room() -> np.ndarray:
    """7 x 11 cells with an L-shaped obstacle and a notch: little symmetry."""
    c = room(7, 11)
    c[2:4, 6] = 1
    c[3, 4:6] = 1
    c[0, 3] = 0
    c[-1, 2:4] = -1
    c[5, 1] = 1
    return c


