"""Exact ray traversal of occupancy grids (Amanatides & Woo 1987), compiled with numba.

All quantities here are in **cell units** of the grid's local frame: a grid of ``rows x cols``
cells covers ``[0, cols) x [0, rows)``, cell ``(row, col)`` is ``[col, col+1) x [row, row+1)``
(row 0 at the bottom) and its flat id is ``row * cols + col``. Multiply distances by the
resolution to get metres; :class:`lmplace.maps.grid.OccupancyGridMap` does the conversion from the
map frame.

A ray ``o + t d`` (``d`` a unit vector, ``t >= 0``) *traverses* a cell when its segment inside the
cell is longer than :data:`EPS_CELLS`. The result for a ray is the first occupied (``1``) cell it
traverses *or whose corner it crosses*; free (``0``) and unknown (``-1``) cells are transparent.
A ray through a grid vertex (within :data:`EPS_CELLS`) goes from one cell to the diagonally
opposite one and touches the two *side* cells only at that point; it is blocked there when both
side cells are occupied, so a diagonal wall of cells joined at their corners is sealed (with
states on cell centres and headings a multiple of 90°, every ±45° beam runs through vertices;
docs/maps.md, "Ray casting"). A ray grazing the corner of a single occupied cell passes, as a
beam of any small width beside it would on the free side. When the diagonal cell is occupied,
the ray enters it at the same distance and that ordinary hit wins. Otherwise, for a *corner
hit*, the hit cell is the side cell the ray's x step reaches first and ``t_in = t_out`` = the
distance to the vertex.
Rays that leave the grid stop; rays starting outside the grid are clipped to it first. A cell
counts as hit when its entry distance is at most ``max_t``.

Per ray the kernels return ``(hit, t_in, t_out)``: the hit cell's flat id (``-1`` for none), and
the distances along the ray at which the ray enters and leaves the hit cell (``t_in = 0`` when
the ray starts inside an occupied cell; ``t_in = t_out`` for a corner hit); both are ``inf`` when
nothing is hit.

:func:`cast_ray` is an ``@njit`` function usable from other numba code; :func:`cast_rays` is the
batch version, parallel over rays. :func:`cast_ray_reference` (exact, per-cell slab intersection),
:func:`cast_beam_supersampled` (a bundle of parallel rays, no corner rule) and :func:`march_ray`
(fine fixed-step marching) are slow, obvious Python implementations used as test references.

References
----------
J. Amanatides and A. Woo, "A Fast Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["EPS_CELLS", "cast_ray", "cast_rays", "working_ranges", "cast_ray_reference",
           "cast_beam_supersampled", "march_ray", "clip_to_grid"]

#: Minimum length (cell units) of a ray's segment inside a cell for the cell to count as traversed.
EPS_CELLS = 1e-9

_INF = np.inf


@numba.njit(cache=True, inline="always")
def _clip(ox, oy, dx, dy, rows, cols):
    """``(t_lo, t_hi)`` of the ray inside ``[0, cols] x [0, rows]`` (``t_lo > t_hi``: misses)."""
    t_lo = 0.0
    t_hi = _INF
    if dx != 0.0:
        t1 = (0.0 - ox) / dx
        t2 = (cols - ox) / dx
        t_lo = max(t_lo, min(t1, t2))
        t_hi = min(t_hi, max(t1, t2))
    elif not (0.0 <= ox < cols):
        return 1.0, 0.0
    if dy != 0.0:
        t1 = (0.0 - oy) / dy
        t2 = (rows - oy) / dy
        t_lo = max(t_lo, min(t1, t2))
        t_hi = min(t_hi, max(t1, t2))
    elif not (0.0 <= oy < rows):
        return 1.0, 0.0
    return t_lo, t_hi


@numba.njit(cache=True)
def clip_to_grid(ox, oy, dx, dy, rows, cols):
    """Interval ``(t_lo, t_hi)`` of a ray inside the grid box; empty if ``t_lo > t_hi``."""
    return _clip(ox, oy, dx, dy, rows, cols)


@numba.njit(cache=True)
def cast_ray(cells, ox, oy, dx, dy, max_t):
    """Traverse one ray through ``cells`` (int8, ``(rows, cols)``, ``1`` = occupied).

    Parameters
    ----------
    cells : ndarray of int8, shape (rows, cols)
        Cell values; ``1`` blocks the ray, anything else is transparent.
    ox, oy : float
        Ray origin in cell units of the grid's local frame.
    dx, dy : float
        Unit direction.
    max_t : float
        Largest entry distance (cell units) that still counts as a hit.

    Returns
    -------
    hit : int
        Flat id of the first occupied cell traversed, ``-1`` if none.
    t_in, t_out : float
        Entry and exit distances of the ray in the hit cell (``inf`` without a hit).
    """
    rows, cols = cells.shape
    t_lo, t_hi = _clip(ox, oy, dx, dy, rows, cols)
    if t_lo > t_hi or t_lo > max_t:
        return -1, _INF, _INF
    px = ox + t_lo * dx
    py = oy + t_lo * dy
    ix = min(max(int(math.floor(px)), 0), cols - 1)
    iy = min(max(int(math.floor(py)), 0), rows - 1)
    sx = 1 if dx > 0.0 else -1
    sy = 1 if dy > 0.0 else -1
    diagonal = dx != 0.0 and dy != 0.0
    grazed_a = False  # a wall corner touched on either side of the ray so far
    grazed_b = False
    t_in = t_lo
    while True:
        if dx != 0.0:
            tx = ((ix + 1 if sx > 0 else ix) - ox) / dx
        else:
            tx = _INF
        if dy != 0.0:
            ty = ((iy + 1 if sy > 0 else iy) - oy) / dy
        else:
            ty = _INF
        t_out = min(tx, ty)
        if t_in > max_t:
            return -1, _INF, _INF
        if cells[iy, ix] == 1:
            if t_out - t_in > EPS_CELLS:
                return iy * cols + ix, t_in, t_out
            if t_in > EPS_CELLS and diagonal:
                # entering the grid through this cell's corner
                return iy * cols + ix, t_in, t_in
        if abs(tx - ty) <= EPS_CELLS:
            # The ray crosses the corner shared with the diagonal neighbour: the two side cells
            # touch it only at that point, and when both are walls the corner is sealed.
            t_c = max(t_in, min(tx, ty))
            if t_c > max_t:
                return -1, _INF, _INF
            jx = ix + sx
            jy = iy + sy
            # An occupied diagonal cell is entered at the same distance and wins the tie (its
            # hit is an ordinary one).
            entered = 0 <= jx < cols and 0 <= jy < rows and cells[jy, jx] == 1
            if t_c > EPS_CELLS and not entered:
                wall_a = 0 <= jx < cols and cells[iy, jx] == 1  # one side of the ray ...
                wall_b = 0 <= jy < rows and cells[jy, ix] == 1  # ... and the other
                # A beam of any width grazing walls on both of its sides cannot get through,
                # whether at this corner (sealed) or at corners passed before.
                grazed_a = grazed_a or wall_a
                grazed_b = grazed_b or wall_b
                if grazed_a and grazed_b:
                    return (iy * cols + jx if wall_a else jy * cols + ix), t_c, t_c
            ix = jx
            iy = jy
            t_in = t_c
            if ix < 0 or ix >= cols or iy < 0 or iy >= rows:
                return -1, _INF, _INF
        elif tx < ty:
            ix += sx
            t_in = max(t_in, tx)
            if ix < 0 or ix >= cols:
                return -1, _INF, _INF
        else:
            iy += sy
            t_in = max(t_in, ty)
            if iy < 0 or iy >= rows:
                return -1, _INF, _INF
        if t_in == _INF:
            return -1, _INF, _INF


@numba.njit(cache=True, parallel=True)
def cast_rays(cells, ox, oy, dx, dy, max_t):
    """Batch :func:`cast_ray` over ``R`` rays (parallel over rays).

    Parameters
    ----------
    cells : ndarray of int8, shape (rows, cols)
    ox, oy, dx, dy : ndarray of float64, shape (R,)
        Origins (cell units) and unit directions.
    max_t : float
        Range limit in cell units (entry distance).

    Returns
    -------
    hit : ndarray of int64, shape (R,)
    t_in, t_out : ndarray of float64, shape (R,)
    """
    n = ox.shape[0]
    hit = np.empty(n, np.int64)
    t_in = np.empty(n, np.float64)
    t_out = np.empty(n, np.float64)
    for i in numba.prange(n):
        h, a, b = cast_ray(cells, ox[i], oy[i], dx[i], dy[i], max_t)
        hit[i] = h
        t_in[i] = a
        t_out[i] = b
    return hit, t_in, t_out


def working_ranges(hit: np.ndarray, t_in: np.ndarray, t_out: np.ndarray,
                   resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The working-grid range convention: ``(ranges_m, ids)`` from :func:`cast_rays` output.

    The range is the midpoint of the ray's segment inside its hit cell, so the endpoint lies
    strictly inside that cell and the likelihood field scores ``d = 0`` there at the true pose
    (docs/uniqueness.md, "Range convention"). A corner hit (``t_in == t_out``: stopped at a
    sealed corner) has no such point; it is returned as no return (``inf``, ``-1``): the beam
    does not leak through the wall, and like any beam without a return it carries no
    information in an ideal scan.
    """
    found = (hit >= 0) & (t_out > t_in)
    ranges = np.where(found, 0.5 * (t_in + t_out) * resolution_m, np.inf)
    return ranges, np.where(found, hit, -1).astype(np.int64)


