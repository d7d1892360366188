"""The occupancy grid value: int8 cells placed in the map frame (docs/design.md, section 3).

``OCCUPIED = 1``, ``FREE = 0``, ``UNKNOWN = -1``; row 0 at the bottom, y up. The map model that
answers geometry queries on it is :class:`lmplace.maps.grid.OccupancyGridMap`; the ROS
map_server reader and writer (:mod:`lmplace.maps.ros`) build and read this value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmplace.maps.resample import resample_cells
from lmplace.types import Raster

__all__ = ["OCCUPIED", "FREE", "UNKNOWN", "OccupancyGrid"]

OCCUPIED, FREE, UNKNOWN = 1, 0, -1


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2-D occupancy grid in the map frame.

    Parameters
    ----------
    cells : array_like of int, shape (rows, cols)
        ``1`` occupied, ``0`` free, ``-1`` unknown; row 0 is the bottom row (y up). Stored as a
        read-only int8 array.
    raster : Raster
        Placement of the cells in the map frame; ``raster.shape`` must equal ``cells.shape``.

    Two grids are equal when their cells and rasters are equal.
    """

    cells: np.ndarray
    raster: Raster

    def __post_init__(self):
        if not isinstance(self.raster, Raster):
            raise ValueError(f"raster must be a Raster, got {type(self.raster).__name__}")
        cells = np.asarray(self.cells)
        if cells.ndim != 2:
            raise ValueError(f"cells must be 2-D, got shape {cells.shape}")
        if cells.shape != self.raster.shape:
            raise ValueError(f"cells shape {cells.shape} != raster shape {self.raster.shape}")
        if cells.dtype != np.int8:
            if not np.issubdtype(cells.dtype, np.integer):
                raise ValueError(f"cells must be integers in {{-1, 0, 1}}, got {cells.dtype}")
            if cells.size and (cells.min() < -1 or cells.max() > 1):
                raise ValueError("cells must be in {-1, 0, 1}")
            cells = cells.astype(np.int8)
        elif cells.size and (cells.min() < -1 or cells.max() > 1):
            raise ValueError("cells must be in {-1, 0, 1}")
        cells = np.ascontiguousarray(cells).copy()
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, OccupancyGrid):
            return NotImplemented
        return self.raster == other.raster and np.array_equal(self.cells, other.cells)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        r = self.raster
        return (f"OccupancyGrid({r.rows}x{r.cols} @ {r.resolution_m} m, origin=({r.origin_x_m}, "
                f"{r.origin_y_m}, {r.yaw_rad}), occupied={int(self.occupied.sum())}, "
                f"free={int(self.free.sum())})")

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape

    @property
    def resolution_m(self) -> float:
        return self.raster.resolution_m

    @property
    def occupied(self) -> np.ndarray:
        """Bool ``(rows, cols)``: occupied cells."""
        return self.cells == OCCUPIED

    @property
    def free(self) -> np.ndarray:
        """Bool ``(rows, cols)``: free cells."""
        return self.cells == FREE

    @property
    def unknown(self) -> np.ndarray:
        """Bool ``(rows, cols)``: unknown cells."""
        return self.cells == UNKNOWN

    def resample(self, resolution_m: float) -> OccupancyGrid:
        """The grid at ``resolution_m`` by the rule of docs/design.md, section 3.

        Occupied if any source cell (assigned by its centre) is occupied, else free if at least
        half the source cells are free, else unknown. Same origin and yaw; ``ceil`` rows and
        columns, so edge cells may be partial. See :mod:`lmplace.maps.resample`.
        """
        resolution_m = float(resolution_m)
        if not (resolution_m > 0 and np.isfinite(resolution_m)):
            raise ValueError(f"resolution_m must be > 0, got {resolution_m}")
        r = self.raster
        if resolution_m == r.resolution_m:
            return self
        cells = resample_cells(self.cells, r.resolution_m, resolution_m)
        raster = Raster(r.origin_x_m, r.origin_y_m, r.yaw_rad, resolution_m, *cells.shape)
        return OccupancyGrid(cells, raster)
