"""The explorer's reflector layer: coverage and constellation ambiguity of the current layout
for a landmark-only sensor (``lmplace explore --sensor reflector``; docs/explorer.md,
docs/reflectors.md).

The layout the page edits is scored twice: the explorer's own incremental engine gives the
laser uniqueness ``U_n`` (Suggest, Auto), and this layer, recomputed per layout, gives what an
integrator checks for a reflector scanner: per place, how many of the layout's reflectors it
sees (:func:`lmplace.uniqueness.coverage.landmark_visibility`, the same reasons as ``lmplace
check``: out of range, outside the field of view, incidence, occluded, unresolved) and whether
its constellation is *ambiguous*: the landmark engine's ``U_n`` (paper eq. 5 with the
reflector's constellation likelihood, :class:`~lmplace.uniqueness.landmark_fast.
LandmarkFastEngine`) of the place's worst heading below :data:`AMBIGUOUS_U_N`, i.e. the true
pose holds less than half of the posterior given its own ideal detections.

Places are the states' cells for a 360° scanner (one place per cell) or the states themselves
for a narrower field of view; the page draws one value per working cell, the worst place of
the cell (fewest reflectors seen, then lowest ``U_n``).

In this layer Suggest and Auto go by the coverage rule (:meth:`ReflectorLayer.coverage_gains`,
one step of ``lmplace place --objective coverage``'s greedy from the layout as installed: the
candidate seen by most places below ``K``, ties by the explorer's uniqueness gain, then the
lowest site id); each snapshot lists the worst places and why they fail.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from lmplace.errors import InputError

__all__ = ["AMBIGUOUS_U_N", "WORST_PLACES", "ReflectorLayer"]

#: A place whose worst heading has a reflector ``U_n`` below this is ambiguous: its own
#: constellation leaves the true pose less than half of the posterior.
AMBIGUOUS_U_N = 0.5
#: Uncovered places listed in each snapshot with why they fail (as ``place`` prints them).
WORST_PLACES = 5


class ReflectorLayer:
    """Coverage and ambiguity of layouts for a landmark-only sensor on one map.

    Parameters
    ----------
    map : MapModel
    sensor : SensorModel
        A landmark-only sensor (``observes = "landmarks"``, e.g. ``reflector``).
    n_theta : int
        Headings per cell of the sensor's own problem.
    min_visible : int
        Reflectors a place must see to be covered (the integrator's ``K``).
    ambiguous_u_n : float
        :data:`AMBIGUOUS_U_N` unless given, in (0, 1].
    """

    def __init__(self, map, sensor, *, n_theta: int = 4, min_visible: int = 3,
                 ambiguous_u_n: float = AMBIGUOUS_U_N):
        from lmplace.uniqueness import build_problem, make_engine

        if getattr(sensor, "observes", "beams") != "landmarks" or \
                not hasattr(sensor, "landmark_visibility"):
            raise InputError(f"the reflector layer needs a landmark-only sensor, got "
                             f"{getattr(sensor, 'label', sensor)}", field="--sensor")
        if int(min_visible) < 1:
            raise InputError(f"expected a whole number >= 1, got {min_visible!r}",
                             field="--min-visible")
        if not 0 < float(ambiguous_u_n) <= 1:
            raise InputError(f"expected a number in (0, 1], got {ambiguous_u_n!r}",
                             field="ambiguous_u_n")
        self.sensor = sensor
        self.min_visible = int(min_visible)
        self.ambiguous_u_n = float(ambiguous_u_n)
        self.problem = build_problem(map, sensor, n_theta=n_theta)
        self.engine = make_engine("landmark-fast", self.problem)
        self._candidates = {int(s) for s in self.problem.candidates.ids}
        self._lock = threading.Lock()
        self._cache: tuple[tuple[int, ...], Any, np.ndarray] | None = None
        vis = self._visibility(self.problem.candidates.ids[:1])
        self.place_xy = vis.place_xy
        self.state_place = vis.state_place
        raster = map.distance_grid(working=True).raster
        rows, cols, _ = raster.cell_of(self.place_xy)
        place_cells = rows * raster.cols + cols
        self.cells, self._cell_of_place = np.unique(place_cells, return_inverse=True)
        self._cell_of_place = self._cell_of_place.reshape(-1)

    def _visibility(self, ids):
        from lmplace.uniqueness.coverage import landmark_visibility

        return landmark_visibility(self.problem, ids)

    def coverage_candidates(self, site_ids) -> np.ndarray:
        """Of ``site_ids`` (the explorer's candidates), the ones ``place --objective coverage``
        would consider: sites this sensor sees whose wall face holds a reflector
        (:func:`~lmplace.placement.mounts.wall_site_mask` with the reflector's face, as
        :func:`~lmplace.placement.coverage.place_coverage` without ``--allow-clutter``)."""
        from lmplace.placement.mounts import MountOptions, wall_site_mask

        ids = np.intersect1d(np.asarray(site_ids, dtype=np.int64), self.problem.candidates.ids)
        if not len(ids):
            return ids
        mo = MountOptions()
        keep = wall_site_mask(self.problem, ids, min_face_m=mo.stripe_height_m + mo.wall_margin_m)
        return ids[keep]

    def _candidate_visibility(self, site_ids: np.ndarray):
        """Visibility of candidate sites without the angular-separation test (candidates
        hide each other only once installed; the coverage greedy's scoring), cached."""
        from lmplace.uniqueness.coverage import landmark_visibility

        key = tuple(int(s) for s in site_ids)
        with self._lock:
            cached = getattr(self, "_cand_vis", None)
            if cached is None or cached[0] != key:
                cached = (key, landmark_visibility(self.problem, np.asarray(key, np.int64),
                                                   resolve=False))
                self._cand_vis = cached
            return cached[1]

    def coverage_gains(self, landmark_ids, candidate_ids
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of the coverage greedy from the layout ``landmark_ids`` as installed.

        The places still short of ``min_visible`` (with the separation test among the
        layout's own reflectors, as the report counts them) that some layout of the candidates
        could cover are the demand; a candidate's gain is the weight of those that see it
        (a place weighs its states, as in ``place`` without ``--traffic``), ``places`` their
        number and ``reach`` how many of them it brings to ``min_visible`` (those one short).
        The same gains as :func:`~lmplace.placement.coverage.coverage_greedy` on the repair
        round's visibility (docs/reflectors.md, "Coverage greedy").

        Returns
        -------
        ids, gains, places, reach : ndarray
            Free candidates (``candidate_ids`` not in the layout, sorted), their gains, places
            and reach.
        """
        report, _ = self.evaluate_coverage(landmark_ids)
        layout = {int(s) for s in landmark_ids}
        ids = np.asarray(sorted(int(s) for s in candidate_ids if int(s) not in layout),
                         dtype=np.int64)
        if not len(ids):
            return ids, np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
        vis = self._candidate_visibility(np.asarray(sorted(int(s) for s in candidate_ids),
                                                    dtype=np.int64))
        seen = vis.visible[:, vis.columns(ids)]
        w = vis.place_weights(None)
        coverable = report.counts + seen.sum(1) >= self.min_visible
        short = ~report.covered & coverable & (report.counts < self.min_visible)
        gains = (w * short) @ seen
        places = short.astype(np.int64) @ seen
        reach = (short & (report.counts == self.min_visible - 1)).astype(np.int64) @ seen
        return (ids, np.asarray(gains, dtype=np.float64), np.asarray(places, dtype=np.int64),
                np.asarray(reach, dtype=np.int64))

    def evaluate_coverage(self, landmark_ids):
        """``(CoverageReport, None)`` of a layout without the landmark engine (what Suggest
        and Auto need; :meth:`evaluate` when its cache holds the layout)."""
        from lmplace.placement.coverage import coverage_report

        key = tuple(sorted(int(s) for s in landmark_ids))
        with self._lock:
            if self._cache is not None and self._cache[0] == key:
                return self._cache[1], None
            cached = getattr(self, "_report_cache", None)
            if cached is not None and cached[0] == key:
                return cached[1], None
        if not key:
            report = self.evaluate(())[0]
        else:
            report = coverage_report(self._visibility(key), key, min_visible=self.min_visible)
        with self._lock:
            self._report_cache = (key, report)
        return report, None

    def evaluate(self, landmark_ids) -> tuple[Any, np.ndarray]:
        """``(CoverageReport, place_u_n)`` of a layout (cached for the last layout):
        ``place_u_n`` is the lowest reflector ``U_n`` over each place's states."""
        from lmplace.placement.coverage import coverage_report
        from lmplace.uniqueness.coverage import REASONS

        key = tuple(sorted(int(s) for s in landmark_ids))
        with self._lock:
            if self._cache is not None and self._cache[0] == key:
                return self._cache[1], self._cache[2]
            if key:
                report = coverage_report(self._visibility(key), key,
                                         min_visible=self.min_visible)
            else:  # nothing to see from anywhere
                from lmplace.placement.coverage import CoverageReport

                n = len(self.place_xy)
                report = CoverageReport(0.0, n, 0, np.zeros(n, np.int64), np.full(n, np.inf),
                                        np.zeros(n, bool), np.zeros((n, len(REASONS)), np.int64),
                                        self.place_xy, self.min_visible, None)
            # a landmark no state of this sensor sees changes no detection
            seen_ids = tuple(s for s in key if s in self._candidates)
            u_n = np.asarray(self.engine.evaluate(seen_ids).u_n, dtype=np.float64)
            place_u = np.full(len(self.place_xy), np.inf)
            np.minimum.at(place_u, self.state_place, u_n)
            self._cache = (key, report, place_u)
            return report, place_u

    def _worst_places(self, report, place_u) -> np.ndarray:
        """Per cell of :attr:`cells`, the index of its worst place."""
        order = np.lexsort((place_u, report.counts, self._cell_of_place))
        first = np.r_[True, np.diff(self._cell_of_place[order]) != 0]
        return order[first]

    def static_payload(self) -> dict[str, Any]:
        """What the page needs once: the cells the layer draws and its rule."""
        return {"sensor": getattr(self.sensor, "label", "reflector"),
                "min_visible": self.min_visible, "ambiguous_u_n": self.ambiguous_u_n,
                "cells": [int(c) for c in self.cells],
                "max_range_m": float(getattr(self.sensor, "max_range_m", float("nan")))}

    def payload(self, landmark_ids) -> dict[str, Any]:
        """Per drawn cell (the worst place in it): reflectors seen, covered, ambiguous; and
        the shares over all places."""
        report, place_u = self.evaluate(landmark_ids)
        worst = self._worst_places(report, place_u)
        ambiguous = place_u < self.ambiguous_u_n
        cells = self.cells[self._cell_of_place]
        return {"seen": [int(v) for v in report.counts[worst]],
                "ambiguous": [bool(v) for v in ambiguous[worst]],
                "u_n": [float(v) for v in place_u[worst]],
                "worst": [{"place": p, "cell": int(cells[p]), "x": float(self.place_xy[p, 0]),
                           "y": float(self.place_xy[p, 1]), "seen": int(report.counts[p]),
                           "why": report.why(p)} for p in report.worst(WORST_PLACES)],
                "n_uncovered": int((~report.covered).sum()),
                "covered_share": float(report.share), "n_places": int(report.n_places),
                "n_covered": int(report.n_covered), "n_ambiguous": int(ambiguous.sum()),
                "n_covered_unambiguous": int((report.covered & ~ambiguous).sum())}

    def place_at_cell(self, landmark_ids, cell: int) -> dict[str, Any]:
        """The hover panel of a cell: its worst place, what it sees and why not the rest."""
        from lmplace.uniqueness.coverage import REASONS

        report, place_u = self.evaluate(landmark_ids)
        k = int(np.searchsorted(self.cells, cell))
        if k >= len(self.cells) or self.cells[k] != cell:
            raise InputError(f"cell {cell} holds no place of the reflector layer", field="cell")
        p = int(self._worst_places(report, place_u)[k])
        g = float(report.gdop[p])
        return {"cell": int(cell), "place": p, "x": float(self.place_xy[p, 0]),
                "y": float(self.place_xy[p, 1]), "seen": int(report.counts[p]),
                "min_visible": self.min_visible, "covered": bool(report.covered[p]),
                "gdop": g if np.isfinite(g) else None, "u_n": float(place_u[p]),
                "ambiguous": bool(place_u[p] < self.ambiguous_u_n),
                "not_seen": {REASONS[c]: int(report.reasons[p, c])
                             for c in range(1, len(REASONS)) if report.reasons[p, c]},
                "why": report.why(p)}
