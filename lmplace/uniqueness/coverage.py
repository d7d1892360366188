"""The integrator's rules as objectives: how many landmarks each place sees, and their geometry.

AGV integrators lay reflectors out by hand rules: at least ``K`` (3, better 4-5) reflectors
visible from every point of the route, not collinear as seen from it. This module measures them
for any sensor that declares landmark visibility (docs/reflectors.md, "Rules"):

* a sensor with ``landmark_visibility(map, poses, reflectors)`` (the reflector scanner, its
  detection model: range, field of view, incidence, line of sight, angular separation);
* a beam sensor (the laser): a landmark is visible from a state when one of the state's ideal
  beams hits its site; otherwise it is out of range, outside the field of view, or occluded.

*Places* are the free working cells for a sensor with a 360° field of view (heading does not
change what it sees) and the states otherwise. :class:`CoverageObjective` (``coverage``) is the
share of places, weighted by their states' weights (traffic), that see at least ``min_visible``
landmarks and, with ``max_gdop``, whose visible set has a position dilution of precision
(:func:`gdop`) of at most that.

References
----------
M. Ronzoni, R. Olmi, C. Secchi, C. Fantuzzi, ICRA 2011 (reflector layouts for AGVs).
R. B. Langley, "Dilution of precision", GPS World, 1999 (DOP of range measurements).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmplace._recent import RecentValues
from lmplace.interfaces import Objective, ObjectiveContext

__all__ = ["CoverageObjective", "LandmarkVisibility", "REASONS", "gdop", "gdop_from_sums",
           "landmark_visibility"]

#: Why a landmark is not seen from a place, by code (0: seen); shared with the reflector sensor.
REASONS = ("visible", "out of range", "outside fov", "incidence", "occluded", "unresolved")


@dataclass(frozen=True, eq=False)
class LandmarkVisibility:
    """Which candidate landmarks every place sees.

    Attributes
    ----------
    site_ids : ndarray (N,)
        The candidate sites (columns).
    landmark_xy : ndarray (N, 2)
        Where each candidate's landmark is (reflector point, or site centre for a laser).
    place_xy : ndarray (P, 2)
        The places (rows).
    reason : ndarray (P, N) int8
        0 where seen, else the code in :data:`REASONS`.
    state_place : ndarray (M,)
        The place of every state of the problem.
    per_state : bool
        True when places are the states (a sensor with a limited field of view).
    """

    site_ids: np.ndarray
    landmark_xy: np.ndarray
    place_xy: np.ndarray
    reason: np.ndarray
    state_place: np.ndarray
    per_state: bool

    @property
    def visible(self) -> np.ndarray:
        return self.reason == 0

    def columns(self, site_ids) -> np.ndarray:
        """Column indices of ``site_ids`` (each must be a candidate)."""
        ids = np.asarray(site_ids, dtype=np.int64).reshape(-1)
        pos = np.searchsorted(self.site_ids, ids)
        ok = (pos < len(self.site_ids)) & (self.site_ids[np.minimum(pos, len(self.site_ids) - 1)]
                                           == ids)
        if not ok.all():
            raise ValueError(f"sites {ids[~ok][:5].tolist()} are not candidates")
        return pos

    def place_weights(self, state_weights=None) -> np.ndarray:
        """Per-place weights: the sum of their states' weights (1 each by default)."""
        w = np.ones(len(self.state_place)) if state_weights is None else \
            np.asarray(state_weights, dtype=np.float64)
        return np.bincount(self.state_place, weights=w, minlength=len(self.place_xy))

    def direction_sums(self, columns) -> np.ndarray:
        """``Σ u uᵀ`` ``(P, 3)`` (``xx, xy, yy``) of the unit vectors from each place to the
        seen landmarks among ``columns``."""
        cols = np.asarray(columns, dtype=np.int64)
        out = np.zeros((len(self.place_xy), 3))
        if len(cols) == 0:
            return out
        u = _units(self.place_xy, self.landmark_xy[cols])
        seen = self.visible[:, cols]
        out[:, 0] = np.sum(seen * u[..., 0] ** 2, 1)
        out[:, 1] = np.sum(seen * u[..., 0] * u[..., 1], 1)
        out[:, 2] = np.sum(seen * u[..., 1] ** 2, 1)
        return out