def _slab(ox: float, oy: float, dx: float, dy: float, r: int, c: int):
    """``(t_in, t_out, meets)``: where the ray ``o + t·d`` (cell units) is inside cell
    ``(r, c)`` by the slab test; ``meets`` is False when an axis-parallel ray misses it."""
    lo, hi = 0.0, np.inf
    for o, d, a in ((ox, dx, c), (oy, dy, r)):
        if d == 0.0:
            if not (a <= o < a + 1):
                return lo, hi, False
        else:
            with np.errstate(over="ignore"):
                t1, t2 = (a - o) / d, (a + 1 - o) / d
            lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    return lo, hi, True


def cast_ray_reference(cells: np.ndarray, ox: float, oy: float, dx: float, dy: float,
                       max_t: float) -> tuple[int, float, float]:
    """Brute-force exact reference for :func:`cast_ray`: intersect the ray with every cell.

    For each occupied cell the ray's parametric interval inside the cell's box is computed (slab
    test); cells whose interval (clipped to ``t >= 0``) is longer than :data:`EPS_CELLS`, or that
    a non-axis-aligned ray touches at a corner (an interval of length 0 within
    :data:`EPS_CELLS`) beyond ``t = EPS_CELLS`` once a wall corner has been touched on the other
    side of the ray too (at that vertex -- a sealed corner -- or before), and that start at most
    at ``max_t`` are candidates; the one entered
    first wins, and at a vertex a traversed cell beats a touched one, then the touched cell in
    the ray's current row. O(rows * cols) per ray.
    """
    cells = np.asarray(cells)
    rows, cols = cells.shape
    ox, oy, dx, dy = float(ox), float(oy), float(dx), float(dy)
    best = (-1, np.inf, np.inf)
    found = []
    touches = []
    for r, c in zip(*np.nonzero(cells == 1), strict=True):
        lo, hi, ok = _slab(ox, oy, dx, dy, r, c)
        if not ok or lo > max_t:
            continue
        touch = hi - lo <= EPS_CELLS
        if touch:
            if not (hi - lo >= -EPS_CELLS and lo > EPS_CELLS and dx != 0.0 and dy != 0.0):
                continue
            # a corner touch: which side of the ray the cell lies on (sign of the cross product)
            vx, vy = round(ox + lo * dx), round(oy + lo * dy)
            side = (dx * (r + 0.5 - vy) - dy * (c + 0.5 - vx)) > 0
            touches.append((lo, side, r, c))
            continue
        # ties at a vertex: a traversed cell first, then the side cell in the ray's row
        y_along = (r + 0.5 - oy) * dy
        found.append((lo, touch, y_along, int(r * cols + c), hi))
    # a corner touch stops the ray once both of its sides have touched a wall (here or before:
    # a beam of any width cannot pass)
    first_side = {}
    for t, side, _, _ in sorted(touches):
        first_side.setdefault(side, t)
    for t, side, r, c in touches:
        if (not side) in first_side and first_side[not side] <= t + EPS_CELLS:
            found.append((t, True, (r + 0.5 - oy) * dy, int(r * cols + c), t))
    if not found:
        return best
    first = min(f[0] for f in found)
    lo, _, _, cell, hi = min((f for f in found if f[0] <= first + EPS_CELLS),
                             key=lambda f: (f[1], f[2], f[0]))
    return cell, float(lo), float(hi)


