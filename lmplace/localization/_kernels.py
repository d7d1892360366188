"""Compiled MCL correction kernel: per-particle log-likelihood of one scan (numba, parallel).

The likelihood field with landmark beams (paper eq. 7-8, docs/design.md, section 3) is a sum
over beams of a term that depends only on the cell holding the beam's endpoint. The terms are
tabulated once per map and landmark set (:func:`term_tables`), so a particle x beam costs one
endpoint, one bounds check and one table gather. :func:`log_likelihood_numpy` is the plain
vectorized reference the compiled kernel is tested and benchmarked against.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from lmplace.types import Raster

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def beam_term(d_m: np.ndarray, sigma_m: float, max_dist_m: float, *, z_hit: float = 1.0,
              z_rand: float = 0.0, max_range_m: float = 10.0) -> np.ndarray:
    """Log-likelihood of one beam whose endpoint lies ``d_m`` from the nearest obstacle.

    ``log(z_hit · N(min(d, max_dist); 0, sigma) + z_rand / max_range)``; with the defaults
    (``z_hit = 1``, ``z_rand = 0``) exactly ``log N(min(d, d_max); 0, sigma)`` of eq. 7.

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics* (2005), table 6.3 (likelihood field).
    """
    d = np.minimum(np.asarray(d_m, dtype=np.float64), max_dist_m)
    log_n = -0.5 * (d / sigma_m) ** 2 - math.log(sigma_m) - LOG_SQRT_2PI
    if z_rand == 0.0:
        return log_n + (math.log(z_hit) if z_hit != 1.0 else 0.0)
    return np.logaddexp(math.log(z_hit) + log_n if z_hit > 0 else -np.inf,
                        math.log(z_rand / max_range_m))


def term_tables(obstacle_m: np.ndarray, landmark_m: np.ndarray, *, sigma_range_m: float,
                sigma_landmark_m: float, max_dist_m: float, z_hit: float = 1.0,
                z_rand: float = 0.0, max_range_m: float = 10.0,
                dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell beam terms for the kernel.

    Returns
    -------
    table : ndarray, shape (2 * rows * cols,)
        Range-beam terms (``D_obst``, ``sigma_range_m``) for flat cell ids, then landmark-beam
        terms (``D_lm``, ``sigma_landmark_m``) at offset ``rows * cols``.
    off : ndarray, shape (2,)
        Term of an endpoint off the raster (``d = max_dist_m``) for range / landmark beams.
    """
    kw = dict(max_dist_m=max_dist_m, z_hit=z_hit, z_rand=z_rand, max_range_m=max_range_m)
    t_obst = beam_term(obstacle_m.ravel(), sigma_range_m, **kw)
    t_lm = beam_term(landmark_m.ravel(), sigma_landmark_m, **kw)
    off = np.array([beam_term(max_dist_m, sigma_range_m, **kw),
                    beam_term(max_dist_m, sigma_landmark_m, **kw)], dtype=np.float64)
    return np.concatenate([t_obst, t_lm]).astype(dtype), off


def local_poses(raster: Raster, poses: np.ndarray) -> np.ndarray:
    """Poses ``(P, 3)`` in the raster's local frame, positions in cell units."""
    poses = np.asarray(poses, dtype=np.float64)
    out = np.empty_like(poses)
    out[:, :2] = raster.to_local(poses[:, :2]) / raster.resolution_m
    out[:, 2] = poses[:, 2] - raster.yaw_rad
    return out


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True, boundscheck=False)
def _log_likelihood_kernel(local, r_cells, cos_b, sin_b, offset, off_term, table, rows, cols,
                           out):
    n = local.shape[0]
    k_beams = r_cells.shape[0]
    for p in nb.prange(n):
        x = local[p, 0]
        y = local[p, 1]
        c = math.cos(local[p, 2])
        s = math.sin(local[p, 2])
        acc = 0.0
        for k in range(k_beams):
            r = r_cells[k]
            ex = x + r * (c * cos_b[k] - s * sin_b[k])
            ey = y + r * (s * cos_b[k] + c * sin_b[k])
            v = off_term[k]
            if ex >= 0.0 and ey >= 0.0:
                col = int(ex)
                row = int(ey)
                if col < cols and row < rows:
                    v = table[offset[k] + row * cols + col]
            acc += v
        out[p] = acc


def log_likelihood(raster: Raster, table: np.ndarray, off: np.ndarray, poses: np.ndarray,
                   ranges_m: np.ndarray, bearings_rad: np.ndarray, landmark: np.ndarray,
                   out: np.ndarray | None = None) -> np.ndarray:
    """Sum of beam terms ``(P,)`` for poses ``(P, 3)`` and finite beams ``(K,)`` (compiled).

    Parameters
    ----------
    raster : Raster
        Placement of the distance rasters the table was built from.
    table, off : ndarray
        From :func:`term_tables`.
    poses : ndarray, shape (P, 3)
        Map-frame poses.
    ranges_m, bearings_rad, landmark : ndarray, shape (K,)
        The beams to score (all finite: drop no-return beams first).
    """
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    if not np.all(np.isfinite(ranges_m)):
        raise ValueError("log_likelihood needs finite ranges; drop no-return beams first")
    local = local_poses(raster, poses)
    bearings = np.asarray(bearings_rad, dtype=np.float64)
    n_cells = raster.rows * raster.cols
    lm = np.asarray(landmark, dtype=bool)
    offset = np.where(lm, n_cells, 0).astype(np.int64)
    off_term = np.where(lm, off[1], off[0]).astype(np.float64)
    if out is None:
        out = np.empty(len(local), dtype=np.float64)
    _log_likelihood_kernel(local, ranges_m / raster.resolution_m, np.cos(bearings),
                           np.sin(bearings), offset, off_term, table, raster.rows, raster.cols,
                           out)
    return out


def log_likelihood_numpy(raster: Raster, obstacle_m: np.ndarray, landmark_m: np.ndarray,
                         poses: np.ndarray, ranges_m: np.ndarray, bearings_rad: np.ndarray,
                         landmark: np.ndarray, *, sigma_range_m: float, sigma_landmark_m: float,
                         max_dist_m: float, z_hit: float = 1.0, z_rand: float = 0.0,
                         max_range_m: float = 10.0) -> np.ndarray:
    """Plain vectorized numpy evaluation of the same sum (the reference), ``(P,)``.

    Endpoints in the map frame, :meth:`Raster.cell_of` for the cells, distances looked up in
    the rasters (``max_dist_m`` off the raster), eq. 7 terms in float64.
    """
    poses = np.asarray(poses, dtype=np.float64)
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    lm = np.asarray(landmark, dtype=bool)
    a = poses[:, 2:3] + np.asarray(bearings_rad, dtype=np.float64)[None, :]
    ends = np.stack([poses[:, 0:1] + ranges_m * np.cos(a),
                     poses[:, 1:2] + ranges_m * np.sin(a)], -1)
    row, col, inside = raster.cell_of(ends)
    row = np.where(inside, row, 0)
    col = np.where(inside, col, 0)
    d = np.where(lm[None, :], landmark_m[row, col], obstacle_m[row, col])
    d = np.where(inside, d, max_dist_m)
    kw = dict(z_hit=z_hit, z_rand=z_rand, max_range_m=max_range_m)
    terms = np.where(lm[None, :], beam_term(d, sigma_landmark_m, max_dist_m, **kw),
                     beam_term(d, sigma_range_m, max_dist_m, **kw))
    return terms.sum(axis=1)
