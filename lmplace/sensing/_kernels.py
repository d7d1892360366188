"""The one implementation of the likelihood-field beam term (paper eq. 7-8) and its compiled scorer.

The model scores a laser scan ``z = {(r_k, phi_k, delta_k)}`` seen from a pose
``(x, y, theta)`` through per-beam terms of the endpoint's distance::

    e_k   = (x, y) + r_k * (cos(theta + phi_k), sin(theta + phi_k))      # beam endpoint
    d_k   = D_obst(e_k) if delta_k == 0 else D_lm(e_k)                   # distance raster lookup
    p_k   = z_hit * N(min(d_k, max_dist); 0, sigma_k) + z_rand / max_range
    term  = log p_k                                   # z_hit = 1, z_rand = 0: eq. 7 exactly

with ``sigma_k = sigma_range`` for plain beams and ``sigma_landmark`` for landmark beams (eq. 8).
:func:`beam_term` is that term, and the only place it is written (with its relative form
:func:`beam_penalty`, which the uniqueness engines sum). Since the term depends only on
the cell holding the endpoint, :func:`term_tables` tabulates it once per raster and landmark set,
and the compiled :func:`gather_sum` costs one endpoint, one bounds check and one gather per
pose x beam. Beams are combined by a sum of their tabulated values: the log-terms (the product
of the beam likelihoods, eq. 7) or, for AMCL's ad-hoc weighting, ``p_k³`` (the total weight is
then ``1 + Σ p_k³``; see docs/design.md, "The observation model").

Rasters (metres, distance between cell centres) are placed in the map frame by a
:class:`lmplace.types.Raster`; an endpoint off the raster scores ``d = max_dist``.

References
----------
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, MIT Press 2005, section 6.4 and table 6.3
(likelihood field). D. Meyer-Delius et al., ICRA 2011, eq. (7)-(8). nav2_amcl,
``LikelihoodFieldModel::sensorFunction`` (the ``1 + Σ p³`` combination).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from lmplace.types import Raster

__all__ = ["COMBINATIONS", "LOG_SQRT_2PI", "BeamBatch", "TermTable", "beam_batch",
           "beam_constant", "beam_penalty", "beam_term", "beam_value", "combine",
           "PARALLEL_MIN_POSES", "endpoint_cell", "gather_sum", "use_parallel",
           "local_poses", "local_poses_numpy", "log_likelihood", "log_likelihood_numpy",
           "penalty_scale", "term_tables"]

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

#: How beam terms are combined into a scan score: ``product`` (eq. 7: the sum of log-terms),
#: ``amcl`` (``log(1 + Σ p³)`` of unnormalized Gaussians, as nav2/AMCL's likelihood field) or
#: ``amcl-prob`` (``Σ log p`` of the same unnormalized mixtures, as nav2's
#: ``likelihood_field_prob`` without beam skipping).
COMBINATIONS = ("product", "amcl", "amcl-prob")


def beam_term(d_m, sigma_m: float, max_dist_m: float, *, z_hit: float = 1.0,
              z_rand: float = 0.0, max_range_m: float = 10.0,
              normalized: bool = True) -> np.ndarray:
    """Log-likelihood of one beam whose endpoint lies ``d_m`` from the nearest obstacle.

    ``log(z_hit · N(min(d, max_dist); 0, sigma) + z_rand / max_range)``; with the defaults
    (``z_hit = 1``, ``z_rand = 0``) exactly ``log N(min(d, d_max); 0, sigma)`` of eq. 7.
    ``normalized=False`` drops the Gaussian's normalizing constant (its peak is 1), as AMCL.

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics* (2005), table 6.3 (likelihood field).
    """
    d = np.minimum(np.asarray(d_m, dtype=np.float64), max_dist_m)
    log_n = -0.5 * (d / sigma_m) ** 2
    if normalized:
        log_n = log_n - math.log(sigma_m) - LOG_SQRT_2PI
    if z_rand == 0.0:
        return log_n + (math.log(z_hit) if z_hit != 1.0 else 0.0)
    return np.logaddexp(math.log(z_hit) + log_n if z_hit > 0 else -np.inf,
                        math.log(z_rand / max_range_m))


def beam_constant(sigma: float) -> float:
    """``log N(0; 0, sigma)``: the best score of a beam of the plain model."""
    return float(beam_term(0.0, sigma, 1.0))


def penalty_scale(sigma_m: float) -> float:
    """``1 / (2 sigma²)``: the factor of :func:`beam_penalty`."""
    return 1.0 / (2 * sigma_m * sigma_m)


def beam_penalty(d_m, sigma_m: float, max_dist_m: float) -> np.ndarray:
    """``min(d, max_dist)² / (2 sigma²)``: how far a beam of the plain model (eq. 7) scores
    below its best, ``beam_term(d) = beam_constant(sigma) - beam_penalty(d)`` (up to rounding).

    The uniqueness engines work with these *relative* terms: the fast engine tabulates them
    per cell (``pen_r``, ``pen_l``), the robust objectives per endpoint; this is the one place
    they are written.
    """
    d = np.minimum(np.asarray(d_m, dtype=np.float64), max_dist_m)
    return d * d * penalty_scale(sigma_m)


class TermTable(NamedTuple):
    """Tabulated beam values for :func:`gather_sum` (a named record for the numba kernel).

    ``values`` ``(2 * rows * cols,)``: plain-beam values (``D_obst``, ``sigma_range``) by flat
    cell id, then landmark-beam values (``D_lm``, ``sigma_landmark``) at offset ``rows * cols``.
    ``off_range`` / ``off_landmark``: the value of an endpoint off the raster.
    """

    values: np.ndarray
    off_range: float
    off_landmark: float
    rows: int
    cols: int


class BeamBatch(NamedTuple):
    """The beams of one scan prepared for :func:`gather_sum` (all finite), shape ``(K,)`` each:
    ranges in cell units, bearing cosines and sines, table offsets and off-raster values."""

    r_cells: np.ndarray
    cos_b: np.ndarray
    sin_b: np.ndarray
    offset: np.ndarray
    off_value: np.ndarray


def beam_value(d_m, sigma_m: float, max_dist_m: float, *, z_hit: float = 1.0,
               z_rand: float = 0.0, max_range_m: float = 10.0,
               combination: str = "product") -> np.ndarray:
    """What a scan score sums per beam: :func:`beam_term` (``product``; without the Gaussian's
    normalizer for ``amcl-prob``), or ``p³`` of the unnormalized mixture ``p`` (``amcl``);
    :func:`combine` turns the sum into the score."""
    if combination not in COMBINATIONS:
        raise ValueError(f"combination must be one of {COMBINATIONS}, got {combination!r}")
    amcl = combination == "amcl"
    t = beam_term(d_m, sigma_m, max_dist_m, z_hit=z_hit, z_rand=z_rand, max_range_m=max_range_m,
                  normalized=combination == "product")
    return np.exp(3.0 * t) if amcl else t


def combine(total: np.ndarray, combination: str = "product") -> np.ndarray:
    """The scan log-likelihood from the sum of :func:`beam_value` over its beams."""
    return np.log1p(total) if combination == "amcl" else total


def term_tables(obstacle_m: np.ndarray, landmark_m: np.ndarray, *, sigma_range_m: float,
                sigma_landmark_m: float, max_dist_m: float, z_hit: float = 1.0,
                z_rand: float = 0.0, max_range_m: float = 10.0,
                combination: str = "product") -> TermTable:
    """Per-cell :func:`beam_value` of the obstacle and landmark distance rasters."""
    kw = dict(max_dist_m=max_dist_m, z_hit=z_hit, z_rand=z_rand, max_range_m=max_range_m,
              combination=combination)
    obstacle_m = np.asarray(obstacle_m, dtype=np.float64)
    rows, cols = obstacle_m.shape
    values = np.concatenate([beam_value(obstacle_m.ravel(), sigma_range_m, **kw),
                             beam_value(np.asarray(landmark_m, dtype=np.float64).ravel(),
                                        sigma_landmark_m, **kw)])
    return TermTable(np.ascontiguousarray(values, dtype=np.float64),
                     float(beam_value(max_dist_m, sigma_range_m, **kw)),
                     float(beam_value(max_dist_m, sigma_landmark_m, **kw)), int(rows), int(cols))


def local_poses(raster: Raster, poses: np.ndarray) -> np.ndarray:
    """Poses ``(P, 3)`` in the raster's local frame, positions in cell units.

    Compiled; the same operations as :func:`local_poses_numpy` (``Raster.to_local``, then the
    division by the resolution), so the values are equal bit for bit.
    """
    poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(poses)
    yaw = raster.yaw_rad
    c, s = (float(np.cos(yaw)), float(np.sin(yaw))) if yaw != 0.0 else (1.0, 0.0)
    _local_poses(poses, float(raster.origin_x_m), float(raster.origin_y_m), float(yaw), c, s,
                 yaw != 0.0, float(raster.resolution_m), out)
    return out


def local_poses_numpy(raster: Raster, poses: np.ndarray) -> np.ndarray:
    """:func:`local_poses` in plain numpy (the reference)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(poses)
    out[:, :2] = raster.to_local(poses[:, :2]) / raster.resolution_m
    out[:, 2] = poses[:, 2] - raster.yaw_rad
    return out


