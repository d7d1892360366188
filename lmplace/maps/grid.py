"""Occupancy grids and the occupancy-grid map model (docs/design.md, sections 3 and 5).

:class:`OccupancyGrid` is a value: int8 cells (``OCCUPIED = 1``, ``FREE = 0``, ``UNKNOWN = -1``,
row 0 at the bottom, y up) placed in the map frame by a :class:`~lmplace.types.Raster`.

:class:`OccupancyGridMap` implements :class:`~lmplace.interfaces.MapModel` on a native grid and
its working grid (resampled to ``working_resolution_m``, same origin and yaw). Conventions:

- *Sites* are occupied working cells; a site id is the working cell's flat id
  (``row * cols + col`` of :attr:`OccupancyGridMap.working`'s raster).
- ``raycast(working=True)`` traverses the working grid; the range is the midpoint of the ray's
  segment inside the hit cell, so the endpoint lies strictly inside its hit cell (the obstacle
  distance there is 0 at the true pose); a ray stopped at a sealed corner between two wall cells
  returns no hit (:func:`lmplace.maps.raycast.working_ranges`). It may exceed
  ``max_range_m`` by up to half a cell diagonal; a cell is hit when the ray *enters* it within
  ``max_range_m``.
- ``raycast(working=False)`` traverses the native grid; the range is the distance to the hit
  native cell's entry point and the hit id is the working cell holding the hit native cell
  (by its centre, as in resampling).
- Unknown cells are transparent; rays leaving the grid return no hit (``inf``, ``-1``).
- Distances are Euclidean between cell centres (``scipy.ndimage.distance_transform_edt`` with
  ``sampling = resolution``), 0 on obstacle cells; points off the raster get ``inf``.
"""

from __future__ import annotations

from os import PathLike
from typing import ClassVar

import numpy as np
from scipy import ndimage

from lmplace._recent import RecentValues
from lmplace.errors import InputError
from lmplace.interfaces import MapModel, check_ray_arguments
from lmplace.maps.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from lmplace.maps.raycast import cast_rays, working_ranges
from lmplace.maps.resample import source_to_target_index
from lmplace.types import DistanceGrid, FreeSpace, Sites

__all__ = ["OCCUPIED", "FREE", "UNKNOWN", "OccupancyGrid", "OccupancyGridMap", "rotate_xy",
           "yawed_grid"]


def rotate_xy(xy: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Map-frame points ``(..., 2)`` rotated by ``yaw_rad`` about the map origin."""
    p = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], -1)


def yawed_grid(grid: OccupancyGrid, yaw_rad: float) -> OccupancyGrid:
    """The same cells, the whole map turned by ``yaw_rad`` about the map origin.

    The origin ``(x, y, yaw)`` becomes ``(R(yaw_rad) (x, y), yaw + yaw_rad)``, so a point ``p``
    of ``grid`` is the point :func:`rotate_xy` ``(p, yaw_rad)`` of the copy and a heading ``h``
    is ``h + yaw_rad``: what a user's map whose origin has a yaw looks like (the same image
    with another ``origin``). Used to check that every output is invariant up to the transform.
    """
    from lmplace.types import Raster

    r = grid.raster
    ox, oy = rotate_xy([r.origin_x_m, r.origin_y_m], yaw_rad)
    yaw = float(np.arctan2(np.sin(r.yaw_rad + yaw_rad), np.cos(r.yaw_rad + yaw_rad)))
    return OccupancyGrid(grid.cells, Raster(float(ox), float(oy), yaw, r.resolution_m,
                                            r.rows, r.cols))


def _edt_m(obstacle: np.ndarray, resolution_m: float) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest ``obstacle`` cell centre; inf if none."""
    if not obstacle.any():
        return np.full(obstacle.shape, np.inf)
    return ndimage.distance_transform_edt(~obstacle, sampling=resolution_m)


#: Peak bytes per native cell of an :class:`OccupancyGridMap` with its distance rasters
#: (measured with tracemalloc: 9 for the model, 51 while a distance raster is computed).
MAP_BYTES_PER_CELL = 64


