"""The likelihood-field laser model with landmark detection (paper section VI, eq. 7-8).

The log-likelihood of a scan from a pose is the sum over beams with a return of
``log N(min(d, max_dist_m); 0, sigma)``, where ``d`` is the distance from the beam's endpoint
to the nearest obstacle (plain beams, ``sigma = sigma_range_m``) or to the nearest landmark
(landmark beams, ``sigma = sigma_landmark_m``). The normalizing constant of each term is included.
The per-beam term, optionally mixed with a uniform component (``z_hit``, ``z_rand``) and combined
as AMCL does (``combination="amcl"``), is :func:`lmplace.sensing._kernels.beam_term`; the scan
score is divided by a ``temperature`` (docs/design.md, "The observation model").

:class:`LikelihoodFieldEvaluator` is the sensor's weighting function: on maps with distance
rasters it tabulates the per-cell beam values once and scores poses with the compiled gather
kernel; on maps without rasters (e.g. Open3D meshes) it queries the map's distances at the
endpoints. Both paths evaluate the same :func:`~lmplace.sensing._kernels.beam_value`.

References
----------
D. Meyer-Delius, M. Beinhofer, A. Kleiner, W. Burgard, ICRA 2011, eq. (7)-(8).
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, 2005, section 6.4, table 6.3.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from lmplace.interfaces import GaussianField, MapModel, ScanEvaluator
from lmplace.sensing._kernels import (
    COMBINATIONS,
    beam_batch,
    beam_constant,
    beam_value,
    combine,
    gather_sum,
    term_tables,
)
from lmplace.sensing.laser import LaserSensor, _positive, beam_bearings
from lmplace.types import Scan

__all__ = ["LikelihoodFieldEvaluator", "LikelihoodFieldSensor", "beam_bearings"]


class LikelihoodFieldEvaluator(ScanEvaluator):
    """Scores one scan from many poses with the Gaussian likelihood field (eq. 7-8).

    Parameters
    ----------
    field : GaussianField
        ``sigma_range_m``, ``sigma_landmark_m``, ``max_dist_m``.
    map : MapModel
    landmark_ids : array_like of int
        Installed landmark sites (the landmark distance field).
    working : bool
        Use the map's working representation (uniqueness) or its full fidelity (localization).
    z_hit, z_rand, max_range_m, temperature, combination
        See :class:`~lmplace.interfaces.ScanEvaluator`.
    method : {"auto", "tables", "points"}
        ``tables``: the compiled gather kernel on the map's distance rasters (``auto`` when the
        map has them); ``points``: the map's point queries (``auto`` otherwise).

    Attributes
    ----------
    method : str
        The path in use.
    """

    combinations: ClassVar[tuple[str, ...]] = COMBINATIONS

    def __init__(self, field: GaussianField, map: MapModel, landmark_ids=(), *,
                 working: bool = False, z_hit: float = 1.0, z_rand: float = 0.0,
                 max_range_m: float = 10.0, temperature: float = 1.0,
                 combination: str = "product", method: str = "auto"):
        super().__init__(z_hit=z_hit, z_rand=z_rand, max_range_m=max_range_m,
                         temperature=temperature, combination=combination)
        self.field = GaussianField(*(float(v) for v in field))
        self.map = map
        self.working = bool(working)
        self.landmark_ids = np.unique(np.asarray(landmark_ids, dtype=np.int64).ravel())
        self._values = dict(z_hit=self.z_hit, z_rand=self.z_rand, max_range_m=self.max_range_m,
                            combination=self.combination)
        grid = map.distance_grid(working=self.working) if method != "points" else None
        if method not in ("auto", "tables", "points"):
            raise ValueError(f"method must be auto, tables or points, got {method!r}")
        if method == "tables" and grid is None:
            raise ValueError("method 'tables' needs a map with distance rasters")
        self.method = "tables" if grid is not None else "points"
        if grid is not None:
            self.raster = grid.raster
            lm = None
            if len(self.landmark_ids):
                lm = map.landmark_distance_grid(self.landmark_ids, working=self.working)
            if lm is None:
                lm = np.full(grid.obstacle_m.shape, np.inf)
            self.table = term_tables(grid.obstacle_m, lm, **self.field._asdict(),
                                     **self._values)

    def __repr__(self) -> str:
        return (f"LikelihoodFieldEvaluator({self.method}, {len(self.landmark_ids)} landmarks, "
                f"z_hit={self.z_hit:g}, z_rand={self.z_rand:g}, T={self.temperature:g}, "
                f"{self.combination})")

    def log_likelihood(self, scan: Scan, poses: np.ndarray) -> np.ndarray:
        """``log p(scan | pose, m)`` ``(P,)`` for poses ``(P, 3)`` (before the temperature)."""
        poses = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        bearings = np.asarray(scan.bearings_rad, dtype=np.float64)
        flags = np.asarray(scan.landmark, dtype=bool)
        if not (ranges.shape == bearings.shape == flags.shape):
            raise ValueError("scan ranges, bearings and landmark flags must have equal shapes")
        valid = np.isfinite(ranges)
        r, b, f = ranges[valid], bearings[valid], flags[valid]
        if self.method == "tables":
            total = gather_sum(self.raster, self.table, poses,
                               beam_batch(self.raster, self.table, r, b, f))
        else:
            total = self._point_sum(r, b, f, poses)
        return combine(total, self.combination)

    def _point_sum(self, r, b, f, poses) -> np.ndarray:
        """Sum of beam values with the map's point distance queries (maps without rasters)."""
        if len(r) == 0:
            return np.zeros(len(poses))
        ang = poses[:, 2:3] + b[None, :]
        ends = np.stack([poses[:, 0:1] + r * np.cos(ang), poses[:, 1:2] + r * np.sin(ang)], -1)
        pts = ends.reshape(-1, 2)
        shape = ends.shape[:2]
        d_obst = np.asarray(self.map.obstacle_distance(pts, working=self.working),
                            dtype=np.float64).reshape(shape)
        if len(self.landmark_ids) and f.any():
            d_lm = np.asarray(self.map.landmark_distance(pts, self.landmark_ids,
                                                         working=self.working),
                              dtype=np.float64).reshape(shape)
        else:
            d_lm = np.full(shape, np.inf)
        fld = self.field
        values = np.where(f[None, :],
                          beam_value(d_lm, fld.sigma_landmark_m, fld.max_dist_m, **self._values),
                          beam_value(d_obst, fld.sigma_range_m, fld.max_dist_m, **self._values))
        return values.sum(axis=1)