def cast_beam_supersampled(cells: np.ndarray, ox: float, oy: float, dx: float, dy: float,
                           max_t: float, width: float = 1e-6, n_rays: int = 4) -> float:
    """How far a thin beam gets: the largest first-hit distance of ``n_rays`` parallel rays.

    The rays are spread evenly across ``width`` cells perpendicular to the direction (an even
    ``n_rays``, so none runs exactly on the centre line through a vertex) and each
    is traced with the plain slab test (a cell counts only when a ray's segment in it is longer
    than :data:`EPS_CELLS`, no corner rule). A beam through a vertex gets past it when any of
    its rays does, i.e. when a side cell is free, and stops there when both are walls. An
    independent, slow reference for the corner rule of :func:`cast_ray`: their distances agree
    within ``width`` unless a vertex lies within ``width`` of the ray (but not on it). Returns
    ``inf`` when some ray hits nothing.
    """
    cells = np.asarray(cells)
    rows, cols = cells.shape
    if n_rays < 2 or n_rays % 2:
        raise ValueError(f"n_rays must be even and >= 2, got {n_rays}")
    px, py = -dy, dx
    farthest = 0.0
    for off in np.linspace(-width / 2, width / 2, n_rays):
        best = np.inf
        sx, sy = ox + off * px, oy + off * py
        for r, c in zip(*np.nonzero(cells == 1), strict=True):
            lo, hi, ok = _slab(sx, sy, dx, dy, r, c)
            if ok and hi - lo > EPS_CELLS and lo <= max_t:
                best = min(best, lo)
        farthest = max(farthest, best)
    return float(farthest)