def _units(place_xy, landmark_xy) -> np.ndarray:
    d = landmark_xy[None, :, :] - place_xy[:, None, :]
    n = np.hypot(d[..., 0], d[..., 1])
    return d / np.maximum(n, 1e-12)[..., None]


def gdop_from_sums(sums: np.ndarray) -> np.ndarray:
    """Position DOP ``sqrt(trace((HᵀH)⁻¹))`` from ``HᵀH = [[xx, xy], [xy, yy]]`` ``(..., 3)``;
    ``inf`` when the directions do not span the plane (fewer than two, or collinear)."""
    a, b, c = sums[..., 0], sums[..., 1], sums[..., 2]
    det = a * c - b * b
    ok = det > 1e-9 * np.maximum((a + c) ** 2, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok, np.sqrt(np.where(ok, (a + c) / np.where(ok, det, 1.0), 0.0)), np.inf)


def gdop(place_xy, landmark_xy) -> float:
    """Position dilution of precision of range measurements to ``landmark_xy`` ``(n, 2)`` from
    ``place_xy`` ``(2,)``: ``sqrt(trace((HᵀH)⁻¹))`` with ``H`` the unit vectors to the
    landmarks. ``sqrt(4 / n)`` for ``n`` landmarks spread evenly around; ``inf`` when they are
    fewer than two or on one line through the place."""
    u = _units(np.asarray(place_xy, float).reshape(1, 2), np.asarray(landmark_xy,
                                                                       float).reshape(-1, 2))[0]
    sums = np.array([np.sum(u[:, 0] ** 2), np.sum(u[:, 0] * u[:, 1]), np.sum(u[:, 1] ** 2)])
    return float(gdop_from_sums(sums))


def landmark_visibility(problem, site_ids=None, *, resolve: bool = True) -> LandmarkVisibility:
    """:class:`LandmarkVisibility` of ``site_ids`` (default: the problem's candidates) on a
    :class:`~lmplace.uniqueness.problem.UniquenessProblem` (module docstring).

    ``resolve=False`` leaves out a sensor's angular-separation test: two *candidates* close in
    bearing hide each other only if both are installed, so planners score candidates without it
    and check the layout they end with (with it)."""
    sensor, map_ = problem.sensor, problem.map
    ids = np.asarray(problem.candidates.ids if site_ids is None else site_ids,
                     dtype=np.int64).reshape(-1)
    ids = np.unique(ids)
    states = problem.states
    full_circle = float(getattr(sensor, "fov_deg", 360.0)) >= 360.0
    if hasattr(sensor, "landmark_visibility"):
        refl = sensor.reflectors(map_, ids)
        if full_circle:
            cells, first, state_place = np.unique(states.cell_ids, return_index=True,
                                                  return_inverse=True)
            places = np.column_stack([states.xy[first], np.zeros(len(first))])
        else:
            places, state_place = states.poses, np.arange(len(states))
        vis = sensor.landmark_visibility(map_, places, refl, resolve=resolve)
        return LandmarkVisibility(ids, refl.xy, places[:, :2].copy(), vis.reason,
                                  np.asarray(state_place, dtype=np.int64).reshape(-1),
                                  not full_circle)
    return _beam_visibility(problem, ids)


