"""Planar geometry shared by the Open3D map kinds: slices, cross-sections, scenes, KD-trees.

Everything here works in the *sensor plane*: 2-D map-frame points ``(x, y)`` at the slice height.
Open3D's tensor API (``open3d.t.geometry.RaycastingScene``, ``open3d.core.nns``) works in
float32 / 3-D, so geometry is shifted by an ``offset`` (the working raster's origin) before it is
handed to Open3D and queries are shifted the same way: float32 then keeps about 1e-5 m precision
over a few hundred metres.

References
----------
Q.-Y. Zhou, J. Park, V. Koltun, "Open3D: A Modern Library for 3D Data Processing",
arXiv:1801.09847, 2018 (RaycastingScene wraps Intel Embree; nns wraps nanoflann).
"""

from __future__ import annotations

import math

import numpy as np

from lmplace.types import Raster
from lmplace_open3d._o3d import open3d

__all__ = ["slice_points", "cross_section", "prism_mesh", "slab_mesh", "PlanarKDTree",
           "PlanarScene", "make_rasters", "cells_in", "segment_in_cell", "PRISM_SIDES",
           "sample_segments"]

#: Sides of the vertical prism that stands for one point of a cloud in the ray-casting scene.
PRISM_SIDES = 8
#: Half height of the vertical prisms / quads (metres): rays run at z = 0.
_HALF_HEIGHT_M = 1.0


# -- point clouds ---------------------------------------------------------------------------
def slice_points(xyz: np.ndarray, height_m: float | None, thickness_m: float
                 ) -> tuple[np.ndarray, float | None]:
    """Points of a cloud within ``thickness_m / 2`` of ``height_m``, projected to 2-D.

    Parameters
    ----------
    xyz : ndarray, shape (P, 3)
    height_m : float or None
        Sensor height. None: the middle of the cloud's z range; a flat cloud (z range below
        ``thickness_m``) is used whole.
    thickness_m : float
        Full thickness of the slab kept, metres.

    Returns
    -------
    xy : ndarray, shape (Q, 2)
    height_m : float or None
        The height used (None for a flat cloud used whole).

    Raises
    ------
    ValueError
        With a message starting ``"slice_height_m"`` when the height lies outside the cloud or
        the slab holds no point (callers turn it into an :class:`InputError`).
    """
    z = xyz[:, 2]
    zmin, zmax = float(z.min()), float(z.max())
    half = 0.5 * thickness_m
    if height_m is None:
        if zmax - zmin <= thickness_m:
            return xyz[:, :2].copy(), None
        height_m = 0.5 * (zmin + zmax)
    if not (zmin - half <= height_m <= zmax + half):
        raise ValueError(f"slice_height_m: {height_m:g} m is outside the cloud's z range "
                         f"[{zmin:g}, {zmax:g}] m")
    keep = np.abs(z - height_m) <= half
    if not keep.any():
        raise ValueError(f"slice_height_m: no point within {half:g} m of {height_m:g} m "
                         f"(z range [{zmin:g}, {zmax:g}] m); raise slice_thickness_m")
    return xyz[keep, :2].copy(), float(height_m)


