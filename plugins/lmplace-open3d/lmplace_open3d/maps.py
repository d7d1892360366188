"""Open3D point-cloud and triangle-mesh maps (map kinds ``open3d-points``, ``open3d-mesh``).

Both kinds reduce the 3-D geometry to the *sensor plane* (``z = slice_height_m``) and then
share one implementation of :class:`lmplace.interfaces.MapModel` (:class:`PlanarMap`):

*Obstacles.* ``open3d-points``: the points of the cloud within ``slice_thickness_m / 2`` of the
slice height, projected to the plane and voxel-downsampled on the fine raster, each standing
for a disc of radius ``surface_radius_m``. ``open3d-mesh``: the mesh's cross-section, a set of
segments.

*Rasters.* A working raster (cells of ``working_resolution_m``, edges on
``anchor_xy_m + k * working_resolution_m``, one spare cell around the geometry) and a fine
raster (``resolution_m``, an exact divisor of the working resolution, same origin).

*Sites.* A site is a working cell holding surface (points of the slice; samples of the
cross-section, nudged a hair into the solid side); its id is the cell's flat id
``row * cols + col`` and its position the centroid of that surface (a voxel downsample at the
working resolution). ``site_cells(ids) == ids``.

*Ray casting* uses ``open3d.t.geometry.RaycastingScene`` on vertical geometry: an octagonal
prism around every point (inscribed radius ``surface_radius_m``), or a vertical quad over every
cross-section segment; rays run at z = 0. ``working=False`` returns the hit distance itself and
the site holding the hit (a ray starting inside an obstacle returns 0). ``working=True`` follows
docs/design.md, section 3 by default (``working_rays="raster"``): exact grid traversal
(Amanatides-Woo) of the site cells, range = midpoint of the ray's segment inside the hit cell,
exactly as :class:`lmplace.maps.grid.OccupancyGridMap` does, so the ideal endpoint lies inside
its hit cell and scores d = 0 at the true pose. ``working_rays="geometry"`` casts against the
geometry instead and keeps the hit site, moving the range into the ray's segment inside that
site's cell (unchanged when already inside); a ray that never passes through its hit site's cell
(a disc spilling over a cell edge) falls back to the traversal.

*Distances.* Working: between cell centres to the nearest site cell centre (docs/design.md,
section 3), from Open3D's KD-tree over the site centres. Full fidelity: the exact planar
distance to the obstacles (points: KD-tree distance to the nearest point minus
``surface_radius_m``, at least 0; mesh: ``RaycastingScene.compute_distance`` to the vertical
quads); the fine raster holds it at fine cell centres, 0 in cells that hold surface.

*Free space.* Working cells that hold no surface, whose centre is at least ``clearance_m`` from
the obstacles, that are not inside a solid (meshes with a closed cross-section: odd crossing
number of a ray), and that are reachable (4-connected flood fill) from ``start_xy_m`` when given,
else that are enclosed (not connected to the raster's border, i.e. to the outside).

See ``plugins/lmplace-open3d/README.md`` for the limits of each rule.
"""

from __future__ import annotations

import math
from os import PathLike
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy import ndimage

from lmplace._recent import RecentValues
from lmplace.errors import InputError
from lmplace.interfaces import MapModel, check_ray_arguments
from lmplace.types import DistanceGrid, FreeSpace, Sites
from lmplace_open3d._o3d import open3d
from lmplace_open3d.geometry import (
    PRISM_SIDES,
    PlanarKDTree,
    PlanarScene,
    cells_in,
    cross_section,
    make_rasters,
    prism_mesh,
    sample_segments,
    segment_in_cell,
    slab_mesh,
    slice_points,
)

__all__ = ["PlanarMap", "PointCloudMap", "MeshMap", "POINT_FORMATS", "MESH_FORMATS",
           "load_points", "load_mesh"]

POINT_FORMATS = (".pcd", ".ply", ".xyz", ".xyzn", ".xyzrgb", ".pts")
MESH_FORMATS = (".ply", ".obj", ".stl", ".off", ".gltf", ".glb")
WORKING_RAYS = ("geometry", "raster")

#: Fine cells per working cell are kept within these bounds when ``resolution_m`` is derived.
_MAX_FINE_FACTOR = 20


# -- option checks --------------------------------------------------------------------------
def _number(value, field: str, source, *, minimum: float = 0.0, strict: bool = True,
            allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = math.isfinite(v) and (v > minimum if strict else v >= minimum)
    if not ok:
        op = ">" if strict else ">="
        raise InputError(f"expected a number {op} {minimum:g}, got {value!r}", source=source,
                         field=field)
    return v


def _pair(value, field: str, source) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"expected two numbers (x, y) in metres, got {value!r}", source=source,
                         field=field) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"expected finite numbers, got {value!r}", source=source, field=field)
    return (x, y)


