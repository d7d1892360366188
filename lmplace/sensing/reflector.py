"""A laser reflector scanner: landmark-only observations (range and bearing to each reflector).

AGV reflector navigation uses 360° scanners that report, per scan, the range and bearing of
every retro-reflector they detect; the reflectors all look alike. This module is that sensor
(docs/reflectors.md):

* **Reflectors.** A landmark site (an occupied working cell) holds one reflector at a point on
  its wall face with an outward normal (:class:`Reflectors`, :func:`site_reflectors`; a layout
  file may give both explicitly).
* **Detection.** A reflector is detected from a pose when it is within ``max_range_m``, inside
  the field of view ``fov_deg``, seen from the side its normal faces within
  ``incidence_limit_deg`` of the normal, in line of sight (the ray to it reaches its wall on
  the map's full fidelity), and at least ``min_separation_deg`` in bearing from every other
  such reflector (closer ones merge into one blob and are not resolved, so neither is
  reported). :func:`visibility` gives the reason for every (pose, reflector) pair.
* **Noise.** :meth:`ReflectorSensor.simulate` adds Gaussian range and bearing noise, drops a
  detected reflector with probability ``false_negative_rate`` (detection probability
  ``p_D = 1 - false_negative_rate``) and reports false reflectors (shiny surfaces): each probe
  beam that hits a plain wall does so with probability ``false_positive_rate``.
* **Likelihood.** With indistinguishable reflectors the association is unknown; the evaluator
  assigns detections to expected reflectors one-to-one, greedily by likelihood (a detection
  explained better by clutter stays clutter) and scores
  ``Σ_assigned [log p_D + log N(Δr; σ_r) + log N(Δφ; σ_φ)] + n_clutter · log κ
  + n_missed · log(1 - p_D)``, with the clutter density ``κ = λ / (max_range · fov)`` of
  ``λ`` false reflectors per scan. The true pose scores best on its own ideal scan.

A reflector scan is a :class:`~lmplace.types.Scan` whose entries are detections: ``ranges``,
``bearings_rad`` (relative to the heading), ``landmark`` all True, ``hit_ids`` the reflector's
site (``-1`` for a false detection; known in simulation only). Evaluators also accept a laser
scan (a beam scan with landmark flags): consecutive landmark beams on one reflector are merged
into one detection (:func:`detections_from_scan`).

References
----------
M. Ronzoni, R. Olmi, C. Secchi, C. Fantuzzi, "AGV global localization using
indistinguishable artificial landmarks", ICRA 2011 (the sensor and its use).
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, 2005, section 6.6 (feature-based
measurement models).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, ScanEvaluator, SensorModel
from lmplace.sensing.laser import _positive, _rate, beam_bearings
from lmplace.types import Scan, ScanBatch

__all__ = ["REASONS", "Reflectors", "ReflectorEvaluator", "ReflectorSensor", "Visibility",
           "detections_from_scan", "set_reflector_geometry", "site_reflectors", "visibility",
           "VISIBLE", "OUT_OF_RANGE", "OUTSIDE_FOV", "INCIDENCE", "OCCLUDED", "UNRESOLVED",
           "LOS_TOLERANCE_M"]

#: Reason codes of :func:`visibility` (0: detected).
VISIBLE, OUT_OF_RANGE, OUTSIDE_FOV, INCIDENCE, OCCLUDED, UNRESOLVED = range(6)
#: Names of the reason codes, indexed by code.
REASONS = ("visible", "out of range", "outside fov", "incidence", "occluded", "unresolved")

#: Fewest false reflectors per scan the likelihood assumes (keeps every scan's score finite).
MIN_CLUTTER_PER_SCAN = 1e-3
#: A native ray ending this much short of a reflector still reaches its wall, metres.
LOS_TOLERANCE_M = 0.1
_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class Reflectors:
    """Reflectors in the map frame: site ids ``(N,)``, points ``xy`` ``(N, 2)`` on the wall face
    and outward unit normals ``(N, 2)``."""

    ids: np.ndarray
    xy: np.ndarray
    normals: np.ndarray

    def __post_init__(self):
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        xy = np.asarray(self.xy, dtype=np.float64).reshape(-1, 2)
        n = np.asarray(self.normals, dtype=np.float64).reshape(-1, 2)
        if not (len(ids) == len(xy) == len(n)):
            raise ValueError("reflector ids, xy and normals must have the same length")
        norm = np.linalg.norm(n, axis=1)
        if len(n) and not (np.isfinite(norm).all() and (norm > 0).all()):
            raise ValueError("reflector normals must be finite and non-zero")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "normals", n / np.maximum(norm, 1e-300)[:, None])

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, mask) -> Reflectors:
        """The reflectors selected by a bool mask or index array."""
        return Reflectors(self.ids[mask], self.xy[mask], self.normals[mask])


def _wall_normals(map: MapModel, centres: np.ndarray) -> np.ndarray:
    """Outward normals ``(N, 2)`` at site centres from the obstacle distances on a ring of one
    working cell around each: the mean direction towards free space (a thin wall free on both
    sides takes the side with the most clearance)."""
    res = float(map.working_resolution_m)
    k = 16
    a = 2.0 * np.pi * np.arange(k) / k
    dirs = np.column_stack([np.cos(a), np.sin(a)])
    ring = centres[:, None, :] + res * dirs[None, :, :]
    d = np.asarray(map.obstacle_distance(ring.reshape(-1, 2), working=True),
                   dtype=np.float64).reshape(len(centres), k)
    d = np.where(np.isfinite(d), d, 0.0)
    open_ = (d > 0).astype(np.float64)
    mean = open_ @ dirs
    norm = np.linalg.norm(mean, axis=1)
    best = dirs[np.argmax(d, axis=1)]
    weak = norm < 0.25 * np.maximum(open_.sum(1), 1.0)
    out = np.where(weak[:, None], best, mean / np.maximum(norm, 1e-12)[:, None])
    out[(open_.sum(1) == 0)] = (1.0, 0.0)  # buried cell: no face; any fixed direction
    return out


def site_reflectors(map: MapModel, site_ids) -> Reflectors:
    """A reflector per site: on the wall face the site's normal looks out of, with that normal.

    The normal is the mean direction towards free space around the site (:func:`_wall_normals`);
    the point is where a ray cast back along the normal from one working cell outside meets the
    native map's wall (the site's centre moved half a cell along the normal when it meets none).
    Cached per map and site set.
    """
    ids = np.asarray(site_ids, dtype=np.int64).reshape(-1)
    cache = _cache(map)
    missing = [int(i) for i in ids if int(i) not in cache]
    if missing:
        sites = map.candidates()
        pos = dict(zip(np.asarray(sites.ids).tolist(), np.asarray(sites.positions), strict=True))
        bad = [i for i in missing if i not in pos]
        if bad:
            raise InputError(f"{bad[:5]} are not sites of the map (occupied working cells)",
                             field="landmark_ids")
        centres = np.array([pos[i] for i in missing], dtype=np.float64).reshape(-1, 2)
        normals = _wall_normals(map, centres)
        res = float(map.working_resolution_m)
        outside = centres + res * normals
        r, _ = map.raycast(outside, np.arctan2(-normals[:, 1], -normals[:, 0]), 1.5 * res,
                           working=False)
        r = np.asarray(r, dtype=np.float64)
        pts = np.where(np.isfinite(r)[:, None],
                       outside - np.where(np.isfinite(r), r, 0.0)[:, None] * normals,
                       centres + 0.5 * res * normals)
        for i, s in enumerate(missing):
            cache[s] = (pts[i], normals[i])
    if len(ids) == 0:
        return Reflectors(ids, np.zeros((0, 2)), np.zeros((0, 2)))
    xy = np.array([cache[int(i)][0] for i in ids])
    n = np.array([cache[int(i)][1] for i in ids])
    return Reflectors(ids, xy, n)


def set_reflector_geometry(map: MapModel, reflectors: Reflectors) -> None:
    """Use known reflector points and normals (a layout file's mounts) for these sites on this
    map object instead of the ones :func:`site_reflectors` derives."""
    cache = _cache(map)
    for i, s in enumerate(reflectors.ids):
        cache[int(s)] = (reflectors.xy[i].copy(), reflectors.normals[i].copy())


def _cache(map: MapModel) -> dict:
    # the map objects are long-lived and not hashable by value: keep the geometry on them
    cache = getattr(map, "_lmplace_reflector_cache", None)
    if cache is None:
        cache = {}
        try:
            map._lmplace_reflector_cache = cache
        except AttributeError:  # pragma: no cover - a map with __slots__ just recomputes
            pass
    return cache


@dataclass(frozen=True)
class Visibility:
    """Per (pose, reflector): ``reason`` ``(P, N)`` int8 (:data:`REASONS`, 0 = detected),
    ``ranges`` and ``bearings_rad`` ``(P, N)`` (relative to the heading)."""

    reason: np.ndarray
    ranges: np.ndarray
    bearings_rad: np.ndarray

    @property
    def visible(self) -> np.ndarray:
        return self.reason == VISIBLE


def visibility(map: MapModel, poses, reflectors: Reflectors, *, max_range_m: float = 30.0,
               fov_deg: float = 360.0, incidence_limit_deg: float = 60.0,
               min_separation_deg: float = 0.0, working: bool = True) -> Visibility:
    """Which reflectors each pose detects, and why not the others.

    The tests in order (the first that fails is the reason): range, field of view, incidence
    (the pose must be on the side the normal faces, within ``incidence_limit_deg`` of it), line
    of sight (a ray on the native map, or the working one with ``working=True``, reaches the
    reflector's wall: it hits the reflector's site or ends no nearer than the reflector minus
    :data:`LOS_TOLERANCE_M`, or ``0.75`` cells on the working map), angular separation from
    the other reflectors passing the first four tests.

    The sensor tests line of sight on the native map even for planning: the working grid's
    cells fatten thin walls and would hide reflectors in plain view (on the Intel lab, 2.9 % of
    the free places could see no 3 reflectors that way).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    p, n = len(poses), len(reflectors)
    d = reflectors.xy[None, :, :] - poses[:, None, :2]
    rng = np.hypot(d[..., 0], d[..., 1])
    bearing = _wrap(np.arctan2(d[..., 1], d[..., 0]) - poses[:, 2:3])
    reason = np.full((p, n), VISIBLE, dtype=np.int8)
    reason[rng > max_range_m] = OUT_OF_RANGE
    if fov_deg < 360.0:
        reason[(reason == VISIBLE) & (np.abs(bearing) > math.radians(fov_deg) / 2.0)] = \
            OUTSIDE_FOV
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_inc = -(d[..., 0] * reflectors.normals[None, :, 0]
                    + d[..., 1] * reflectors.normals[None, :, 1]) / rng
    cos_inc = np.where(rng > 0, cos_inc, 1.0)
    reason[(reason == VISIBLE) & (cos_inc < math.cos(math.radians(incidence_limit_deg)))] = \
        INCIDENCE
    pi, ji = np.nonzero(reason == VISIBLE)
    if len(pi):
        res = float(map.working_resolution_m)
        angles = np.arctan2(d[pi, ji, 1], d[pi, ji, 0])
        r, hit = map.raycast(poses[pi, :2], angles, max_range_m + res, working=working)
        r, hit = np.asarray(r, dtype=np.float64), np.asarray(hit)
        tol = 0.75 * res if working else min(LOS_TOLERANCE_M, 0.75 * res)
        seen = (hit == reflectors.ids[ji]) | (r >= rng[pi, ji] - tol)
        reason[pi[~seen], ji[~seen]] = OCCLUDED
    if min_separation_deg > 0 and n > 1:
        _unresolved(reason, bearing, math.radians(min_separation_deg))
    return Visibility(reason, rng, bearing)


def _unresolved(reason: np.ndarray, bearing: np.ndarray, sep: float) -> None:
    """Mark as unresolved the visible reflectors closer than ``sep`` in bearing to another
    visible one (circular)."""
    for i in np.flatnonzero((reason == VISIBLE).sum(1) > 1):
        js = np.flatnonzero(reason[i] == VISIBLE)
        order = js[np.argsort(bearing[i, js], kind="stable")]
        b = bearing[i, order]
        gap_next = np.diff(np.append(b, b[0] + 2 * np.pi))
        close = gap_next < sep
        bad = close | np.roll(close, 1)
        reason[i, order[bad]] = UNRESOLVED


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def detections_from_scan(scan: Scan, *, merge_m: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """``(ranges, bearings)`` of the detections in a scan (entries flagged landmark with a
    finite range).

    Neighbouring entries whose endpoints lie within ``merge_m`` of each other are one reflector
    (a laser's consecutive landmark beams on one stripe) and merge into the detection at their
    mean endpoint; a reflector scan's entries are resolved reflectors and stay apart.
    """
    r = np.asarray(scan.ranges, dtype=np.float64)
    b = np.asarray(scan.bearings_rad, dtype=np.float64)
    f = np.asarray(scan.landmark, dtype=bool) & np.isfinite(r)
    if not f.any():
        return np.zeros(0), np.zeros(0)
    r, b = r[f], b[f]
    order = np.argsort(b, kind="stable")
    r, b = r[order], b[order]
    ends = np.column_stack([r * np.cos(b), r * np.sin(b)])
    groups: list[list[int]] = [[0]]
    for i in range(1, len(r)):
        if np.hypot(*(ends[i] - ends[groups[-1][-1]])) <= merge_m:
            groups[-1].append(i)
        else:
            groups.append([i])
    if len(groups) > 1 and np.hypot(*(ends[groups[0][0]] - ends[groups[-1][-1]])) <= merge_m:
        groups[0] = groups.pop() + groups[0]  # the group across the ±π seam
    if all(len(g) == 1 for g in groups):
        return r, b
    mean = np.array([ends[g].mean(0) for g in groups])
    return np.hypot(mean[:, 0], mean[:, 1]), np.arctan2(mean[:, 1], mean[:, 0])


@numba.njit(cache=True)
def _constellation_loglik(det_r, det_b, exp_r, exp_b, vis, sigma_r, sigma_b, log_pd,
                          log_miss, log_clutter):  # pragma: no cover - compiled
    """Per pose: greedy one-to-one association of detections to expected reflectors."""
    p, n = exp_r.shape
    d = len(det_r)
    out = np.empty(p)
    norm = -_LOG_2PI - math.log(sigma_r) - math.log(sigma_b)
    g = np.empty((d, n))
    for k in range(p):
        n_exp = 0
        for j in range(n):
            if vis[k, j]:
                n_exp += 1
        for i in range(d):
            for j in range(n):
                if vis[k, j]:
                    dr = (det_r[i] - exp_r[k, j]) / sigma_r
                    db = det_b[i] - exp_b[k, j]
                    db = (db + math.pi) % (2.0 * math.pi) - math.pi
                    db /= sigma_b
                    g[i, j] = log_pd + norm - 0.5 * (dr * dr + db * db)
                else:
                    g[i, j] = -np.inf
        total = 0.0
        assigned = 0
        used_i = np.zeros(d, np.bool_)
        used_j = np.zeros(n, np.bool_)
        while True:
            best = log_clutter + log_miss
            bi = -1
            bj = -1
            for i in range(d):
                if used_i[i]:
                    continue
                for j in range(n):
                    if not used_j[j] and g[i, j] > best:
                        best = g[i, j]
                        bi = i
                        bj = j
            if bi < 0:
                break
            used_i[bi] = True
            used_j[bj] = True
            total += best
            assigned += 1
        out[k] = total + (d - assigned) * log_clutter + (n_exp - assigned) * log_miss
    return out


class ReflectorEvaluator(ScanEvaluator):
    """Scores a reflector scan from many poses (module docstring, "Likelihood").

    Parameters
    ----------
    sensor : ReflectorSensor
    map : MapModel
    reflectors : Reflectors
        The installed reflectors.
    working : bool
        Kept for the interface: line of sight is always tested on the native map
        (:func:`visibility`), so uniqueness and localization score the same model.
    max_range_m, temperature
        See :class:`~lmplace.interfaces.ScanEvaluator` (``z_hit``/``z_rand`` must stay 1/0 and
        ``combination`` ``"product"``: the model has its own clutter term).
    """

    def __init__(self, sensor: ReflectorSensor, map: MapModel, reflectors: Reflectors, *,
                 working: bool = False, z_hit: float = 1.0, z_rand: float = 0.0,
                 max_range_m: float | None = None, temperature: float = 1.0,
                 combination: str = "product"):
        super().__init__(z_hit=z_hit, z_rand=z_rand,
                         max_range_m=sensor.max_range_m if max_range_m is None else max_range_m,
                         temperature=temperature, combination=combination)
        if self.z_hit != 1.0 or self.z_rand != 0.0:
            raise InputError("the reflector model has its own clutter term (false_positive_rate"
                             "); z_hit must be 1 and z_rand 0", field="z_rand")
        self.sensor, self.map, self.reflectors = sensor, map, reflectors
        self.working = bool(working)
        s = sensor
        self._params = (s.range_noise_m, math.radians(s.bearing_noise_deg),
                        math.log(s.detection_probability),
                        math.log(max(1.0 - s.detection_probability, 1e-12)),
                        math.log(s.clutter_per_scan / (self.max_range_m
                                                       * math.radians(s.fov_deg))))

    def expected(self, poses) -> Visibility:
        """What each pose should detect (:func:`visibility` with the sensor's settings)."""
        s = self.sensor
        return visibility(self.map, poses, self.reflectors, max_range_m=self.max_range_m,
                          fov_deg=s.fov_deg, incidence_limit_deg=s.incidence_limit_deg,
                          min_separation_deg=s.min_separation_deg, working=False)

    def log_likelihood(self, scan: Scan, poses: np.ndarray) -> np.ndarray:
        """``log p(scan | pose, m)`` ``(P,)`` for poses ``(P, 3)`` (before the temperature)."""
        poses = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        det_r, det_b = detections_from_scan(scan)
        return self.score(det_r, det_b, self.expected(poses))

    def score(self, det_r, det_b, expected: Visibility) -> np.ndarray:
        """The log-likelihood of detections ``(D,)`` against precomputed expectations."""
        sr, sb, log_pd, log_miss, log_clutter = self._params
        return _constellation_loglik(
            np.ascontiguousarray(det_r, dtype=np.float64),
            np.ascontiguousarray(det_b, dtype=np.float64),
            np.ascontiguousarray(expected.ranges, dtype=np.float64),
            np.ascontiguousarray(expected.bearings_rad, dtype=np.float64),
            np.ascontiguousarray(expected.visible), sr, sb, log_pd, log_miss, log_clutter)


class ReflectorSensor(SensorModel):
    """A 360° laser reflector scanner (module docstring).

    Parameters
    ----------
    max_range_m : float
        Reflector detection range, metres (> 0).
    fov_deg : float
        Field of view centred on the heading, degrees, in ``(0, 360]``.
    incidence_limit_deg : float
        Largest angle between the beam (reflector to sensor) and the mount's normal at which a
        reflector still returns, degrees, in ``(0, 90]``.
    min_separation_deg : float
        Two reflectors closer than this in bearing are not resolved, degrees (>= 0).
    range_noise_m : float
        Range noise std, metres (> 0; also the likelihood's ``σ_r``).
    bearing_noise_deg : float
        Bearing noise std, degrees (> 0; the likelihood's ``σ_φ``).
    false_negative_rate : float
        Probability that a reflector in view is not reported (``1 - p_D``), in ``[0, 1)``.
    false_positive_rate : float
        Probability that a probe beam hitting a plain wall reports a false reflector.
    n_beams : int
        Probe beams over the field of view: the ideal scans that decide which sites are in
        sight (candidates, mount points) and where false reflectors can appear.
    """

    name: ClassVar[str] = "reflector"
    #: What the sensor observes: ``"landmarks"`` (detections only, no beams of plain walls);
    #: :func:`lmplace.testing.check_sensor_model` checks such sensors accordingly.
    observes: ClassVar[str] = "landmarks"

    def __init__(self, max_range_m: float = 30.0, fov_deg: float = 360.0,
                 incidence_limit_deg: float = 60.0, min_separation_deg: float = 1.0,
                 range_noise_m: float = 0.02, bearing_noise_deg: float = 0.1,
                 false_negative_rate: float = 0.02, false_positive_rate: float = 0.001,
                 n_beams: int = 360):
        self.max_range_m = _positive("max_range_m", max_range_m)
        try:
            fov = float(fov_deg)
        except (TypeError, ValueError):
            fov = math.nan
        if not 0.0 < fov <= 360.0:
            raise InputError(f"expected degrees in (0, 360], got {fov_deg!r}", field="fov_deg")
        self.fov_deg = fov
        inc = _positive("incidence_limit_deg", incidence_limit_deg)
        if inc > 90.0:
            raise InputError(f"expected degrees in (0, 90], got {incidence_limit_deg!r}",
                             field="incidence_limit_deg")
        self.incidence_limit_deg = inc
        try:
            sep = float(min_separation_deg)
        except (TypeError, ValueError):
            sep = math.nan
        if not (math.isfinite(sep) and 0.0 <= sep < 180.0):
            raise InputError(f"expected degrees in [0, 180), got {min_separation_deg!r}",
                             field="min_separation_deg")
        self.min_separation_deg = sep
        self.range_noise_m = _positive("range_noise_m", range_noise_m)
        self.bearing_noise_deg = _positive("bearing_noise_deg", bearing_noise_deg)
        fn = _rate("false_negative_rate", false_negative_rate)
        if fn >= 1.0:
            raise InputError("expected a probability in [0, 1): a sensor that misses every "
                             "reflector sees nothing", field="false_negative_rate")
        self.false_negative_rate = fn
        self.false_positive_rate = _rate("false_positive_rate", false_positive_rate)
        if isinstance(n_beams, bool) or not float(n_beams).is_integer() or n_beams < 1:
            raise InputError(f"expected a whole number >= 1, got {n_beams!r}", field="n_beams")
        self.n_beams = int(n_beams)
        self.bearings_rad = beam_bearings(self.fov_deg, self.n_beams)
        self.bearings_rad.setflags(write=False)

    def __repr__(self) -> str:
        return (f"ReflectorSensor(max_range_m={self.max_range_m:g}, fov_deg={self.fov_deg:g}, "
                f"incidence_limit_deg={self.incidence_limit_deg:g}, "
                f"min_separation_deg={self.min_separation_deg:g})")

    @property
    def detection_probability(self) -> float:
        """``p_D = 1 - false_negative_rate``."""
        return 1.0 - self.false_negative_rate

    @property
    def clutter_per_scan(self) -> float:
        """Expected false reflectors per scan the likelihood assumes (at least
        :data:`MIN_CLUTTER_PER_SCAN`)."""
        return max(self.false_positive_rate * self.n_beams, MIN_CLUTTER_PER_SCAN)

    # -- geometry ---------------------------------------------------------------------------
    def reflectors(self, map: MapModel, landmark_ids) -> Reflectors:
        """The reflectors of landmark sites on ``map`` (:func:`site_reflectors`)."""
        return site_reflectors(map, landmark_ids)

    def landmark_visibility(self, map: MapModel, poses, reflectors: Reflectors, *,
                            working: bool = False, resolve: bool = True) -> Visibility:
        """:func:`visibility` with this sensor's settings (what coverage objectives read;
        line of sight on the native map unless ``working``). ``resolve=False`` skips the
        angular-separation test, which depends on the whole installed set: a planner scoring
        candidates applies it to the layout it ends with."""
        return visibility(map, poses, reflectors, max_range_m=self.max_range_m,
                          fov_deg=self.fov_deg, incidence_limit_deg=self.incidence_limit_deg,
                          min_separation_deg=self.min_separation_deg if resolve else 0.0,
                          working=working)

    def ideal_detections(self, map: MapModel, poses, landmark_ids, *,
                         working: bool = False) -> list[Scan]:
        """The noise-free reflector scan of every pose ``(P, 3)``."""
        refl = landmark_ids if isinstance(landmark_ids, Reflectors) else \
            self.reflectors(map, landmark_ids)
        vis = self.landmark_visibility(map, poses, refl, working=working)
        out = []
        for k in range(vis.reason.shape[0]):
            j = np.flatnonzero(vis.visible[k])
            j = j[np.argsort(vis.bearings_rad[k, j], kind="stable")]
            out.append(Scan(vis.ranges[k, j].copy(), np.ones(len(j), bool),
                            vis.bearings_rad[k, j].copy(), refl.ids[j].copy()))
        return out

    # -- SensorModel ------------------------------------------------------------------------
    def ideal_scans(self, map: MapModel, poses: np.ndarray,
                    landmark_ids: np.ndarray = ()) -> ScanBatch:
        """Probe-beam scans ``(S, n_beams)`` on the working grid: which sites are in sight
        (candidates, mount points); ``landmark`` marks beams on a landmark site. The reflector
        observation itself is :meth:`ideal_detections`."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n, k = len(poses), self.n_beams
        origins = np.repeat(poses[:, :2], k, axis=0)
        angles = (poses[:, 2:3] + self.bearings_rad[None, :]).ravel()
        ranges, hits = map.raycast(origins, angles, self.max_range_m, working=True)
        ranges = np.asarray(ranges, dtype=np.float64).reshape(n, k).copy()
        hits = np.asarray(hits, dtype=np.int64).reshape(n, k).copy()
        ranges[hits < 0] = np.inf
        hits[~np.isfinite(ranges)] = -1
        lm = np.isin(hits, np.asarray(landmark_ids, dtype=np.int64)) & (hits >= 0)
        return ScanBatch(ranges, hits, lm, self.bearings_rad.copy())

    def evaluator(self, map: MapModel, landmark_ids=(), *, working: bool = False,
                  z_hit: float = 1.0, z_rand: float = 0.0, max_range_m: float | None = None,
                  temperature: float = 1.0, combination: str = "product"
                  ) -> ReflectorEvaluator:
        """The constellation likelihood on ``map`` (:class:`ReflectorEvaluator`);
        ``landmark_ids`` may be site ids or a :class:`Reflectors`."""
        refl = landmark_ids if isinstance(landmark_ids, Reflectors) else \
            self.reflectors(map, landmark_ids)
        return ReflectorEvaluator(self, map, refl, working=working, z_hit=z_hit, z_rand=z_rand,
                                  max_range_m=max_range_m, temperature=temperature,
                                  combination=combination)

    def simulate(self, map: MapModel, landmark_ids, pose: np.ndarray,
                 rng: np.random.Generator) -> Scan:
        """A noisy reflector scan from a continuous pose ``(3,)`` on the native map.

        The detected reflectors (:func:`visibility`, native line of sight) are each dropped with
        probability ``false_negative_rate`` and get Gaussian range and bearing noise; every
        probe beam hitting a plain wall adds a false reflector there with probability
        ``false_positive_rate`` (``hit_ids`` -1). Entries are sorted by bearing.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        pose = np.asarray(pose, dtype=np.float64).reshape(3)
        refl = landmark_ids if isinstance(landmark_ids, Reflectors) else \
            self.reflectors(map, landmark_ids)
        vis = self.landmark_visibility(map, pose[None, :], refl, working=False)
        j = np.flatnonzero(vis.visible[0])
        keep = rng.random(len(j)) >= self.false_negative_rate
        j = j[keep]
        r = vis.ranges[0, j] + rng.normal(0.0, self.range_noise_m, len(j))
        b = vis.bearings_rad[0, j] + rng.normal(0.0, math.radians(self.bearing_noise_deg),
                                                len(j))
        ids = refl.ids[j]
        if self.false_positive_rate > 0:
            origins = np.repeat(pose[None, :2], self.n_beams, axis=0)
            br, bh = map.raycast(origins, pose[2] + self.bearings_rad, self.max_range_m,
                                 working=False)
            br, bh = np.asarray(br, dtype=np.float64), np.asarray(bh)
            plain = np.isfinite(br) & (bh >= 0) & ~np.isin(bh, refl.ids)
            fake = plain & (rng.random(self.n_beams) < self.false_positive_rate)
            r = np.concatenate([r, br[fake]])
            b = np.concatenate([b, self.bearings_rad[fake]])
            ids = np.concatenate([ids, np.full(int(fake.sum()), -1, np.int64)])
        r = np.maximum(r, 0.0)
        b = _wrap(b)
        order = np.argsort(b, kind="stable")
        return Scan(r[order], np.ones(len(order), bool), b[order], ids[order].astype(np.int64))