def prism_mesh(xy: np.ndarray, radius_m: float, offset: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Vertical :data:`PRISM_SIDES`-gon prisms around points (for ray casting against a cloud).

    Each prism's cross-section at z = 0 is a regular polygon whose *inscribed* circle has
    radius ``radius_m`` (so it contains the disc of that radius and exceeds it by at most
    ``radius_m * (1 / cos(pi / PRISM_SIDES) - 1)``, 8 % for 8 sides). Triangle ``i`` belongs to
    point ``i // (2 * PRISM_SIDES)``.

    Returns
    -------
    vertices : ndarray, float32, shape (2 * S * P, 3)
    triangles : ndarray, uint32, shape (2 * S * P, 3)
    """
    s = PRISM_SIDES
    circ = radius_m / math.cos(math.pi / s)
    ang = 2.0 * math.pi * (np.arange(s) + 0.5) / s
    ring = circ * np.stack([np.cos(ang), np.sin(ang)], -1)  # (s, 2)
    local = (xy - offset)[:, None, :] + ring[None, :, :]  # (P, s, 2)
    p = len(xy)
    verts = np.empty((p, 2 * s, 3), np.float32)
    verts[:, :s, :2] = local
    verts[:, :s, 2] = -_HALF_HEIGHT_M
    verts[:, s:, :2] = local
    verts[:, s:, 2] = _HALF_HEIGHT_M
    k = np.arange(s)
    k1 = (k + 1) % s
    tri = np.concatenate([np.stack([k, k1, s + k1], -1), np.stack([k, s + k1, s + k], -1)])
    base = (np.arange(p) * 2 * s)[:, None, None]
    tris = (tri[None, :, :] + base).reshape(-1, 3)
    # order triangles point by point: side quads of point i are rows i*2s .. i*2s+2s-1
    return verts.reshape(-1, 3), tris.astype(np.uint32)


# -- meshes -------------------------------------------------------------------------------
def cross_section(vertices: np.ndarray, triangles: np.ndarray, height_m: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Intersect a triangle mesh with the plane ``z = height_m``.

    A vertex with ``z >= height_m`` counts as above the plane, so every triangle crosses it in
    0 or 2 edges and the crossing point of an edge is computed once from the edge's endpoints
    (shared edges give identical points). Triangles lying in the plane give no segment.

    Returns
    -------
    a, b : ndarray, shape (S, 2)
        Segment end points (non-degenerate segments only).
    normal : ndarray, shape (S, 2)
        Unit 2-D normals: the triangles' normals projected to the plane (outward for an
        outward-oriented closed mesh).
    closed : bool ndarray, shape ()
        True when every end point (to 1e-7 m) is shared by an even number of segments (the
        section consists of closed loops, so inside / outside is defined).
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    above = v[:, 2] >= height_m
    tri_above = above[t]  # (T, 3)
    n_above = tri_above.sum(1)
    cross = (n_above > 0) & (n_above < 3)
    t = t[cross]
    tri_above = tri_above[cross]
    if len(t) == 0:
        empty = np.zeros((0, 2))
        return empty, empty, empty, np.asarray(True)
    # the two crossing edges of each triangle: edges (0,1), (1,2), (2,0)
    e_idx = np.array([[0, 1], [1, 2], [2, 0]])
    ea = t[:, e_idx[:, 0]]
    eb = t[:, e_idx[:, 1]]
    crosses = tri_above[:, e_idx[:, 0]] != tri_above[:, e_idx[:, 1]]  # (T, 3), two True/row
    rows = np.repeat(np.arange(len(t)), 2)
    cols = np.nonzero(crosses)[1]
    i0, i1 = ea[rows, cols], eb[rows, cols]
    lo = np.where(above[i0], i1, i0)  # the vertex below
    hi = np.where(above[i0], i0, i1)
    zl, zh = v[lo, 2], v[hi, 2]
    f = (height_m - zl) / (zh - zl)
    pts = v[lo, :2] + f[:, None] * (v[hi, :2] - v[lo, :2])
    pts = pts.reshape(-1, 2, 2)
    a, b = pts[:, 0], pts[:, 1]
    # normals of the crossing triangles
    tv = v[t]
    n3 = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    n2 = n3[:, :2]
    norm = np.linalg.norm(n2, axis=1)
    length = np.linalg.norm(b - a, axis=1)
    ok = (length > 1e-12) & (norm > 1e-300)
    a, b, n2, norm = a[ok], b[ok], n2[ok], norm[ok]
    normal = n2 / norm[:, None]
    # closedness: end points keyed by their coordinates (to 1e-7 m, so meshes that do not share
    # vertices, such as STL files, are recognized too)
    keys = np.round(np.concatenate([a, b]) * 1e7).astype(np.int64)
    _, counts = np.unique(keys, axis=0, return_counts=True)
    closed = np.asarray(bool(np.all(counts % 2 == 0)))
    return a, b, normal, closed


def slab_mesh(a: np.ndarray, b: np.ndarray, offset: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Vertical quads (two triangles each) over 2-D segments: triangles ``2i, 2i+1`` are
    segment ``i``. Rays at z = 0 hit them exactly where they cross the segments, and the
    distance from a point at z = 0 to them is its planar distance to the segments."""
    s = len(a)
    verts = np.empty((s, 4, 3), np.float32)
    verts[:, 0, :2] = a - offset
    verts[:, 1, :2] = b - offset
    verts[:, 2, :2] = b - offset
    verts[:, 3, :2] = a - offset
    verts[:, :2, 2] = -_HALF_HEIGHT_M
    verts[:, 2:, 2] = _HALF_HEIGHT_M
    base = (np.arange(s) * 4)[:, None, None]
    quad = np.array([[0, 1, 2], [0, 2, 3]])
    tris = (quad[None] + base).reshape(-1, 3)
    return verts.reshape(-1, 3), tris.astype(np.uint32)


def sample_segments(a: np.ndarray, b: np.ndarray, spacing_m: float, inset_m: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Points along segments, at most ``spacing_m`` apart, from ``inset_m`` after ``a`` to
    ``inset_m`` before ``b`` (the ends themselves when the segment is shorter than
    ``4 * inset_m``).

    Returns ``(points (Q, 2), segment index (Q,))``.
    """
    length = np.linalg.norm(b - a, axis=1)
    n = np.maximum(1, np.ceil(length / spacing_m).astype(np.int64))  # intervals per segment
    seg = np.repeat(np.arange(len(a)), n + 1)
    start = np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    f = (np.arange(len(seg)) - start) / np.repeat(n, n + 1)
    if inset_m > 0:
        e = np.where(length > 4 * inset_m, inset_m / np.maximum(length, 1e-300), 0.0)[seg]
        f = e + f * (1.0 - 2.0 * e)
    pts = a[seg] + f[:, None] * (b[seg] - a[seg])
    return pts, seg


# -- Open3D wrappers --------------------------------------------------------------------------
class PlanarScene:
    """An ``open3d.t.geometry.RaycastingScene`` of vertical geometry, queried at z = 0.

    Parameters
    ----------
    vertices, triangles : ndarray
        Already shifted by ``offset`` (see :func:`prism_mesh`, :func:`slab_mesh`).
    offset : ndarray, shape (2,)
        Map-frame position of the scene's local origin.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, offset: np.ndarray):
        o3d = open3d()
        self.offset = np.asarray(offset, dtype=np.float64)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                                 o3d.core.Tensor(np.ascontiguousarray(triangles, np.uint32)))
        self.n_triangles = len(triangles)

    def _rays(self, origins: np.ndarray, angles: np.ndarray) -> object:
        rays = np.zeros((len(angles), 6), np.float32)
        rays[:, :2] = origins - self.offset
        rays[:, 3] = np.cos(angles)
        rays[:, 4] = np.sin(angles)
        return open3d().core.Tensor(rays)

    def cast(self, origins: np.ndarray, angles: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t_hit (R,) float64 metres, inf: none; primitive ids (R,) int64, -1: none;
        normals (R, 2))`` of horizontal rays."""
        if len(angles) == 0:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 2))
        out = self.scene.cast_rays(self._rays(origins, angles))
        t = out["t_hit"].numpy().astype(np.float64)
        prim = out["primitive_ids"].numpy().astype(np.int64)
        normals = out["primitive_normals"].numpy()[:, :2].astype(np.float64)
        miss = ~np.isfinite(t)
        prim[miss] = -1
        return t, prim, normals

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance ``(P,)`` from points at z = 0 to the geometry (metres)."""
        if len(points) == 0:
            return np.zeros(0)
        q = np.zeros((len(points), 3), np.float32)
        q[:, :2] = points - self.offset
        return self.scene.compute_distance(open3d().core.Tensor(q)).numpy().astype(np.float64)


class PlanarKDTree:
    """Nearest neighbours among 2-D points with Open3D's KD-tree (``open3d.core.nns``).

    Distances are computed in float64 from the returned neighbour (the tree itself is built on
    points shifted by ``offset``).
    """

    def __init__(self, points: np.ndarray, offset: np.ndarray):
        o3d = open3d()
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        self.offset = np.asarray(offset, dtype=np.float64)
        self._nns = None
        if len(self.points):
            p3 = np.zeros((len(self.points), 3))
            p3[:, :2] = self.points - self.offset
            self._nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(p3))
            self._nns.knn_index()

    def query(self, queries: np.ndarray, chunk: int = 1 << 20) -> tuple[np.ndarray, np.ndarray]:
        """``(distance (Q,) metres, index (Q,))`` of the nearest point; ``(inf, -1)`` if the tree
        is empty."""
        o3d = open3d()
        queries = np.asarray(queries, dtype=np.float64).reshape(-1, 2)
        dist = np.full(len(queries), np.inf)
        index = np.full(len(queries), -1, np.int64)
        if self._nns is None or len(queries) == 0:
            return dist, index
        for s in range(0, len(queries), chunk):
            q = queries[s:s + chunk]
            q3 = np.zeros((len(q), 3))
            q3[:, :2] = q - self.offset
            idx, _ = self._nns.knn_search(o3d.core.Tensor(q3), 1)
            i = idx.numpy()[:, 0].astype(np.int64)
            index[s:s + chunk] = i
            dist[s:s + chunk] = np.linalg.norm(q - self.points[i], axis=1)
        return dist, index