class LikelihoodFieldSensor(LaserSensor):
    """Laser range finder with landmark (reflectivity) detection, likelihood-field model.

    Parameters
    ----------
    fov_deg, n_beams, max_range_m, range_noise_m, false_negative_rate, false_positive_rate
        The laser (:class:`lmplace.sensing.laser.LaserSensor`).
    sigma_range_m, sigma_landmark_m : float
        Standard deviations of the plain-beam and landmark-beam terms, metres (> 0).
    max_dist_m : float
        Endpoint distances are clamped to this, metres (> 0).
    """

    name: ClassVar[str] = "likelihood-field"

    def __init__(self, fov_deg: float = 180.0, n_beams: int = 61, max_range_m: float = 10.0,
                 sigma_range_m: float = 0.25, sigma_landmark_m: float = 0.25,
                 max_dist_m: float = 2.0, range_noise_m: float = 0.05,
                 false_negative_rate: float = 0.05, false_positive_rate: float = 0.01):
        super().__init__(fov_deg=fov_deg, n_beams=n_beams, max_range_m=max_range_m,
                         range_noise_m=range_noise_m, false_negative_rate=false_negative_rate,
                         false_positive_rate=false_positive_rate)
        self.sigma_range_m = _positive("sigma_range_m", sigma_range_m)
        self.sigma_landmark_m = _positive("sigma_landmark_m", sigma_landmark_m)
        self.max_dist_m = _positive("max_dist_m", max_dist_m)

    def __repr__(self) -> str:
        return (f"LikelihoodFieldSensor(fov_deg={self.fov_deg:g}, n_beams={self.n_beams}, "
                f"max_range_m={self.max_range_m:g}, sigma_range_m={self.sigma_range_m:g}, "
                f"sigma_landmark_m={self.sigma_landmark_m:g}, max_dist_m={self.max_dist_m:g})")

    @property
    def const_range(self) -> float:
        """``log N(0; 0, sigma_range_m)``: the best score of a plain beam."""
        return beam_constant(self.sigma_range_m)

    @property
    def const_landmark(self) -> float:
        """``log N(0; 0, sigma_landmark_m)``: the best score of a landmark beam."""
        return beam_constant(self.sigma_landmark_m)

    def gaussian_field(self) -> GaussianField:
        """``(sigma_range_m, sigma_landmark_m, max_dist_m)``: this model is eq. 7-8."""
        return GaussianField(self.sigma_range_m, self.sigma_landmark_m, self.max_dist_m)

    def evaluator(self, map: MapModel, landmark_ids=(), *, working: bool = False,
                  z_hit: float = 1.0, z_rand: float = 0.0, max_range_m: float | None = None,
                  temperature: float = 1.0, combination: str = "product",
                  method: str = "auto") -> LikelihoodFieldEvaluator:
        """The weighting function on ``map`` (:class:`LikelihoodFieldEvaluator`)."""
        return LikelihoodFieldEvaluator(
            self.gaussian_field(), map, landmark_ids, working=working, z_hit=z_hit,
            z_rand=z_rand, max_range_m=self.max_range_m if max_range_m is None else max_range_m,
            temperature=temperature, combination=combination, method=method)
