"""A simulated laser range finder with landmark (reflectivity) detection: what every laser sensor
model shares (beam geometry, ideal scans, noisy simulation); the observation model is the
subclass's :meth:`~lmplace.interfaces.SensorModel.evaluator`.

A scan is ``n_beams`` beams spread evenly across ``fov_deg`` centred on the heading. Each beam
returns a range (``inf``: nothing within ``max_range_m``) and a flag ``delta`` telling whether the
beam hit a landmark.

Range convention of ideal scans: the map's working-grid ray caster returns the midpoint of the
ray's segment inside the hit cell, so the endpoint lies strictly inside the hit cell (the hit
cell is an obstacle, and a landmark when ``delta = 1``).
"""

from __future__ import annotations

import math

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, SensorModel
from lmplace.types import Scan, ScanBatch

__all__ = ["LaserSensor", "beam_bearings"]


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


class LaserSensor(SensorModel):
    """Beam geometry, ideal scans and :meth:`simulate` of a laser with landmark detection.

    Parameters
    ----------
    fov_deg : float
        Field of view, degrees, in ``(0, 360]``.
    n_beams : int
        Beams per scan, ``>= 1``.
    max_range_m : float
        Range limit, metres; beams with nothing within it return ``inf`` and are skipped.
    range_noise_m : float
        Standard deviation of the Gaussian range noise of :meth:`simulate`, metres (>= 0).
    false_negative_rate : float
        Probability that :meth:`simulate` reports a landmark beam as a plain one.
    false_positive_rate : float
        Probability that :meth:`simulate` reports a plain beam (with a return) as a landmark.
    """

    def __init__(self, fov_deg: float = 180.0, n_beams: int = 61, max_range_m: float = 10.0,
                 range_noise_m: float = 0.05, false_negative_rate: float = 0.05,
                 false_positive_rate: float = 0.01):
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

    def cast(self, map: MapModel, poses: np.ndarray, *, working: bool,
             max_range_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(ranges, hit_ids)`` ``(P, K)`` of this sensor's beams from poses ``(P, 3)``
        (``inf`` / ``-1`` for no return within ``max_range_m``, default the sensor's)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n, k = len(poses), self.n_beams
        origins = np.repeat(poses[:, :2], k, axis=0)
        angles = (poses[:, 2:3] + self.bearings_rad[None, :]).ravel()
        limit = self.max_range_m if max_range_m is None else float(max_range_m)
        ranges, hits = map.raycast(origins, angles, limit, working=working)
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
        ranges, hits = self.cast(map, poses, working=True)
        lm = np.isin(hits, np.asarray(landmark_ids, dtype=np.int64)) & (hits >= 0)
        return ScanBatch(ranges, hits, lm, self.bearings_rad.copy())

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
        ranges, hits = self.cast(map, pose, working=False)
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