def _beam_visibility(problem, ids) -> LandmarkVisibility:
    """A beam sensor sees a landmark from a state when one of its ideal beams hits the site."""
    states, scans = problem.states, problem.scans
    sites = problem.map.candidates()
    pos = dict(zip(np.asarray(sites.ids).tolist(), np.asarray(sites.positions), strict=True))
    xy = np.array([pos[int(i)] for i in ids], dtype=np.float64).reshape(-1, 2)
    m = len(states)
    hit = np.zeros((m, len(ids)), bool)
    h = scans.hit_ids
    col = np.searchsorted(ids, h)
    ok = (h >= 0) & (col < len(ids)) & (ids[np.minimum(col, max(len(ids) - 1, 0))] == h) \
        if len(ids) else np.zeros(h.shape, bool)
    rows = np.broadcast_to(np.arange(m)[:, None], h.shape)
    hit[rows[ok], col[ok]] = True
    d = xy[None, :, :] - states.xy[:, None, :]
    rng = np.hypot(d[..., 0], d[..., 1])
    bearing = (np.arctan2(d[..., 1], d[..., 0]) - states.theta[:, None] + np.pi) % (
        2 * np.pi) - np.pi
    reason = np.full((m, len(ids)), 4, np.int8)  # occluded unless told otherwise
    fov = math.radians(float(getattr(problem.sensor, "fov_deg", 360.0)))
    reason[np.abs(bearing) > fov / 2 + 1e-9] = 2
    reason[rng > float(problem.sensor.max_range_m)] = 1
    reason[hit] = 0
    return LandmarkVisibility(ids, xy, states.xy.copy(), reason, np.arange(m), True)


class CoverageObjective(Objective):
    """Share of places (weighted by traffic) that see at least ``min_visible`` landmarks.

    An objective without incremental reduction: engines call it with an
    :class:`~lmplace.interfaces.ObjectiveContext` whose problem gives the map, the sensor and
    the states. ``lmplace place --objective coverage`` places for it with the coverage greedy
    (:mod:`lmplace.placement.coverage`), not through a uniqueness engine.

    Parameters
    ----------
    min_visible : int
        Landmarks a place must see (the integrators' rule: 3).
    max_gdop : float, optional
        A place also needs the position DOP of what it sees (:func:`gdop`) at most this.
    """

    name = "coverage"
    reduction = None

    def __init__(self, min_visible: int = 3, max_gdop: float | None = None):
        if isinstance(min_visible, bool) or not float(min_visible).is_integer() or \
                min_visible < 1:
            raise ValueError(f"min_visible must be a whole number >= 1, got {min_visible!r}")
        if max_gdop is not None and not (math.isfinite(max_gdop) and max_gdop > 0):
            raise ValueError(f"max_gdop must be a number > 0, got {max_gdop!r}")
        self.min_visible = int(min_visible)
        self.max_gdop = None if max_gdop is None else float(max_gdop)
        self._visibility: RecentValues[tuple[object, LandmarkVisibility]] = RecentValues(8)

    def visibility(self, problem, landmark_ids) -> LandmarkVisibility:
        """:class:`LandmarkVisibility` of a landmark set on the problem (the last few kept)."""
        ids = tuple(sorted(int(i) for i in landmark_ids))
        # the kept value holds the problem, so no other problem can take its id meanwhile
        _, vis = self._visibility.get((id(problem), ids),
                                      lambda: (problem, landmark_visibility(problem, ids)))
        return vis

    def covered(self, vis: LandmarkVisibility, landmark_ids) -> np.ndarray:
        """Bool ``(P,)``: the places meeting the rule with landmarks ``landmark_ids``."""
        cols = vis.columns(landmark_ids)
        ok = vis.visible[:, cols].sum(1) >= self.min_visible
        if self.max_gdop is not None:
            ok &= gdop_from_sums(vis.direction_sums(cols)) <= self.max_gdop
        return ok

    def __call__(self, u_n: np.ndarray, weights: np.ndarray | None = None, *,
                 context: ObjectiveContext | None = None) -> float:
        if context is None:
            raise ValueError("the coverage objective needs the context (the problem and the "
                             "landmark set), not only U_n")
        vis = self.visibility(context.problem, context.landmark_ids)
        w = vis.place_weights(weights if weights is not None else context.weights)
        ok = self.covered(vis, vis.site_ids) if len(vis.site_ids) else \
            np.zeros(len(w), bool)
        return float(np.dot(w, ok) / w.sum())
