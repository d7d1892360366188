"""Occupancy grid → point cloud or triangle mesh (``lmplace maps convert``).

The occupied cells of a grid are extruded from z = 0 to ``height_m``:

- ``points``: the centre of every occupied cell, repeated at every ``spacing_m`` (default: the
  grid's resolution) from 0 to ``height_m``. Sliced at any height inside, the cloud gives back
  the occupied cell centres, so :class:`lmplace_open3d.maps.PointCloudMap` rebuilds the grid's
  obstacles (discs of radius ``0.75 * resolution`` around the centres).
- ``mesh``: the boundary of the occupied region as a closed, outward-oriented triangle mesh:
  a top and a bottom cap per occupied cell and a vertical wall face (two triangles) on every cell
  edge between an occupied and a non-occupied cell (or the grid's border). Vertices are shared,
  so every cross-section is a set of closed loops on the cells' edges.

Unknown cells count as not occupied. Coordinates are the grid's map frame (origin and yaw).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from lmplace.errors import InputError
from lmplace_open3d._o3d import open3d

__all__ = ["grid_to_points", "grid_to_mesh", "write_points", "write_mesh", "convert_grid",
           "CONVERT_KINDS", "POINT_OUTPUTS", "MESH_OUTPUTS"]

CONVERT_KINDS = ("points", "mesh")
POINT_OUTPUTS = (".ply", ".pcd", ".xyz")
MESH_OUTPUTS = (".ply", ".obj", ".stl")


def _check_height(height_m) -> float:
    try:
        h = float(height_m)
    except (TypeError, ValueError):
        h = float("nan")
    if not (np.isfinite(h) and h > 0):
        raise InputError(f"expected a height in metres > 0, got {height_m!r}", field="height")
    return h


def grid_to_points(grid, height_m: float = 2.0, *, spacing_m: float | None = None) -> np.ndarray:
    """Points ``(P, 3)``: occupied cell centres stacked every ``spacing_m`` up to ``height_m``.

    Parameters
    ----------
    grid : lmplace.maps.grid.OccupancyGrid
    height_m : float
        Wall height, metres (> 0).
    spacing_m : float, optional
        Vertical spacing; default the grid's resolution.
    """
    h = _check_height(height_m)
    step = grid.raster.resolution_m if spacing_m is None else float(spacing_m)
    if not step > 0:
        raise InputError(f"expected a spacing > 0, got {spacing_m!r}", field="spacing_m")
    ids = np.flatnonzero(np.asarray(grid.occupied).ravel())
    if len(ids) == 0:
        raise InputError("the grid has no occupied cell to extrude", field="cells")
    xy = grid.raster.centres(ids)
    z = np.linspace(0.0, h, max(2, int(np.ceil(h / step)) + 1))
    out = np.empty((len(z), len(xy), 3))
    out[:, :, :2] = xy[None]
    out[:, :, 2] = z[:, None]
    return out.reshape(-1, 3)


def grid_to_mesh(grid, height_m: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Closed outward-oriented mesh of the occupied region, ``(vertices (V, 3), triangles)``."""
    h = _check_height(height_m)
    occ = np.asarray(grid.occupied, dtype=bool)
    rows, cols = occ.shape
    if not occ.any():
        raise InputError("the grid has no occupied cell to extrude", field="cells")
    res = grid.raster.resolution_m
    nc = cols + 1

    def vid(r, c, level):  # corner (r, c) at level 0 (z = 0) or 1 (z = h)
        return level * (rows + 1) * nc + r * nc + c

    r, c = np.nonzero(occ)
    tris = []
    # caps: bottom faces down, top faces up
    v00, v10, v11, v01 = (r, c), (r, c + 1), (r + 1, c + 1), (r + 1, c)
    for level, flip in ((0, True), (1, False)):
        a, b1, c1, d = (vid(*v00, level), vid(*v10, level), vid(*v11, level), vid(*v01, level))
        t1 = np.stack([a, b1, c1], -1)
        t2 = np.stack([a, c1, d], -1)
        if flip:
            t1, t2 = t1[:, [0, 2, 1]], t2[:, [0, 2, 1]]
        tris += [t1, t2]
    pad = np.pad(occ, 1)
    # side faces: (neighbour offset, edge corners (p, q) ordered so outward normal is right)
    # outward normal of quad p0 -> q0 -> q1 -> p1 (bottom p, q; top) is (q - p) x z.
    sides = {
        (0, -1): ((r + 1, c), (r, c)),        # left edge, outward -x
        (0, 1): ((r, c + 1), (r + 1, c + 1)),  # right edge, outward +x
        (-1, 0): ((r, c), (r, c + 1)),        # bottom edge, outward -y
        (1, 0): ((r + 1, c + 1), (r + 1, c)),  # top edge, outward +y
    }
    for (dr, dc), (p, q) in sides.items():
        open_ = ~pad[r + 1 + dr, c + 1 + dc]
        pr, pc = p[0][open_], p[1][open_]
        qr, qc = q[0][open_], q[1][open_]
        p0, q0, q1, p1 = vid(pr, pc, 0), vid(qr, qc, 0), vid(qr, qc, 1), vid(pr, pc, 1)
        # both triangles have normal (q - p) x z (outward)
        tris += [np.stack([p0, q0, q1], -1), np.stack([p0, q1, p1], -1)]
    t = np.concatenate(tris).astype(np.int64)
    used, inverse = np.unique(t, return_inverse=True)
    level, rem = np.divmod(used, (rows + 1) * nc)
    vr, vc = np.divmod(rem, nc)
    local = np.stack([vc * res, vr * res], -1).astype(np.float64)
    xy = grid.raster.to_map(local)
    verts = np.column_stack([xy, level * h])
    tri = inverse.reshape(-1, 3)
    return verts, tri


