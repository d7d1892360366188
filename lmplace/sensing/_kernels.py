"""Compiled kernels of the likelihood-field observation model (paper eq. 7-8).

The model scores a laser scan ``z = {(r_k, phi_k, delta_k)}`` seen from a pose
``(x, y, theta)`` as a sum of per-beam terms::

    e_k   = (x, y) + r_k * (cos(theta + phi_k), sin(theta + phi_k))      # beam endpoint
    d_k   = D_obst(e_k) if delta_k == 0 else D_lm(e_k)                   # distance raster lookup
    term  = log N(min(d_k, max_dist); 0, sigma_k)
          = -0.5 * log(2 pi sigma_k^2) - min(d_k, max_dist)^2 / (2 sigma_k^2)

with ``sigma_k = sigma_range`` for plain beams and ``sigma_landmark`` for landmark beams. Beams
with a non-finite range (no return) are skipped. ``D_obst`` / ``D_lm`` are rasters (metres,
distance between cell centres) placed in the map frame by a :class:`lmplace.types.Raster`
(``origin_x``, ``origin_y``, ``yaw``, ``resolution``); an endpoint is looked up in the cell that
contains it, and an endpoint off the raster scores ``max_dist``.

The endpoint-to-cell arithmetic is exactly :meth:`lmplace.types.Raster.cell_of` (same operations
in the same order), so numpy code using the raster and these kernels pick the same cells.

References
----------
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, MIT Press 2005, section 6.4 (likelihood
field). D. Meyer-Delius et al., ICRA 2011, eq. (7)-(8).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["beam_constant", "endpoint_cell", "log_likelihood_field"]

_LOG_2PI = math.log(2.0 * math.pi)


def beam_constant(sigma: float) -> float:
    """``log N(0; 0, sigma) = -0.5 log(2 pi sigma^2)``, the per-beam normalizing constant."""
    return -0.5 * _LOG_2PI - math.log(sigma)


@numba.njit(cache=True, inline="always")
def endpoint_cell(ex, ey, origin_x, origin_y, cos_yaw, sin_yaw, yaw_is_zero, resolution, rows,
                  cols):
    """Flat id of the raster cell holding map-frame point ``(ex, ey)``, ``-1`` when off the raster.

    Same arithmetic as :meth:`lmplace.types.Raster.cell_of`.
    """
    dx = ex - origin_x
    dy = ey - origin_y
    if not yaw_is_zero:
        lx = cos_yaw * dx + sin_yaw * dy
        ly = -sin_yaw * dx + cos_yaw * dy
    else:
        lx = dx
        ly = dy
    fc = math.floor(lx / resolution)
    fr = math.floor(ly / resolution)
    if fr < 0.0 or fr >= rows or fc < 0.0 or fc >= cols:
        return -1
    return int(fr) * cols + int(fc)


@numba.njit(cache=True, parallel=True)
def log_likelihood_field(poses, ranges, bearings, landmark, obstacle_m, landmark_m, origin_x,
                         origin_y, yaw, resolution, sigma_range, sigma_landmark, max_dist):
    """``log p(z | pose)`` of one scan for many poses (parallel over poses).

    Parameters
    ----------
    poses : ndarray of float64, shape (P, 3)
        ``x, y, theta`` in the map frame (metres, radians).
    ranges : ndarray of float64, shape (K,)
        Beam ranges, metres; non-finite entries (no return) are skipped.
    bearings : ndarray of float64, shape (K,)
        Beam bearings relative to the heading, radians.
    landmark : ndarray of bool, shape (K,)
        True for beams reported as landmark detections (scored against ``landmark_m``).
    obstacle_m, landmark_m : ndarray of float64, shape (rows, cols)
        Distance to the nearest obstacle / landmark per raster cell, metres (``inf`` allowed:
        it is clamped to ``max_dist``).
    origin_x, origin_y, yaw, resolution : float
        Placement of the rasters in the map frame (:class:`lmplace.types.Raster`).
    sigma_range, sigma_landmark : float
        Standard deviations of plain and landmark beam terms, metres (> 0).
    max_dist : float
        Distances are clamped to this value, metres; endpoints off the raster score it.

    Returns
    -------
    ndarray of float64, shape (P,)
        Log-likelihood per pose, including the normalizing constants.
    """
    n_poses = poses.shape[0]
    n_beams = ranges.shape[0]
    rows, cols = obstacle_m.shape
    flat_obst = obstacle_m.ravel()
    flat_lm = landmark_m.ravel()
    c_r = -0.5 * _LOG_2PI - math.log(sigma_range)
    c_l = -0.5 * _LOG_2PI - math.log(sigma_landmark)
    inv_r = 1.0 / (2.0 * sigma_range * sigma_range)
    inv_l = 1.0 / (2.0 * sigma_landmark * sigma_landmark)
    cos_yaw = math.cos(yaw)
    sin_yaw = math.sin(yaw)
    yaw_zero = yaw == 0.0
    out = np.empty(n_poses, np.float64)
    for p in numba.prange(n_poses):
        px = poses[p, 0]
        py = poses[p, 1]
        th = poses[p, 2]
        acc = 0.0
        for k in range(n_beams):
            r = ranges[k]
            if not math.isfinite(r):
                continue
            a = th + bearings[k]
            ex = px + r * math.cos(a)
            ey = py + r * math.sin(a)
            cell = endpoint_cell(ex, ey, origin_x, origin_y, cos_yaw, sin_yaw, yaw_zero,
                                 resolution, rows, cols)
            if landmark[k]:
                d = max_dist if cell < 0 else min(flat_lm[cell], max_dist)
                acc += c_l - d * d * inv_l
            else:
                d = max_dist if cell < 0 else min(flat_obst[cell], max_dist)
                acc += c_r - d * d * inv_r
        out[p] = acc
    return out


def log_likelihood_field_direct(poses, ranges, bearings, landmark, obstacle_m, landmark_m, raster,
                                sigma_range, sigma_landmark, max_dist) -> np.ndarray:
    """Plain-Python, beam-by-beam evaluation of :func:`log_likelihood_field` (test reference).

    Uses :meth:`lmplace.types.Raster.cell_of` for the lookup and ``scipy.stats.norm.logpdf`` for
    the term, so it shares no code with the kernel.
    """
    from scipy.stats import norm

    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(poses))
    for p, (x, y, th) in enumerate(poses):
        total = 0.0
        for r, phi, is_lm in zip(ranges, bearings, landmark, strict=True):
            if not np.isfinite(r):
                continue
            e = np.array([x + r * math.cos(th + phi), y + r * math.sin(th + phi)])
            row, col, inside = raster.cell_of(e)
            grid = landmark_m if is_lm else obstacle_m
            d = float(min(grid[row, col], max_dist)) if inside else max_dist
            total += float(norm.logpdf(d, 0.0, sigma_landmark if is_lm else sigma_range))
        out[p] = total
    return out
