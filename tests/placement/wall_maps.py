"""Small native-resolution rooms for mount-point, export and sheet tests."""

from __future__ import annotations

import numpy as np

from lmplace.maps.grid import OCCUPIED, OccupancyGrid, OccupancyGridMap
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.types import Raster

NATIVE = 0.1  # 5 native pixels per 0.5 m working cell


def room_grid(width_px: int = 40, height_px: int = 30, *, blobs=(), wall_px: int = 2,
              yaw: float = 0.0, origin=(-1.0, 2.0)) -> OccupancyGrid:
    """A closed room with walls ``wall_px`` thick and occupied pixels at ``blobs``."""
    cells = np.zeros((height_px, width_px), dtype=np.int8)
    cells[:wall_px, :] = cells[-wall_px:, :] = OCCUPIED
    cells[:, :wall_px] = cells[:, -wall_px:] = OCCUPIED
    for r, c in blobs:
        cells[r, c] = OCCUPIED
    return OccupancyGrid(cells, Raster(origin[0], origin[1], yaw, NATIVE, height_px, width_px))


def room(width_px: int = 40, height_px: int = 30, **kwargs) -> OccupancyGridMap:
    return OccupancyGridMap(room_grid(width_px, height_px, **kwargs), working_resolution_m=0.5)


def sensor() -> LikelihoodFieldSensor:
    return LikelihoodFieldSensor(n_beams=37, max_range_m=5.0)