def _fine_factor(working_m: float, resolution_m: float | None, default_m: float,
                 source) -> int:
    if resolution_m is None:
        res = min(max(default_m, working_m / _MAX_FINE_FACTOR), working_m)
    else:
        res = resolution_m
        if res > working_m * (1 + 1e-9):
            raise InputError(f"must be at most working_resolution_m = {working_m:g}, got "
                             f"{res:g}", source=source, field="resolution_m")
    return max(1, int(round(working_m / res)))


class PlanarMap(MapModel):
    """The sensor-plane map both Open3D kinds share (see the module docstring).

    Subclasses build the obstacle geometry and call :meth:`_setup`; they implement
    :meth:`_hit_sites` and :meth:`_exact_distance`.
    """

    kind: ClassVar[str] = ""
    _surface_radius_m: float = 0.0
    _solid_parity: bool = False
    #: Obstacles are closed solids (prisms; closed mesh sections): a ray whose first hit is a
    #: back face starts inside one.
    _closed_obstacles: bool = False

    # -- construction ----------------------------------------------------------------------
    def _setup(self, *, surface_xy: np.ndarray, site_xy: np.ndarray, geometry_xy: np.ndarray,
               scene: PlanarScene | None, working_resolution_m: float, fine_factor: int,
               anchor_xy_m: tuple[float, float], clearance_m: float,
               start_xy_m: tuple[float, float] | None, working_rays: str, source) -> None:
        """Rasters, sites, the working distance raster and free space.

        ``surface_xy`` are the fine surface points (landmark distances), ``site_xy`` the same
        points as assigned to cells (mesh samples nudged into the solid), ``geometry_xy`` every
        point the rasters must cover.
        """
        if working_rays not in WORKING_RAYS:
            raise InputError(f"expected one of {', '.join(WORKING_RAYS)}, got {working_rays!r}",
                             source=source, field="working_rays")
        self.source = None if source is None else str(source)
        self.working_resolution_m = float(working_resolution_m)
        self.working_rays = working_rays
        self.clearance_m = float(clearance_m)
        self.start_xy_m = start_xy_m
        self.anchor_xy_m = anchor_xy_m
        if start_xy_m is not None:  # the raster must hold the start point
            geometry_xy = np.vstack([geometry_xy, np.asarray(start_xy_m, float)[None]])
        self.working_raster, self.fine_raster = make_rasters(
            geometry_xy, self.working_resolution_m, fine_factor, anchor_xy_m)
        self.resolution_m = self.fine_raster.resolution_m
        rw = self.working_raster
        self._offset = np.array([rw.origin_x_m, rw.origin_y_m])
        if scene is None:
            raise AssertionError("a scene is required")
        self.scene = scene
        self.surface_xy = np.ascontiguousarray(surface_xy, dtype=np.float64)
        #: Working cell of every surface point ``(Q,)``.
        self.surface_cell = cells_in(rw, site_xy)
        if (self.surface_cell < 0).any():
            raise AssertionError("surface outside the working raster")
        self._surface_fine_cell = cells_in(self.fine_raster, site_xy)
        ids, inverse, counts = np.unique(self.surface_cell, return_inverse=True,
                                         return_counts=True)
        pos = np.zeros((len(ids), 2))
        np.add.at(pos, inverse, self.surface_xy)
        self.site_ids = ids.astype(np.int64)
        self.site_positions = pos / counts[:, None]
        self.site_mask = np.zeros(rw.size, bool)
        self.site_mask[self.site_ids] = True
        self.site_mask = self.site_mask.reshape(rw.shape)
        self._site_cells_int8 = np.ascontiguousarray(self.site_mask.astype(np.int8))
        self._kd_surface = PlanarKDTree(self.surface_xy, self._offset)
        self._dist: dict[bool, DistanceGrid] = {}
        self._lm_fields: RecentValues[np.ndarray] = RecentValues(8)
        self._lm_kd: dict[tuple[int, ...], PlanarKDTree] = {}
        self._fine_free: np.ndarray | None = None
        self.free_mask = self._free_region(source)
        self.stats: dict[str, Any] = {"fallback_rays": 0, "geometry_rays": 0}

    def _free_region(self, source) -> np.ndarray:
        rw = self.working_raster
        ok = ~self.site_mask
        centres = rw.centres(np.arange(rw.size))
        if self.clearance_m > 0:
            ok &= (self._exact_distance(centres) >= self.clearance_m).reshape(rw.shape)
        if self._solid_parity:
            ok &= ~self._inside_solid(centres).reshape(rw.shape)
        labels, n = ndimage.label(ok)
        if self.start_xy_m is not None:
            row, col, inside = rw.cell_of(np.asarray(self.start_xy_m, dtype=np.float64))
            if not inside or labels[row, col] == 0:
                raise InputError(f"{self.start_xy_m} is not in free space (outside the map, on "
                                 "an obstacle or closer than clearance_m)", source=source,
                                 field="start_xy_m")
            return labels == labels[row, col]
        border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0],
                                           labels[:, -1]]))
        region = ok & ~np.isin(labels, border)
        if not region.any():
            raise InputError("no enclosed free space: the obstacles do not close any region at "
                             "this working resolution; give start_xy_m (a free point to flood "
                             "fill from)", source=source, field="start_xy_m")
        return region

    def _inside_solid(self, points: np.ndarray) -> np.ndarray:
        """Odd crossing number of a ray towards +x through the cross-section (meshes).

        Exact, with the half-open rule (a segment counts when exactly one end point lies
        strictly above the ray's line), so shared end points are counted once; rows of equal
        y share one sorted list of crossings.
        """
        a, b = self.segments
        out = np.zeros(len(points), bool)
        ys, inverse = np.unique(points[:, 1], return_inverse=True)
        for j, y in enumerate(ys):
            crosses = (a[:, 1] > y) != (b[:, 1] > y)
            if not crosses.any():
                continue
            sa, sb = a[crosses], b[crosses]
            xs = np.sort(sa[:, 0] + (y - sa[:, 1]) * (sb[:, 0] - sa[:, 0]) /
                         (sb[:, 1] - sa[:, 1]))
            sel = inverse == j
            n_right = len(xs) - np.searchsorted(xs, points[sel, 0], side="right")
            out[sel] = n_right % 2 == 1
        return out

    # -- per kind --------------------------------------------------------------------------
    def _hit_sites(self, origins, angles, t, prim) -> np.ndarray:
        raise NotImplementedError

    def _exact_distance(self, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # -- MapModel ------------------------------------------------------------------------
    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.working_raster.bounds()

    def raycast(self, origins: np.ndarray, angles: np.ndarray, max_range_m: float, *,
                working: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays in the sensor plane (see the module docstring for the conventions).

        ``origins`` ``(..., 2)`` and ``angles`` ``(...)`` broadcast; results have the broadcast
        shape. ``hit_ids`` are site ids (``-1``: no hit within ``max_range_m``).
        """
        origins, angles, max_range_m, shape = check_ray_arguments(origins, angles, max_range_m)
        o = np.ascontiguousarray(np.broadcast_to(origins, (*shape, 2)).reshape(-1, 2))
        a = np.ascontiguousarray(np.broadcast_to(angles, shape).ravel())
        if working and self.working_rays == "raster":
            ranges, ids = self._raster_cast(o, a, max_range_m)
            return ranges.reshape(shape), ids.reshape(shape)
        t, prim, normals = self.scene.cast(o, a)
        if self._closed_obstacles:
            # a back face first: the origin is inside an obstacle, so the range is 0 (as a grid
            # ray starting inside an occupied cell)
            inside = (normals[:, 0] * np.cos(a) + normals[:, 1] * np.sin(a) > 0) & (prim >= 0)
            t[inside] = 0.0
        hit = np.isfinite(t) & (t <= max_range_m)
        ids = np.full(len(a), -1, np.int64)
        ranges = np.full(len(a), np.inf)
        if hit.any():
            ids[hit] = self._hit_sites(o[hit], a[hit], t[hit], prim[hit])
            ranges[hit] = t[hit]
        if working and hit.any():
            ranges, ids = self._working_ranges(o, a, ranges, ids, hit, max_range_m)
        return ranges.reshape(shape), ids.reshape(shape)

    #: Height of the sensor plane above the floor (metres), when the geometry says where the
    #: floor is (a mesh's or a 3-D cloud's lowest z); mount points are drawn at this height.
    sensor_height_m: float | None = None

    def surface_hits(self, origins: np.ndarray, angles: np.ndarray, max_range_m: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact hits of rays in the sensor plane, for mount points: ``(ranges (R,), site ids
        (R,), outward unit normals (R, 2))`` of the surface hit (``inf``, ``-1``, ``nan``
        without a hit within ``max_range_m``). Normals come from the geometry
        (:meth:`_surface_normals`), turned to face the ray's origin."""
        o = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).reshape(-1, 2))
        a = np.ascontiguousarray(np.asarray(angles, dtype=np.float64).ravel())
        t, prim, normals = self.scene.cast(o, a)
        hit = np.isfinite(t) & (t <= max_range_m) & (prim >= 0)
        ids = np.full(len(a), -1, np.int64)
        ranges = np.full(len(a), np.inf)
        out = np.full((len(a), 2), np.nan)
        if hit.any():
            ids[hit] = self._hit_sites(o[hit], a[hit], t[hit], prim[hit])
            ranges[hit] = t[hit]
            u = np.stack([np.cos(a[hit]), np.sin(a[hit])], -1)
            n = self._surface_normals(o[hit] + t[hit, None] * u, prim[hit], normals[hit])
            n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-12)[:, None]
            n *= np.where((n * u).sum(1) > 0, -1.0, 1.0)[:, None]  # towards the sensor
            out[hit] = n
        return ranges, ids, out

    def _surface_normals(self, points: np.ndarray, prim: np.ndarray,
                         normals: np.ndarray) -> np.ndarray:
        """Normals ``(R, 2)`` at hit points: the hit primitive's (a mesh's faces)."""
        return normals.copy()

    def _working_ranges(self, o, a, ranges, ids, hit, max_range_m):
        rw = self.working_raster
        w = self.working_resolution_m
        idx = np.flatnonzero(hit)
        t_in, t_out = segment_in_cell(rw, ids[idx], o[idx], a[idx])
        length = t_out - t_in
        delta = np.minimum(1e-4 * w, np.maximum(length, 0.0) / 4.0)
        r = np.clip(ranges[idx], t_in + delta, t_out - delta)
        ok = length > 1e-6 * w
        end = o[idx] + r[:, None] * np.stack([np.cos(a[idx]), np.sin(a[idx])], -1)
        ok &= cells_in(rw, end) == ids[idx]
        ranges = ranges.copy()
        ranges[idx[ok]] = r[ok]
        bad = idx[~ok]
        self.stats["geometry_rays"] += int(ok.sum())
        if len(bad):
            self.stats["fallback_rays"] += len(bad)
            rr, ii = self._raster_cast(o[bad], a[bad], max_range_m)
            ranges[bad] = rr
            ids = ids.copy()
            ids[bad] = ii
        return ranges, ids

    def _raster_cast(self, o: np.ndarray, a: np.ndarray, max_range_m: float):
        """Exact traversal of the site cells (the grid convention: midpoint in the hit cell)."""
        from lmplace.maps.raycast import cast_rays, working_ranges

        rw = self.working_raster
        local = rw.to_local(o) / rw.resolution_m
        ang = a - rw.yaw_rad
        hit, t_in, t_out = cast_rays(self._site_cells_int8, np.ascontiguousarray(local[:, 0]),
                                     np.ascontiguousarray(local[:, 1]), np.cos(ang), np.sin(ang),
                                     max_range_m / rw.resolution_m)
        return working_ranges(hit, t_in, t_out, rw.resolution_m)

    def distance_grid(self, *, working: bool = False) -> DistanceGrid:
        """Obstacle distance (m) per cell: between cell centres to the nearest site centre
        (working), or the exact distance from each fine cell's centre (0 where it holds
        surface)."""
        if working not in self._dist:
            if working:
                rw = self.working_raster
                kd = PlanarKDTree(rw.centres(self.site_ids), self._offset)
                d, _ = kd.query(rw.centres(np.arange(rw.size)))
                d = d.reshape(rw.shape)
                d[self.site_mask] = 0.0
                raster = rw
            else:
                raster = self.fine_raster
                d = self._exact_distance(raster.centres(np.arange(raster.size)))
                d[self._surface_fine_cell] = 0.0
                d = d.reshape(raster.shape)
            d.setflags(write=False)
            self._dist[working] = DistanceGrid(raster, d)
        return self._dist[working]

    def obstacle_distance(self, points: np.ndarray, *, working: bool = False) -> np.ndarray:
        """Working: the working raster's value at each point's cell (inf off the raster);
        else the exact planar distance to the obstacles."""
        points = np.asarray(points, dtype=np.float64)
        if working:
            dg = self.distance_grid(working=True)
            return dg.raster.sample(dg.obstacle_m, points)
        flat = points.reshape(-1, 2)
        return self._exact_distance(flat).reshape(points.shape[:-1])

    def _check_sites(self, landmark_ids) -> np.ndarray:
        ids = np.unique(np.asarray(landmark_ids, dtype=np.int64).ravel())
        mask = self.site_mask.ravel()
        if len(ids) and (ids.min() < 0 or ids.max() >= len(mask) or not mask[ids].all()):
            bad = [int(i) for i in ids if not (0 <= i < len(mask)) or not mask[i]][:5]
            raise ValueError(f"landmark ids {bad} are not sites of this {self.kind} map")
        return ids

    def _landmark_tree(self, ids: np.ndarray) -> PlanarKDTree:
        key = tuple(int(i) for i in ids)
        if key not in self._lm_kd:
            pick = np.isin(self.surface_cell, ids)
            if len(self._lm_kd) >= 8:
                self._lm_kd.pop(next(iter(self._lm_kd)))
            self._lm_kd[key] = PlanarKDTree(self.surface_xy[pick], self._offset)
        return self._lm_kd[key]

    def landmark_distance_grid(self, landmark_ids: np.ndarray, *,
                               working: bool = False) -> np.ndarray:
        """Distance (m) per cell of :meth:`distance_grid`'s raster to the nearest landmark.

        Working: between cell centres to the nearest landmark cell centre. Fine: from each fine
        cell centre to the surface inside the landmark cells (minus the surface radius), 0 in
        fine cells that hold it. ``inf`` everywhere without landmarks.
        """
        ids = self._check_sites(landmark_ids)

        def field() -> np.ndarray:
            raster = self.working_raster if working else self.fine_raster
            if len(ids) == 0:
                d = np.full(raster.shape, np.inf)
            elif working:
                kd = PlanarKDTree(raster.centres(ids), self._offset)
                d, _ = kd.query(raster.centres(np.arange(raster.size)))
                d[ids] = 0.0
                d = d.reshape(raster.shape)
            else:
                kd = self._landmark_tree(ids)
                d, _ = kd.query(raster.centres(np.arange(raster.size)))
                d = np.maximum(d - self._surface_radius_m, 0.0)
                d[self._surface_fine_cell[np.isin(self.surface_cell, ids)]] = 0.0
                d = d.reshape(raster.shape)
            d.setflags(write=False)
            return d

        return self._lm_fields.get((bool(working), tuple(int(i) for i in ids)), field)

    def landmark_distance(self, points: np.ndarray, landmark_ids: np.ndarray, *,
                          working: bool = False) -> np.ndarray:
        """Distance ``(P,)`` to the nearest landmark (inf without landmarks)."""
        points = np.asarray(points, dtype=np.float64)
        ids = self._check_sites(landmark_ids)
        if working:
            field = self.landmark_distance_grid(ids, working=True)
            return self.working_raster.sample(field, points)
        flat = points.reshape(-1, 2)
        d, _ = self._landmark_tree(ids).query(flat)
        return np.maximum(d - self._surface_radius_m, 0.0).reshape(points.shape[:-1])

    def candidates(self) -> Sites:
        """Every site: working cells holding surface, positioned at the surface centroid."""
        return Sites(self.site_ids.copy(), self.site_positions.copy())

    def free_space(self) -> FreeSpace:
        """Centres and ids of the free working cells (in id order)."""
        ids = np.flatnonzero(self.free_mask.ravel())
        return FreeSpace(self.working_raster.centres(ids), ids)

    def is_free(self, points: np.ndarray) -> np.ndarray:
        """Bool ``(P,)``: off every obstacle (exact distance > ``clearance_m``, > 0 without) and
        in the fine cells connected to the working free space."""
        points = np.asarray(points, dtype=np.float64)
        flat = points.reshape(-1, 2)
        region = self._fine_free_region()
        rf = self.fine_raster
        row, col, inside = rf.cell_of(flat)
        out = np.zeros(len(flat), bool)
        out[inside] = region[row[inside], col[inside]]
        if out.any():
            d = self._exact_distance(flat[out])
            out[out] = d > self.clearance_m if self.clearance_m > 0 else d > 0
        return out.reshape(points.shape[:-1])

    def _fine_free_region(self) -> np.ndarray:
        if self._fine_free is None:
            rf = self.fine_raster
            d = self.distance_grid(working=False).obstacle_m
            ok = d > self.clearance_m if self.clearance_m > 0 else d > 0
            k = int(round(self.working_resolution_m / rf.resolution_m))
            parent = np.kron(self.free_mask, np.ones((k, k), bool))
            labels, _ = ndimage.label(ok)
            keep = np.unique(labels[parent & ok])
            self._fine_free = np.isin(labels, keep[keep > 0])
        return self._fine_free

    def site_cells(self, site_ids: np.ndarray) -> np.ndarray:
        """Flat ids in ``distance_grid(working=True).raster``: the site ids themselves."""
        return np.asarray(site_ids, dtype=np.int64)

    def summary(self, n_theta: int = 4) -> dict[str, object]:
        """Counts for messages and ``maps show``-style reports."""
        n_free = int(self.free_mask.sum())
        return {
            "kind": self.kind, "source": self.source,
            "working_shape": self.working_raster.shape,
            "working_resolution_m": self.working_resolution_m,
            "fine_shape": self.fine_raster.shape, "resolution_m": self.resolution_m,
            "surface_points": len(self.surface_xy), "sites": len(self.site_ids),
            "working_free": n_free, "states": n_free * int(n_theta), "bounds": self.bounds,
        }


