"""A ray-cast beam model with landmark detection: a second sensor model, added as a plugin.

Where the likelihood field scores a beam by the distance from its endpoint to the nearest
obstacle, the beam model casts the ray from the pose and compares the measured range ``r`` with
the expected one ``r*`` (Thrun et al., table 6.1, with the hit and random components)::

    p_range = z_hit · N(r; r*, sigma_hit) + z_rand / max_range       (r* = inf: no hit expected)
    p_flag  = 1 - fn   if delta and the ray hits a landmark     fn   if not delta and it does
              fp       if delta and it hits none                1-fp if not delta and it hits none
    log p(z | x) = Σ_k log p_range + log p_flag

``fn`` / ``fp`` are the sensor's detection error rates (floored at 1e-3 so that one wrong flag
cannot make a pose impossible). The range term is lmplace's own per-beam term
(:func:`lmplace.sensing.beam_term` with ``d = |r - r*|``), so the mixture means the same as for
the likelihood field. There are no distance rasters to exploit: the fast uniqueness engine
refuses this sensor and says to use ``--engine reference``.

References
----------
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, MIT Press 2005, section 6.3, table 6.1.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, ScanEvaluator
from lmplace.sensing import beam_term
from lmplace.sensing.laser import LaserSensor
from lmplace.types import Scan

__all__ = ["BeamModelEvaluator", "BeamModelSensor"]

#: Smallest detection probability (one wrong flag costs at most log(1e-3) = -6.9 nats).
MIN_DETECTION_P = 1e-3


class BeamModelEvaluator(ScanEvaluator):
    """Scores one scan from many poses by casting each beam (module docstring)."""

    def __init__(self, sensor: BeamModelSensor, map: MapModel, landmark_ids=(), *,
                 working: bool = False, **weighting):
        super().__init__(**weighting)
        self.sensor, self.map, self.working = sensor, map, bool(working)
        self.landmark_ids = np.unique(np.asarray(landmark_ids, dtype=np.int64).ravel())
        self._cache: tuple[bytes, tuple[np.ndarray, np.ndarray]] | None = None

    def expected(self, poses: np.ndarray, bearings: np.ndarray):
        """``(ranges, hit_ids)`` ``(P, K)`` of rays from ``poses`` along ``bearings`` (cached
        for the last poses: the reference engine scores every ideal scan from the same states)."""
        key = poses.tobytes() + bearings.tobytes()
        if self._cache is None or self._cache[0] != key:
            n, k = len(poses), len(bearings)
            origins = np.repeat(poses[:, :2], k, axis=0)
            angles = (poses[:, 2:3] + bearings[None, :]).ravel()
            r, h = self.map.raycast(origins, angles, self.max_range_m, working=self.working)
            r = np.asarray(r, dtype=np.float64).reshape(n, k)
            h = np.asarray(h, dtype=np.int64).reshape(n, k)
            self._cache = (key, (np.where(h >= 0, r, np.inf), h))
        return self._cache[1]

    def log_likelihood(self, scan: Scan, poses: np.ndarray) -> np.ndarray:
        poses = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        bearings = np.ascontiguousarray(scan.bearings_rad, dtype=np.float64)
        flags = np.asarray(scan.landmark, dtype=bool)
        expected, hits = self.expected(poses, bearings)
        valid = np.isfinite(ranges)
        d = np.abs(ranges[None, valid] - expected[:, valid])  # inf where no hit is expected
        log_range = beam_term(d, self.sensor.sigma_hit_m, math.inf, z_hit=self.z_hit,
                              z_rand=self.z_rand, max_range_m=self.max_range_m)
        s = self.sensor
        fn = min(max(s.false_negative_rate, MIN_DETECTION_P), 1 - MIN_DETECTION_P)
        fp = min(max(s.false_positive_rate, MIN_DETECTION_P), 1 - MIN_DETECTION_P)
        on_landmark = np.isin(hits[:, valid], self.landmark_ids) & (hits[:, valid] >= 0)
        flag = flags[None, valid]
        p_flag = np.where(on_landmark, np.where(flag, 1 - fn, fn), np.where(flag, fp, 1 - fp))
        return (log_range + np.log(p_flag)).sum(axis=1)


class BeamModelSensor(LaserSensor):
    """The laser of :class:`lmplace.sensing.laser.LaserSensor` with the beam model above.

    Parameters
    ----------
    sigma_hit_m : float
        Standard deviation of the measured range around the expected one, metres (> 0).
    **laser
        ``fov_deg``, ``n_beams``, ``max_range_m``, ``range_noise_m``, ``false_negative_rate``,
        ``false_positive_rate`` (as the likelihood-field sensor).
    """

    name: ClassVar[str] = "ray-beam"

    def __init__(self, sigma_hit_m: float = 0.2, **laser):
        super().__init__(**laser)
        try:
            sigma = float(sigma_hit_m)
        except (TypeError, ValueError):
            sigma = math.nan
        if not (math.isfinite(sigma) and sigma > 0):
            raise InputError(f"expected a number > 0, got {sigma_hit_m!r}", field="sigma_hit_m")
        self.sigma_hit_m = sigma

    def evaluator(self, map: MapModel, landmark_ids=(), *, working: bool = False,
                  z_hit: float = 1.0, z_rand: float = 0.0, max_range_m: float | None = None,
                  temperature: float = 1.0, combination: str = "product") -> BeamModelEvaluator:
        return BeamModelEvaluator(self, map, landmark_ids, working=working, z_hit=z_hit,
                                  z_rand=z_rand, temperature=temperature,
                                  combination=combination,
                                  max_range_m=self.max_range_m if max_range_m is None
                                  else max_range_m)