@numba.njit(cache=True, nogil=True)
def _local_poses(poses, ox, oy, yaw, c, s, rotate, resolution, out):
    for i in range(poses.shape[0]):
        dx = poses[i, 0] - ox
        dy = poses[i, 1] - oy
        if rotate:  # Raster.to_local: (c dx + s dy, -s dx + c dy)
            out[i, 0] = (c * dx + s * dy) / resolution
            out[i, 1] = (-s * dx + c * dy) / resolution
        else:
            out[i, 0] = dx / resolution
            out[i, 1] = dy / resolution
        out[i, 2] = poses[i, 2] - yaw


def beam_batch(raster: Raster, table: TermTable, ranges_m, bearings_rad, landmark) -> BeamBatch:
    """:class:`BeamBatch` of finite beams ``(K,)`` for ``table`` on ``raster``."""
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    if not np.all(np.isfinite(ranges_m)):
        raise ValueError("the compiled scorer needs finite ranges; drop no-return beams first")
    bearings = np.asarray(bearings_rad, dtype=np.float64)
    lm = np.asarray(landmark, dtype=bool)
    return BeamBatch(ranges_m / raster.resolution_m, np.cos(bearings), np.sin(bearings),
                     np.where(lm, table.rows * table.cols, 0).astype(np.int64),
                     np.where(lm, table.off_landmark, table.off_range).astype(np.float64))