# -- point clouds ---------------------------------------------------------------------------
def _median_spacing(xy: np.ndarray) -> float:
    """Median distance of each point to its nearest other point (Open3D KD-tree)."""
    o3d = open3d()
    if len(xy) < 2:
        return math.inf
    p3 = np.zeros((len(xy), 3))
    p3[:, :2] = xy - xy.min(0)
    nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(p3))
    nns.knn_index()
    _, d2 = nns.knn_search(o3d.core.Tensor(p3), 2)
    d = np.sqrt(d2.numpy()[:, 1].astype(np.float64))
    d = d[d > 0]
    return float(np.median(d)) if len(d) else math.inf


def load_points(path: str | PathLike) -> np.ndarray:
    """Read a point cloud file (PCD, PLY, XYZ, ...) as ``(P, 3)`` float64 (finite points).

    Raises
    ------
    InputError
        Missing file, unsupported extension, or an empty / unreadable cloud.
    """
    o3d = open3d()
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", source=path, field="path")
    if p.suffix.lower() not in POINT_FORMATS:
        raise InputError(f"expected a point cloud file ({', '.join(POINT_FORMATS)}), got "
                         f"{p.suffix or 'no extension'!r}", source=path, field="format")
    cloud = o3d.io.read_point_cloud(str(p))
    xyz = np.asarray(cloud.points, dtype=np.float64)
    xyz = xyz[np.isfinite(xyz).all(1)] if len(xyz) else xyz.reshape(0, 3)
    if len(xyz) == 0:
        raise InputError("the file holds no points (empty or unreadable point cloud)",
                         source=path, field="points")
    return xyz