def _check_out(path: str | PathLike, allowed: tuple[str, ...], what: str) -> Path:
    p = Path(path)
    if p.suffix.lower() not in allowed:
        raise InputError(f"expected a {what} file name ending in {', '.join(allowed)}, got "
                         f"{p.name!r}", source=path, field="out")
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def write_points(points: np.ndarray, path: str | PathLike) -> Path:
    """Write ``(P, 3)`` points as PLY, PCD or XYZ (by extension)."""
    o3d = open3d()
    p = _check_out(path, POINT_OUTPUTS, "point cloud")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    if not o3d.io.write_point_cloud(str(p), cloud):
        raise InputError("open3d could not write the point cloud", source=p, field="out")
    return p


def write_mesh(vertices: np.ndarray, triangles: np.ndarray, path: str | PathLike) -> Path:
    """Write a triangle mesh as PLY, OBJ or STL (by extension), with triangle normals."""
    o3d = open3d()
    p = _check_out(path, MESH_OUTPUTS, "mesh")
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(vertices, float)),
                                     o3d.utility.Vector3iVector(np.asarray(triangles, np.int32)))
    mesh.compute_triangle_normals()
    mesh.compute_vertex_normals()
    if not o3d.io.write_triangle_mesh(str(p), mesh):
        raise InputError("open3d could not write the mesh", source=p, field="out")
    return p


def convert_grid(grid, to: str, out: str | PathLike, *, height_m: float = 2.0) -> Path:
    """Extrude ``grid`` and write it: ``to="points"`` (PLY/PCD/XYZ) or ``"mesh"`` (PLY/OBJ/STL)."""
    if to not in CONVERT_KINDS:
        raise InputError(f"expected one of {', '.join(CONVERT_KINDS)}, got {to!r}", field="to")
    if to == "points":
        return write_points(grid_to_points(grid, height_m), out)
    v, t = grid_to_mesh(grid, height_m)
    return write_mesh(v, t, out)