#: Below this many poses :func:`gather_sum` runs its serial kernel: starting and joining the
#: worker threads costs more than the second core saves on a few thousand poses, and on a
#: loaded machine a parallel region waits for every thread (docs/localization.md, "Speed").
PARALLEL_MIN_POSES = 5000


@numba.njit(fastmath=True, cache=True, nogil=True, boundscheck=False, inline="always")
def _pose_sum(x, y, theta, beams, values, rows, cols):
    """Sum over ``beams`` of the tabulated value at each endpoint from one local pose (cells):
    the body of both scorers, so that the serial and the parallel kernel give the same bits."""
    c = math.cos(theta)
    s = math.sin(theta)
    acc = 0.0
    for k in range(beams.r_cells.shape[0]):
        r = beams.r_cells[k]
        ex = x + r * (c * beams.cos_b[k] - s * beams.sin_b[k])
        ey = y + r * (s * beams.cos_b[k] + c * beams.sin_b[k])
        v = beams.off_value[k]
        if ex >= 0.0 and ey >= 0.0:
            col = int(ex)
            row = int(ey)
            if col < cols and row < rows:
                v = values[beams.offset[k] + row * cols + col]
        acc += v
    return acc


@numba.njit(parallel=True, fastmath=True, cache=True, nogil=True, boundscheck=False)
def _gather_sum(local, beams, table, out):
    values = table.values
    rows = table.rows
    cols = table.cols
    for p in numba.prange(local.shape[0]):
        out[p] = _pose_sum(local[p, 0], local[p, 1], local[p, 2], beams, values, rows, cols)


