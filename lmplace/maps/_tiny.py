"""The tiny room of the contract checks and fixtures (:func:`lmplace.testing.make_tiny_grid`)."""

from __future__ import annotations

import numpy as np

from lmplace.maps.grid import FREE, OCCUPIED, OccupancyGrid
from lmplace.types import Raster


def tiny_room() -> OccupancyGrid:
    """A 6 x 4 m room at 0.05 m with a wall stub and a pillar (so places differ), walls 0.1 m.

    Origin (0, 0), yaw 0; at the working resolution 0.5 m it has about 60 free cells.
    """
    res, rows, cols = 0.05, 80, 120
    cells = np.full((rows, cols), FREE, np.int8)
    cells[:2, :] = cells[-2:, :] = OCCUPIED
    cells[:, :2] = cells[:, -2:] = OCCUPIED
    cells[:40, 70:72] = OCCUPIED  # wall stub from the bottom wall
    cells[55:61, 25:31] = OCCUPIED  # pillar
    return OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, res, rows, cols))
