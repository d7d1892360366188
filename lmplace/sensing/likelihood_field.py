"""The likelihood-field laser model with landmark detection (paper section VI, eq. 7-8).

A scan is ``n_beams`` beams spread evenly across ``fov_deg`` centred on the heading. Each beam
returns a range (``inf``: nothing within ``max_range_m``) and a flag ``delta`` telling whether the
beam hit a landmark. The log-likelihood of a scan from a pose is the sum over beams with a return
of ``log N(min(d, max_dist_m); 0, sigma)``, where ``d`` is the distance from the beam's endpoint
to the nearest obstacle (plain beams, ``sigma = sigma_range_m``) or to the nearest landmark
(landmark beams, ``sigma = sigma_landmark_m``). The normalizing constant of each term is included.

Range convention of ideal scans: the map's working-grid ray caster returns the midpoint of the
ray's segment inside the hit cell, so the endpoint lies strictly inside the hit cell and scores
``d = 0`` at the true pose (the hit cell is an obstacle, and a landmark when ``delta = 1``).

References
----------
D. Meyer-Delius, M. Beinhofer, A. Kleiner, W. Burgard, ICRA 2011, eq. (7)-(8).
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, 2005, section 6.4.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, SensorModel
from lmplace.sensing._kernels import beam_constant, log_likelihood_field
from lmplace.types import Scan, ScanBatch

__all__ = ["LikelihoodFieldSensor", "beam_bearings"]


def _positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a number > 0, got {value!r}", field=name) from None
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"expected a number > 0, got {value!r}", field=name)
    return value


def _rate(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a probability in [0, 1], got {value!r}", field=name) from None
    if not (0.0 <= value <= 1.0):
        raise InputError(f"expected a probability in [0, 1], got {value!r}", field=name)
    return value


def beam_bearings(fov_deg: float, n_beams: int) -> np.ndarray:
    """Bearings ``(n_beams,)`` (radians, relative to the heading), evenly spread and centred.

    For ``fov_deg < 360`` the first and last beam lie on the edges ``-fov/2`` and ``+fov/2``
    (one beam: straight ahead). For a full circle the spacing is ``360° / n_beams`` and the
    beams are centred on the heading (the duplicate endpoint is not repeated).
    """
    fov = math.radians(fov_deg)
    k = np.arange(n_beams, dtype=np.float64) - (n_beams - 1) / 2.0
    if fov_deg >= 360.0:
        return k * (2.0 * math.pi / n_beams)
    if n_beams == 1:
        return np.zeros(1)
    return k * (fov / (n_beams - 1))


class LikelihoodFieldSensor(SensorModel):
    """Laser range finder with landmark (reflectivity) detection, likelihood-field model.

    Parameters
    ----------
    fov_deg : float
        Field of view, degrees, in ``(0, 360]``.
    n_beams : int
        Beams per scan, ``>= 1``.
    max_range_m : float
        Range limit, metres; beams with nothing within it return ``inf`` and are skipped.
    sigma_range_m, sigma_landmark_m : float
        Standard deviations of the plain-beam and landmark-beam terms, metres (> 0).
    max_dist_m : float
        Endpoint distances are clamped to this, metres (> 0).
    range_noise_m : float
        Standard deviation of the Gaussian range noise of :meth:`simulate`, metres (>= 0).
    false_negative_rate : float
        Probability that :meth:`simulate` reports a landmark beam as a plain one.
    false_positive_rate : float
        Probability that :meth:`simulate` reports a plain beam (with a return) as a landmark.
    """

    likelihood_field: ClassVar[bool] = True
    name: ClassVar[str] = "likelihood-field"

    def __init__(self, fov_deg: float = 180.0, n_beams: int = 61, max_range_m: float = 10.0,
                 sigma_range_m: float = 0.25, sigma_landmark_m: float = 0.25,
                 max_dist_m: float = 2.0, range_noise_m: float = 0.05,
                 false_negative_rate: float = 0.05, false_positive_rate: float = 0.01):
        try:
            whole = not isinstance(n_beams, bool) and float(n_beams).is_integer()
        except (TypeError, ValueError):
            whole = False
        if not whole or n_beams < 1:
            raise InputError(f"expected a whole number >= 1, got {n_beams!r}", field="n_beams")
        try:
            fov = float(fov_deg)
        except (TypeError, ValueError):
            raise InputError(f"expected degrees in (0, 360], got {fov_deg!r}",
                             field="fov_deg") from None
        if not (0.0 < fov <= 360.0):
            raise InputError(f"expected degrees in (0, 360], got {fov_deg!r}", field="fov_deg")
        self.fov_deg = fov
        self.n_beams = int(n_beams)
        self.max_range_m = _positive("max_range_m", max_range_m)
        self.sigma_range_m = _positive("sigma_range_m", sigma_range_m)
        self.sigma_landmark_m = _positive("sigma_landmark_m", sigma_landmark_m)
        self.max_dist_m = _positive("max_dist_m", max_dist_m)
        try:
            noise = float(range_noise_m)
        except (TypeError, ValueError):
            noise = math.nan
        if not (math.isfinite(noise) and noise >= 0):
            raise InputError(f"expected a number >= 0, got {range_noise_m!r}",
                             field="range_noise_m")
        self.range_noise_m = noise
        self.false_negative_rate = _rate("false_negative_rate", false_negative_rate)
        self.false_positive_rate = _rate("false_positive_rate", false_positive_rate)
        self.bearings_rad = beam_bearings(self.fov_deg, self.n_beams)
        self.bearings_rad.setflags(write=False)

    def __repr__(self) -> str:
        return (f"LikelihoodFieldSensor(fov_deg={self.fov_deg:g}, n_beams={self.n_beams}, "
                f"max_range_m={self.max_range_m:g}, sigma_range_m={self.sigma_range_m:g}, "
                f"sigma_landmark_m={self.sigma_landmark_m:g}, max_dist_m={self.max_dist_m:g})")

    # -- per-beam constants -----------------------------------------------------------------
    @property
    def const_range(self) -> float:
        """``log N(0; 0, sigma_range_m)``: the best score of a plain beam."""
        return beam_constant(self.sigma_range_m)

    @property
    def const_landmark(self) -> float:
        """``log N(0; 0, sigma_landmark_m)``: the best score of a landmark beam."""
        return beam_constant(self.sigma_landmark_m)

    # -- SensorModel ------------------------------------------------------------------------
    def _cast(self, map: MapModel, poses: np.ndarray, working: bool):
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n, k = len(poses), self.n_beams
        origins = np.repeat(poses[:, :2], k, axis=0)
        angles = (poses[:, 2:3] + self.bearings_rad[None, :]).ravel()
        ranges, hits = map.raycast(origins, angles, self.max_range_m, working=working)
        ranges = np.asarray(ranges, dtype=np.float64).reshape(n, k).copy()
        hits = np.asarray(hits, dtype=np.int64).reshape(n, k).copy()
        ranges[hits < 0] = np.inf
        hits[~np.isfinite(ranges)] = -1
        return ranges, hits

    def ideal_scans(self, map: MapModel, poses: np.ndarray,
                    landmark_ids: np.ndarray = ()) -> ScanBatch:
        """Most likely scans z^{x*} at ``poses`` ``(S, 3)`` on the map's working grid.

        ``landmark[s, k]`` is True when beam ``k`` hits a site in ``landmark_ids``.
        """
        ranges, hits = self._cast(map, poses, working=True)
        lm = np.isin(hits, np.asarray(landmark_ids, dtype=np.int64)) & (hits >= 0)
        return ScanBatch(ranges, hits, lm, self.bearings_rad.copy())

    def log_likelihood(self, map: MapModel, landmark_ids: np.ndarray, scan: Scan,
                       poses: np.ndarray, *, working: bool = False) -> np.ndarray:
        """``log p(scan | pose, m)`` ``(P,)`` for poses ``(P, 3)`` (eq. 7-8, with constants).

        Uses the map's distance rasters through the compiled kernel
        :func:`lmplace.sensing._kernels.log_likelihood_field`; maps without rasters fall back
        to point queries (:meth:`MapModel.obstacle_distance` / ``landmark_distance``).
        """
        poses = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        ranges = np.ascontiguousarray(scan.ranges, dtype=np.float64)
        bearings = np.ascontiguousarray(scan.bearings_rad, dtype=np.float64)
        flags = np.ascontiguousarray(scan.landmark, dtype=np.bool_)
        if not (ranges.shape == bearings.shape == flags.shape):
            raise ValueError("scan ranges, bearings and landmark flags must have equal shapes")
        landmark_ids = np.asarray(landmark_ids, dtype=np.int64).ravel()
        grid = map.distance_grid(working=working)
        if grid is not None:
            lm = None
            if len(landmark_ids):
                lm = map.landmark_distance_grid(landmark_ids, working=working)
            if lm is None:
                lm = np.full(grid.obstacle_m.shape, np.inf)
            r = grid.raster
            return log_likelihood_field(
                poses, ranges, bearings, flags,
                np.ascontiguousarray(grid.obstacle_m, dtype=np.float64),
                np.ascontiguousarray(lm, dtype=np.float64),
                float(r.origin_x_m), float(r.origin_y_m), float(r.yaw_rad),
                float(r.resolution_m), self.sigma_range_m, self.sigma_landmark_m,
                self.max_dist_m)
        return self._log_likelihood_points(map, landmark_ids, ranges, bearings, flags, poses,
                                           working)

    def _log_likelihood_points(self, map, landmark_ids, ranges, bearings, flags, poses,
                               working) -> np.ndarray:
        valid = np.isfinite(ranges)
        r, b, f = ranges[valid], bearings[valid], flags[valid]
        ang = poses[:, 2:3] + b[None, :]
        ends = np.stack([poses[:, 0:1] + r * np.cos(ang), poses[:, 1:2] + r * np.sin(ang)], -1)
        pts = ends.reshape(-1, 2)
        d_obst = np.asarray(map.obstacle_distance(pts, working=working)).reshape(ends.shape[:2])
        if len(landmark_ids):
            d_lm = np.asarray(map.landmark_distance(pts, landmark_ids, working=working))
            d_lm = d_lm.reshape(ends.shape[:2])
        else:
            d_lm = np.full(ends.shape[:2], np.inf)
        d = np.minimum(np.where(f[None, :], d_lm, d_obst), self.max_dist_m)
        sig = np.where(f, self.sigma_landmark_m, self.sigma_range_m)
        const = np.where(f, self.const_landmark, self.const_range)
        return (const[None, :] - d * d / (2.0 * sig[None, :] ** 2)).sum(axis=1)

    def simulate(self, map: MapModel, landmark_ids: np.ndarray, pose: np.ndarray,
                 rng: np.random.Generator) -> Scan:
        """A noisy scan from a continuous pose ``(3,)`` at the map's full fidelity.

        Ranges get Gaussian noise (``range_noise_m``, clipped at 0); beams whose noisy range
        exceeds ``max_range_m`` or that hit nothing return ``inf``. A landmark beam is reported
        as plain with probability ``false_negative_rate``; a plain beam with a return is
        reported as a landmark with probability ``false_positive_rate``.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        pose = np.asarray(pose, dtype=np.float64).reshape(1, 3)
        ranges, hits = self._cast(map, pose, working=False)
        ranges, hits = ranges[0], hits[0]
        ids = np.asarray(landmark_ids, dtype=np.int64)
        truth = np.isin(hits, ids) & (hits >= 0)
        hit = np.isfinite(ranges)
        noisy = ranges.copy()
        if self.range_noise_m > 0:
            noisy[hit] = np.maximum(ranges[hit] + rng.normal(0.0, self.range_noise_m,
                                                            int(hit.sum())), 0.0)
        noisy[noisy > self.max_range_m] = np.inf
        u = rng.random(len(ranges))
        reported = np.where(truth, u >= self.false_negative_rate,
                            hit & (u < self.false_positive_rate))
        reported &= np.isfinite(noisy)
        return Scan(noisy, reported, self.bearings_rad.copy(), hits)