# -- rasters ------------------------------------------------------------------------------
def make_rasters(xy: np.ndarray, working_resolution_m: float, fine_factor: int,
                 anchor_xy_m: tuple[float, float], pad_cells: int = 1
                 ) -> tuple[Raster, Raster]:
    """Working and fine rasters (yaw 0) covering ``xy`` with ``pad_cells`` spare working cells.

    Working cell edges lie on ``anchor + k * working_resolution_m``; the fine raster has the
    same origin and ``fine_factor`` fine cells per working cell along each axis.
    """
    w = float(working_resolution_m)
    ax, ay = anchor_xy_m
    lo, hi = xy.min(0), xy.max(0)
    c0 = math.floor((lo[0] - ax) / w) - pad_cells
    r0 = math.floor((lo[1] - ay) / w) - pad_cells
    c1 = math.floor((hi[0] - ax) / w) + pad_cells
    r1 = math.floor((hi[1] - ay) / w) + pad_cells
    ox, oy = ax + c0 * w, ay + r0 * w
    rows, cols = r1 - r0 + 1, c1 - c0 + 1
    working = Raster(ox, oy, 0.0, w, rows, cols)
    fine = Raster(ox, oy, 0.0, w / fine_factor, rows * fine_factor, cols * fine_factor)
    return working, fine