class PointCloudMap(PlanarMap):
    """Map of kind ``open3d-points``: a cloud of obstacle-surface points.

    Parameters
    ----------
    points : array_like, shape (P, 3) or (P, 2)
        Obstacle surface points, metres, map frame (a 2-D cloud lies in the sensor plane).
    working_resolution_m : float, default 0.5
        Working cell size (placement, uniqueness).
    resolution_m : float, optional
        Fine raster cell size; rounded so it divides the working resolution. Default: the
        cloud's median point spacing in the slice, within ``[working / 20, working]``.
    slice_height_m : float, optional
        Sensor height; default the middle of the cloud's z range (a flat cloud is used whole).
    slice_thickness_m : float, default 0.1
        Thickness of the slab of points kept around the slice height.
    surface_radius_m : float, optional
        Radius of the disc each point stands for (ray casting and full-fidelity distances);
        default ``0.75 * resolution_m``: closes the gaps of a lattice of that spacing, diagonal
        ones included (the slice is voxel-downsampled at ``resolution_m / 4`` first).
    clearance_m : float, default 0
        Free working cells must have their centre at least this far from the obstacles.
    start_xy_m : (float, float), optional
        Free space is what a 4-connected flood fill reaches from here; default: the enclosed
        free cells (not connected to the raster border).
    anchor_xy_m : (float, float), default (0, 0)
        Working cell edges lie on ``anchor + k * working_resolution_m``.
    working_rays : {"raster", "geometry"}
        How ``raycast(working=True)`` finds hits (module docstring); ``"raster"`` (default)
        is the working-grid model of docs/design.md, section 3.
    source : str or path, optional
        Where the points came from (messages).
    """

    kind: ClassVar[str] = "open3d-points"

    def __init__(self, points, *, working_resolution_m: float = 0.5,
                 resolution_m: float | None = None, slice_height_m: float | None = None,
                 slice_thickness_m: float = 0.1, surface_radius_m: float | None = None,
                 clearance_m: float = 0.0, start_xy_m=None, anchor_xy_m=(0.0, 0.0),
                 working_rays: str = "raster", source: str | PathLike | None = None):
        src = source
        wres = _number(working_resolution_m, "working_resolution_m", src)
        res = _number(resolution_m, "resolution_m", src, allow_none=True)
        height = _number(slice_height_m, "slice_height_m", src, minimum=-math.inf,
                         allow_none=True)
        thick = _number(slice_thickness_m, "slice_thickness_m", src)
        radius = _number(surface_radius_m, "surface_radius_m", src, allow_none=True)
        clear = _number(clearance_m, "clearance_m", src, strict=False)
        start = _pair(start_xy_m, "start_xy_m", src)
        anchor = _pair(anchor_xy_m, "anchor_xy_m", src)
        xyz = np.asarray(points, dtype=np.float64)
        if xyz.ndim != 2 or xyz.shape[1] not in (2, 3):
            raise InputError(f"expected points of shape (P, 3) or (P, 2), got {xyz.shape}",
                             source=src, field="points")
        if xyz.shape[1] == 2:
            xyz = np.column_stack([xyz, np.zeros(len(xyz))])
        xyz = xyz[np.isfinite(xyz).all(1)]
        if len(xyz) == 0:
            raise InputError("the cloud holds no (finite) points", source=src, field="points")
        try:
            xy, self.slice_height_m = slice_points(xyz, height, thick)
        except ValueError as exc:
            field, _, msg = str(exc).partition(": ")
            raise InputError(msg, source=src, field=field) from None
        self.slice_thickness_m = thick
        floor = float(xyz[:, 2].min())
        self.sensor_height_m = (float(self.slice_height_m - floor)
                                if self.slice_height_m is not None
                                and self.slice_height_m > floor else None)
        self.n_input_points = len(xyz)
        xy = np.unique(np.round(xy, 9), axis=0)
        spacing = _median_spacing(xy)
        k = _fine_factor(wres, res, spacing if math.isfinite(spacing) else wres / 10, src)
        # voxel-downsample (centroid per voxel of a quarter fine cell: moves points by at most
        # 0.18 resolution_m, so gaps between neighbours grow by at most 0.35 resolution_m)
        rw, rf = make_rasters(xy, wres, k, anchor)
        _, voxels = make_rasters(xy, wres, 4 * k, anchor)
        fine = cells_in(voxels, xy)
        cid, inverse, counts = np.unique(fine, return_inverse=True, return_counts=True)
        cent = np.zeros((len(cid), 2))
        np.add.at(cent, inverse, xy)
        xy = cent / counts[:, None]
        fine_res = rf.resolution_m
        self._surface_radius_m = 0.75 * fine_res if radius is None else radius
        self._closed_obstacles = True
        self.surface_radius_m = self._surface_radius_m
        offset = np.array([rw.origin_x_m, rw.origin_y_m])
        verts, tris = prism_mesh(xy, self._surface_radius_m, offset)
        scene = PlanarScene(verts, tris, offset)
        self._setup(surface_xy=xy, site_xy=xy, geometry_xy=xy, scene=scene,
                    working_resolution_m=wres, fine_factor=k, anchor_xy_m=anchor,
                    clearance_m=clear, start_xy_m=start, working_rays=working_rays, source=src)
        self._point_cell = self.surface_cell

    def _surface_normals(self, points: np.ndarray, prim: np.ndarray,
                         normals: np.ndarray) -> np.ndarray:
        """The cloud's own surface at each hit: the normal of the line fitted (principal axes)
        to the slice points within three fine cells; the hit prism's facet where fewer than
        three points are near (a lone point has no surface direction)."""
        from scipy.spatial import cKDTree

        if not hasattr(self, "_normal_tree"):
            self._normal_tree = cKDTree(self.surface_xy)
        out = normals.copy()
        radius = 3.0 * self.resolution_m
        for i, near in enumerate(self._normal_tree.query_ball_point(points, radius)):
            if len(near) < 3:
                continue
            q = self.surface_xy[near]
            q = q - q.mean(0)
            _, vecs = np.linalg.eigh(q.T @ q)
            out[i] = vecs[:, 0]  # the smallest spread: across the surface
        return out

    @classmethod
    def from_file(cls, path: str | PathLike, **options) -> PointCloudMap:
        """Read a PCD / PLY / XYZ cloud (:func:`load_points`) and build the map."""
        return cls(load_points(path), source=path, **options)

    def __repr__(self) -> str:
        return (f"PointCloudMap({len(self.surface_xy)} points in the slice, working "
                f"{self.working_raster.shape} @ {self.working_resolution_m} m, radius "
                f"{self.surface_radius_m:g} m)")

    def _hit_sites(self, origins, angles, t, prim) -> np.ndarray:
        return self._point_cell[prim // (2 * PRISM_SIDES)]

    def _exact_distance(self, points: np.ndarray) -> np.ndarray:
        d, _ = self._kd_surface.query(points)
        return np.maximum(d - self._surface_radius_m, 0.0)


# -- meshes --------------------------------------------------------------------------------
def load_mesh(path: str | PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (PLY, OBJ, STL, ...) as ``(vertices (V, 3), triangles (T, 3))``.

    Raises
    ------
    InputError
        Missing file, unsupported extension, an unreadable file or a mesh with no triangles.
    """
    o3d = open3d()
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", source=path, field="path")
    if p.suffix.lower() not in MESH_FORMATS:
        raise InputError(f"expected a mesh file ({', '.join(MESH_FORMATS)}), got "
                         f"{p.suffix or 'no extension'!r}", source=path, field="format")
    mesh = o3d.io.read_triangle_mesh(str(p))
    v = np.asarray(mesh.vertices, dtype=np.float64)
    t = np.asarray(mesh.triangles, dtype=np.int64)
    if len(t) == 0:
        what = f"{len(v)} vertices" if len(v) else "nothing readable"
        raise InputError(f"the mesh has no triangles ({what}; a point cloud? use map kind "
                         "open3d-points)", source=path, field="triangles")
    return v, t


class MeshMap(PlanarMap):
    """Map of kind ``open3d-mesh``: a triangle mesh cut by the sensor plane.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
    triangles : array_like of int, shape (T, 3)
    working_resolution_m, resolution_m, clearance_m, start_xy_m, anchor_xy_m, working_rays, source
        As for :class:`PointCloudMap` (``resolution_m`` defaults to a tenth of the working
        resolution).
    slice_height_m : float, optional
        Sensor height; default the middle of the mesh's z range.
    sample_spacing_m : float, optional
        Spacing of the samples along the cross-section that define sites and landmark
        distances; default a quarter of ``resolution_m``.
    """

    kind: ClassVar[str] = "open3d-mesh"

    def __init__(self, vertices, triangles, *, working_resolution_m: float = 0.5,
                 resolution_m: float | None = None, slice_height_m: float | None = None,
                 sample_spacing_m: float | None = None, clearance_m: float = 0.0,
                 start_xy_m=None, anchor_xy_m=(0.0, 0.0), working_rays: str = "raster",
                 source: str | PathLike | None = None):
        src = source
        wres = _number(working_resolution_m, "working_resolution_m", src)
        res = _number(resolution_m, "resolution_m", src, allow_none=True)
        height = _number(slice_height_m, "slice_height_m", src, minimum=-math.inf,
                         allow_none=True)
        spacing = _number(sample_spacing_m, "sample_spacing_m", src, allow_none=True)
        clear = _number(clearance_m, "clearance_m", src, strict=False)
        start = _pair(start_xy_m, "start_xy_m", src)
        anchor = _pair(anchor_xy_m, "anchor_xy_m", src)
        v = np.asarray(vertices, dtype=np.float64)
        t = np.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
            raise InputError(f"expected finite vertices of shape (V, 3), got {v.shape}",
                             source=src, field="vertices")
        if t.size == 0:
            raise InputError("the mesh has no triangles", source=src, field="triangles")
        if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer) or \
                t.min() < 0 or t.max() >= len(v):
            raise InputError(f"expected vertex indices of shape (T, 3) in [0, {len(v)}), got "
                             f"shape {t.shape}", source=src, field="triangles")
        t = t.astype(np.int64)
        used = v[np.unique(t)]
        zmin, zmax = float(used[:, 2].min()), float(used[:, 2].max())
        if height is None:
            height = 0.5 * (zmin + zmax)
        elif not (zmin <= height <= zmax):
            raise InputError(f"{height:g} m is outside the mesh's z range [{zmin:g}, {zmax:g}] m",
                             source=src, field="slice_height_m")
        self.slice_height_m = float(height)
        self.sensor_height_m = float(height - zmin) if height > zmin else None
        a, b, normal, closed = cross_section(v, t, height)
        if len(a) == 0:
            raise InputError(f"the mesh does not cross the plane z = {height:g} m (only "
                             "horizontal faces there?)", source=src, field="slice_height_m")
        # orient every segment so its vertical quad's normal is the outward normal
        d = b - a
        flip = d[:, 1] * normal[:, 0] - d[:, 0] * normal[:, 1] < 0
        a, b = np.where(flip[:, None], b, a), np.where(flip[:, None], a, b)
        self.segments = (a, b)
        self.segment_normals = normal
        self.closed_section = bool(closed)
        self._solid_parity = self.closed_section
        self._closed_obstacles = self.closed_section
        k = _fine_factor(wres, res, wres / 10, src)
        fine_res = wres / k
        spacing = fine_res / 4 if spacing is None else spacing
        self._eps = 1e-4 * wres
        # samples a hair inside each segment's ends and (below) behind its face, so a sample
        # on a cell edge belongs to the cell on the solid side
        samples, seg = sample_segments(a, b, spacing, inset_m=self._eps)
        nudged = samples - self._eps * normal[seg]
        geometry = np.concatenate([a, b])
        rw, _ = make_rasters(geometry, wres, k, anchor)
        offset = np.array([rw.origin_x_m, rw.origin_y_m])
        verts, tris = slab_mesh(a, b, offset)
        scene = PlanarScene(verts, tris, offset)
        self._surface_radius_m = 0.0
        self._setup(surface_xy=samples, site_xy=nudged, geometry_xy=geometry, scene=scene,
                    working_resolution_m=wres, fine_factor=k, anchor_xy_m=anchor,
                    clearance_m=clear, start_xy_m=start, working_rays=working_rays, source=src)
        self._kd_sites = PlanarKDTree(nudged, self._offset)

    @classmethod
    def from_file(cls, path: str | PathLike, **options) -> MeshMap:
        """Read a PLY / OBJ / STL mesh (:func:`load_mesh`) and build the map."""
        v, t = load_mesh(path)
        return cls(v, t, source=path, **options)

    def __repr__(self) -> str:
        return (f"MeshMap({len(self.segments[0])} segments at z = {self.slice_height_m:g} m, "
                f"working {self.working_raster.shape} @ {self.working_resolution_m} m)")

    def _hit_sites(self, origins, angles, t, prim) -> np.ndarray:
        rw = self.working_raster
        u = np.stack([np.cos(angles), np.sin(angles)], -1)
        p = origins + t[:, None] * u
        mask = self.site_mask.ravel()
        behind = cells_in(rw, p + self._eps * u)
        out = np.where((behind >= 0) & mask[np.maximum(behind, 0)], behind, -1)
        todo = out < 0
        if todo.any():
            n = self.segment_normals[prim[todo] // 2]
            inner = cells_in(rw, p[todo] - self._eps * n)
            out[todo] = np.where((inner >= 0) & mask[np.maximum(inner, 0)], inner, -1)
        todo = out < 0
        if todo.any():
            _, j = self._kd_sites.query(p[todo])
            out[todo] = self.surface_cell[j]
        return out

    def _exact_distance(self, points: np.ndarray) -> np.ndarray:
        return self.scene.distance(points)