def march_ray(cells: np.ndarray, ox: float, oy: float, dx: float, dy: float, max_t: float,
              step: float = 1e-3) -> tuple[int, float, float]:
    """Fine-step reference: sample the ray every ``step`` cells and report the first occupied cell.

    ``t_in`` / ``t_out`` are the first and last samples inside the hit cell, so they are accurate
    to ``step``; segments shorter than ``step`` may be missed. Samples start at ``step / 2``.
    """
    cells = np.asarray(cells)
    rows, cols = cells.shape
    t_lo, t_hi = clip_to_grid(ox, oy, dx, dy, rows, cols)
    if t_lo > t_hi:
        return -1, np.inf, np.inf
    t = np.arange(step / 2, min(t_hi, max_t + step), step)
    if len(t) == 0:
        return -1, np.inf, np.inf
    col = np.floor(ox + t * dx).astype(np.int64)
    row = np.floor(oy + t * dy).astype(np.int64)
    inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
    occ = np.zeros(len(t), bool)
    occ[inside] = cells[row[inside], col[inside]] == 1
    first = np.flatnonzero(occ & (t <= max_t + step / 2))
    if len(first) == 0:
        return -1, np.inf, np.inf
    k = first[0]
    same = (row == row[k]) & (col == col[k])
    end = k
    while end + 1 < len(t) and same[end + 1]:
        end += 1
    t_full = np.arange(step / 2, t_hi, step)  # extend past max_t to find the exit
    if end == len(t) - 1 and len(t_full) > len(t):
        col2 = np.floor(ox + t_full * dx).astype(np.int64)
        row2 = np.floor(oy + t_full * dy).astype(np.int64)
        same2 = (row2 == row[k]) & (col2 == col[k])
        end = k
        while end + 1 < len(t_full) and same2[end + 1]:
            end += 1
        return int(row[k] * cols + col[k]), float(t[k]), float(t_full[end])
    return int(row[k] * cols + col[k]), float(t[k]), float(t[end])