def cells_in(raster: Raster, xy: np.ndarray) -> np.ndarray:
    """Flat ids of the cells holding points ``(P, 2)`` (``-1`` off the raster)."""
    row, col, inside = raster.cell_of(xy)
    return np.where(inside, row * raster.cols + col, -1).astype(np.int64)


def segment_in_cell(raster: Raster, cell_ids: np.ndarray, origins: np.ndarray,
                    angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t_in, t_out)`` of rays (``t >= 0``) inside the given cells (``t_in > t_out``: the ray
    misses the cell). Slab intersection in the raster's local frame, metres."""
    row, col = np.divmod(np.asarray(cell_ids, dtype=np.int64), raster.cols)
    res = raster.resolution_m
    local = raster.to_local(origins)
    a = np.asarray(angles, dtype=np.float64) - raster.yaw_rad
    d = np.stack([np.cos(a), np.sin(a)], -1)
    lo = np.stack([col * res, row * res], -1).astype(np.float64)
    hi = lo + res
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - local) / d
        t2 = (hi - local) / d
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    # axis-parallel rays: inside the slab -> (-inf, inf), outside -> empty
    par = d == 0.0
    inside = (local >= lo) & (local < hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
    t_in = np.maximum(np.maximum(tmin[:, 0], tmin[:, 1]), 0.0)
    t_out = np.minimum(tmax[:, 0], tmax[:, 1])
    return t_in, t_out