class OccupancyGridMap(MapModel):
    """:class:`~lmplace.interfaces.MapModel` on an occupancy grid (kind ``"occupancy-grid"``).

    Parameters
    ----------
    grid : OccupancyGrid
        The native grid (full fidelity; localization runs here).
    working_resolution_m : float, default 0.5
        Cell size of the working grid (placement, uniqueness), metres; at least the native
        resolution.
    source : str or path, optional
        Where the grid came from (for messages).

    Attributes
    ----------
    grid : OccupancyGrid
        Native grid.
    working : OccupancyGrid
        ``grid.resample(working_resolution_m)``.
    """

    kind: ClassVar[str] = "occupancy-grid"

    def __init__(self, grid: OccupancyGrid, working_resolution_m: float = 0.5, *,
                 source: str | PathLike | None = None):
        if not isinstance(grid, OccupancyGrid):
            raise ValueError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
        try:
            wres = float(working_resolution_m)
        except (TypeError, ValueError):
            raise InputError(f"expected a number > 0, got {working_resolution_m!r}",
                             source=source, field="working_resolution_m") from None
        if not (wres > 0 and np.isfinite(wres)):
            raise InputError(f"expected a number > 0, got {working_resolution_m!r}",
                             source=source, field="working_resolution_m")
        native = grid.raster.resolution_m
        if wres < native * (1 - 1e-9):
            raise InputError(f"must be at least the map's resolution {native} m, got {wres}",
                             source=source, field="working_resolution_m")
        from lmplace.resources import check_memory

        # native_to_working (int64) and the distance rasters with their transform's
        # temporaries: about 64 bytes per native cell at the peak (docs/reliability.md).
        check_memory(grid.raster.size * MAP_BYTES_PER_CELL, None,
                     f"the {grid.raster.cols}x{grid.raster.rows} map"
                     + (f" {source}" if source else ""),
                     shrink="use a smaller or coarser map (the native resolution sets the "
                            "size; crop or downsample the image)")
        self.grid = grid
        self.working_resolution_m = wres
        self.source = None if source is None else str(source)
        self.working = grid.resample(wres)
        if not self.working.free.any():
            raise InputError(f"the map has no free cell at the working resolution {wres} m",
                             source=source, field="working_resolution_m")
        r, wr = grid.raster, self.working.raster
        ri = source_to_target_index(r.rows, r.resolution_m, wres, wr.rows)
        ci = source_to_target_index(r.cols, r.resolution_m, wres, wr.cols)
        #: Working cell id holding each native cell, ``(rows, cols)``.
        self.native_to_working = ri[:, None] * wr.cols + ci[None, :]
        #: Thresholds that overrode the map file's (``from_yaml``), for messages.
        self.thresholds: dict[str, float] = {}
        self._dist: dict[bool, DistanceGrid] = {}
        self._lm_fields: RecentValues[np.ndarray] = RecentValues(8)

    @classmethod
    def from_yaml(cls, path: str | PathLike, working_resolution_m: float = 0.5, *,
                  occupied_thresh: float | None = None,
                  free_thresh: float | None = None) -> OccupancyGridMap:
        """Read a ROS map_server YAML + image (:func:`lmplace.maps.ros.read_ros_map`),
        ``occupied_thresh`` / ``free_thresh`` overriding the YAML's when given (kept in
        :attr:`thresholds` for messages)."""
        from lmplace.maps.ros import read_ros_map

        out = cls(read_ros_map(path, occupied_thresh=occupied_thresh, free_thresh=free_thresh),
                  working_resolution_m, source=path)
        out.thresholds = {k: v for k, v in (("occupied_thresh", occupied_thresh),
                                            ("free_thresh", free_thresh)) if v is not None}
        return out

    def __repr__(self) -> str:
        return (f"OccupancyGridMap(native={self.grid.shape} @ {self.grid.resolution_m} m, "
                f"working={self.working.shape} @ {self.working_resolution_m} m)")

    def _grid(self, working: bool) -> OccupancyGrid:
        return self.working if working else self.grid

    # -- MapModel ------------------------------------------------------------------------
    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.grid.raster.bounds()

    def raycast(self, origins: np.ndarray, angles: np.ndarray, max_range_m: float, *,
                working: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays; see the module docstring for the range and site-id conventions.

        ``origins`` ``(..., 2)`` and ``angles`` ``(...)`` broadcast against each other (the
        basic case is ``(R, 2)`` and ``(R,)``); the results have the broadcast shape.
        """
        origins, angles, max_range_m, shape = check_ray_arguments(origins, angles, max_range_m)
        grid = self._grid(working)
        r = grid.raster
        local = np.broadcast_to(r.to_local(origins) / r.resolution_m, (*shape, 2)).reshape(-1, 2)
        a = np.broadcast_to(angles - r.yaw_rad, shape).ravel()
        hit, t_in, t_out = cast_rays(grid.cells, np.ascontiguousarray(local[:, 0]),
                                     np.ascontiguousarray(local[:, 1]), np.cos(a), np.sin(a),
                                     max_range_m / r.resolution_m)
        if working:
            ranges, ids = working_ranges(hit, t_in, t_out, r.resolution_m)
        else:
            found = hit >= 0
            ranges = np.where(found, t_in * r.resolution_m, np.inf)
            ids = np.where(found, self.native_to_working.ravel()[np.maximum(hit, 0)], -1)
        return ranges.reshape(shape), ids.astype(np.int64).reshape(shape)

    def distance_grid(self, *, working: bool = False) -> DistanceGrid:
        """Distance to the nearest occupied cell, metres, per cell of the chosen grid."""
        if working not in self._dist:
            grid = self._grid(working)
            d = _edt_m(grid.occupied, grid.resolution_m)
            d.setflags(write=False)
            self._dist[working] = DistanceGrid(grid.raster, d)
        return self._dist[working]

    def obstacle_distance(self, points: np.ndarray, *, working: bool = False) -> np.ndarray:
        """Distance ``(P,)`` from each point's cell to the nearest obstacle (inf off the grid)."""
        dg = self.distance_grid(working=working)
        return dg.raster.sample(dg.obstacle_m, points)

    def _check_sites(self, landmark_ids) -> np.ndarray:
        ids = np.unique(np.asarray(landmark_ids, dtype=np.int64).ravel())
        wocc = self.working.occupied.ravel()
        if len(ids) and (ids.min() < 0 or ids.max() >= len(wocc) or not wocc[ids].all()):
            bad = [int(i) for i in ids if not (0 <= i < len(wocc)) or not wocc[i]][:5]
            raise ValueError(f"landmark ids {bad} are not sites (occupied working cells)")
        return ids

    def landmark_distance_grid(self, landmark_ids: np.ndarray, *,
                               working: bool = False) -> np.ndarray:
        """Distance (m) per cell to the nearest landmark cell (inf without landmarks).

        Landmark cells are the landmark working cells (``working=True``) or the occupied native
        cells inside them (``working=False``).
        """
        ids = self._check_sites(landmark_ids)

        def field() -> np.ndarray:
            if working:
                mask = np.zeros(self.working.raster.size, bool)
                mask[ids] = True
                mask = mask.reshape(self.working.shape)
            else:
                mask = np.isin(self.native_to_working, ids) & self.grid.occupied
            d = _edt_m(mask, self._grid(working).resolution_m)
            d.setflags(write=False)
            return d

        return self._lm_fields.get((bool(working), tuple(int(i) for i in ids)), field)

    def landmark_distance(self, points: np.ndarray, landmark_ids: np.ndarray, *,
                          working: bool = False) -> np.ndarray:
        """Distance ``(P,)`` to the nearest landmark cell (inf with no landmarks or off grid)."""
        field = self.landmark_distance_grid(landmark_ids, working=working)
        return self._grid(working).raster.sample(field, points)

    def candidates(self) -> Sites:
        """All occupied working cells: ids (flat working ids) and centres."""
        ids = np.flatnonzero(self.working.occupied.ravel())
        return Sites(ids, self.working.raster.centres(ids))

    def free_space(self) -> FreeSpace:
        """Centres and ids of the free working cells (in id order)."""
        ids = np.flatnonzero(self.working.free.ravel())
        return FreeSpace(self.working.raster.centres(ids), ids)

    def is_free(self, points: np.ndarray) -> np.ndarray:
        """Bool ``(P,)``: the native cell holding each point is free (off the grid: False)."""
        row, col, inside = self.grid.raster.cell_of(np.asarray(points, dtype=np.float64))
        out = np.zeros(inside.shape, bool)
        out[inside] = self.grid.cells[row[inside], col[inside]] == FREE
        return out

    def site_cells(self, site_ids: np.ndarray) -> np.ndarray:
        """Flat ids in ``distance_grid(working=True).raster``: the site ids themselves."""
        return np.asarray(site_ids, dtype=np.int64)

    # -- summaries -----------------------------------------------------------------------
    def summary(self, n_theta: int = 4) -> dict[str, object]:
        """Counts for ``lmplace maps show``: sizes, free cells, states and sites."""
        g, w = self.grid, self.working
        n_free = int(w.free.sum())
        return {
            "source": self.source,
            "native_shape": g.shape,
            "native_resolution_m": g.resolution_m,
            "native_occupied": int(g.occupied.sum()),
            "native_free": int(g.free.sum()),
            "native_unknown": int(g.unknown.sum()),
            "working_shape": w.shape,
            "working_resolution_m": w.resolution_m,
            "working_free": n_free,
            "working_occupied": int(w.occupied.sum()),
            "working_unknown": int(w.unknown.sum()),
            "n_theta": int(n_theta),
            "states": n_free * int(n_theta),
            "sites": int(w.occupied.sum()),
            "origin": (g.raster.origin_x_m, g.raster.origin_y_m, g.raster.yaw_rad),
            "bounds": self.bounds,
        }