@numba.njit(fastmath=True, cache=True, nogil=True, boundscheck=False)
def _gather_sum_serial(local, beams, table, out):
    """:func:`_gather_sum` on the calling thread (no thread start-up: small particle sets)."""
    values = table.values
    rows = table.rows
    cols = table.cols
    for p in range(local.shape[0]):
        out[p] = _pose_sum(local[p, 0], local[p, 1], local[p, 2], beams, values, rows, cols)


def use_parallel(n_poses: int) -> bool:
    """Whether :func:`gather_sum` takes the parallel kernel for ``n_poses`` poses: at least
    :data:`PARALLEL_MIN_POSES` of them and more than one numba thread."""
    return n_poses >= PARALLEL_MIN_POSES and numba.get_num_threads() > 1


def gather_sum(raster: Raster, table: TermTable, poses: np.ndarray, beams: BeamBatch,
               out: np.ndarray | None = None) -> np.ndarray:
    """Sum over beams of the tabulated value at each beam's endpoint, ``(P,)`` (compiled;
    parallel over poses from :data:`PARALLEL_MIN_POSES` poses, serial below: the same values
    bit for bit)."""
    local = local_poses(raster, poses)
    if out is None:
        out = np.empty(len(local), dtype=np.float64)
    (_gather_sum if use_parallel(len(local)) else _gather_sum_serial)(local, beams, table, out)
    return out


def log_likelihood(raster: Raster, table: TermTable, poses: np.ndarray, ranges_m: np.ndarray,
                   bearings_rad: np.ndarray, landmark: np.ndarray,
                   out: np.ndarray | None = None) -> np.ndarray:
    """:func:`gather_sum` of finite beams ``(K,)`` for poses ``(P, 3)``."""
    return gather_sum(raster, table, poses, beam_batch(raster, table, ranges_m, bearings_rad,
                                                       landmark), out)


def log_likelihood_numpy(raster: Raster, table: TermTable, poses: np.ndarray,
                         ranges_m: np.ndarray, bearings_rad: np.ndarray,
                         landmark: np.ndarray) -> np.ndarray:
    """The same sum in plain vectorized numpy (map-frame endpoints, :meth:`Raster.cell_of`),
    ``(P,)``: the baseline the compiled scorer is benchmarked against."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    lm = np.asarray(landmark, dtype=bool)
    a = poses[:, 2:3] + np.asarray(bearings_rad, dtype=np.float64)[None, :]
    ends = np.stack([poses[:, 0:1] + ranges_m * np.cos(a),
                     poses[:, 1:2] + ranges_m * np.sin(a)], -1)
    row, col, inside = raster.cell_of(ends)
    flat = np.where(inside, row * table.cols + col, 0) + np.where(lm, table.rows * table.cols,
                                                                   0)[None, :]
    off = np.where(lm, table.off_landmark, table.off_range)[None, :]
    return np.where(inside, table.values[flat], off).sum(axis=1)


@numba.njit(cache=True, inline="always")
def endpoint_cell(ex, ey, origin_x, origin_y, cos_yaw, sin_yaw, yaw_is_zero, resolution, rows,
                  cols):
    """Flat id of the raster cell holding map-frame point ``(ex, ey)``, ``-1`` when off the raster.

    Same arithmetic as :meth:`lmplace.types.Raster.cell_of` (used by the fast uniqueness
    engine's kernels).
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
