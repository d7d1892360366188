"""The explorer's state: one placement problem, one live fast-engine session, a layout history.

Every method returns plain JSON-ready values; :mod:`lmplace.explore.server` only routes HTTP
requests to them. One lock serializes the engine calls, so several pages may share one state
(see docs/explorer.md). The incremental session is the fast engine's (docs/design.md, the fast
engine): adding a landmark touches only the rows whose beams hit it.
"""

from __future__ import annotations

import base64
import dataclasses
import math
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from lmplace.errors import InputError, LmplaceError
from lmplace.placement.greedy import GreedyPlacer
from lmplace.placement.landmarks import layout_records, write_landmarks
from lmplace.placement.mounts import mount_points
from lmplace.placement.problem import PlacementProblem, build_placement_problem
from lmplace.types import Sites
from lmplace.uniqueness.result import argmax_lowest_id

__all__ = ["BusyError", "ExplorerState", "build_explorer"]

#: Candidates listed by :meth:`ExplorerState.suggest`.
SUGGESTIONS = 5
#: Most states listed as "confused with" a hovered state.
MAX_CONFUSERS = 8
#: Confusers whose posterior share is below this are not listed.
MIN_SHARE = 1e-4
#: The native map is sent whole up to this many pixels; larger maps at a stride (each block
#: occupied if any pixel is, else free if any is), so a page never decodes more than this.
MAX_NATIVE_PX = 4_000_000


def native_payload(grid) -> dict[str, Any] | None:
    """The native occupancy grid for the page: raster pose and base64 int8 cells (-1 unknown,
    0 free, 1 occupied; row 0 at the bottom), at a stride when it has more than
    :data:`MAX_NATIVE_PX` pixels. ``None`` for maps without one (point clouds, meshes)."""
    if grid is None:
        return None
    cells = np.asarray(grid.cells, dtype=np.int8)
    r = grid.raster
    stride = max(1, math.ceil(math.sqrt(cells.size / MAX_NATIVE_PX)))
    if stride > 1:
        rows, cols = -(-cells.shape[0] // stride), -(-cells.shape[1] // stride)
        padded = np.full((rows * stride, cols * stride), -1, dtype=np.int8)
        padded[:cells.shape[0], :cells.shape[1]] = cells
        blocks = padded.reshape(rows, stride, cols, stride)
        occupied, free = (blocks == 1).any((1, 3)), (blocks == 0).any((1, 3))
        cells = np.where(occupied, 1, np.where(free, 0, -1)).astype(np.int8)
    return {"rows": int(cells.shape[0]), "cols": int(cells.shape[1]),
            "resolution_m": float(r.resolution_m * stride), "stride": int(stride),
            "origin_x_m": float(r.origin_x_m), "origin_y_m": float(r.origin_y_m),
            "yaw_rad": float(r.yaw_rad), "cells": _b64(cells, "<i1")}


class BusyError(LmplaceError):
    """The state is running an Auto placement; the request can be retried when it is done."""


def _b64(values: np.ndarray, dtype) -> str:
    """Little-endian base64 of an array (the page decodes it into a typed array)."""
    return base64.b64encode(np.ascontiguousarray(values, dtype=dtype).tobytes()).decode("ascii")


def check_site(value, *, field: str = "site") -> int:
    """A site id from a request: a JSON integer (not a bool, not a float, not a string)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"expected an integer site id, got {value!r}", field=field)
    return int(value)


class _LiveEngine:
    """Engine stand-in whose session is the explorer's live session, so that
    :class:`~lmplace.placement.greedy.GreedyPlacer` (Algorithm 1 and its stop rule) runs on it
    unchanged and every pick lands in the live session at once."""

    def __init__(self, session):
        self._session = session

    def session(self, landmark_ids=()):
        if tuple(landmark_ids) != tuple(self._session.landmark_ids):
            raise RuntimeError("the live session does not hold the expected landmarks")
        return self._session


class _AutoStopped(Exception):
    """Raised from the greedy placer's pick callback when the user pressed Stop."""


@dataclasses.dataclass
class _AutoJob:
    running: bool = False
    picks: int = 0
    objective: float = math.nan
    started: float = 0.0
    seconds: float = 0.0
    stop_requested: bool = False
    stopped_by: str | None = None  # "rule", "user" or "error"
    error: str | None = None
    mode: str = "uniqueness"  # or "coverage" (the reflector layer's rule)


class ExplorerState:
    """A placement problem with a live incremental session and an undo/redo history.

    Parameters
    ----------
    problem : PlacementProblem
        Built on the fast engine (:func:`build_explorer`); its ``existing_ids`` are installed
        landmarks that stay (not removable, order 0 in an export).
    landmark_ids : sequence of int
        The starting layout (removable picks, numbered in this order).
    epsilon : float
        Gradient stop threshold of Auto (:class:`~lmplace.placement.greedy.GreedyPlacer`).
    meta : dict
        ``map`` and ``working_resolution_m`` written into exported layouts, as ``lmplace place``
        does.
    mount_options : MountOptions, optional
        How mount points and stripes are sized (:meth:`mount`, :meth:`export`); default
        :class:`~lmplace.placement.mounts.MountOptions`.
    reflector_layer : ReflectorLayer, optional
        For a landmark-only sensor (``lmplace explore --sensor reflector``): every snapshot
        also carries the layout's coverage and constellation ambiguity
        (:class:`lmplace.explore.reflector.ReflectorLayer`), :meth:`reflector_place` the
        hover panel of a place.
    """

    def __init__(self, problem: PlacementProblem, landmark_ids: Sequence[int] = (), *,
                 epsilon: float = 1.0, meta: dict | None = None, mount_options=None,
                 reflector_layer=None):
        if not hasattr(problem.engine, "n_pairs"):
            raise InputError("the explorer needs the fast engine", field="engine")
        self.problem = problem
        self.epsilon = float(GreedyPlacer(epsilon=epsilon).epsilon)
        self.meta = dict(meta or {})
        self.mount_options = mount_options
        self.reflector_layer = reflector_layer
        self._existing = tuple(int(s) for s in problem.existing_ids)
        self._candidates = {int(s) for s in problem.candidates.ids}
        self._lock = threading.Lock()
        self._job = _AutoJob()
        self._thread: threading.Thread | None = None
        self._mounts: dict[int, dict[str, Any]] = {}
        self.version = 0
        self.last_change_seconds = 0.0
        start = self._check_layout(landmark_ids)
        self._session = problem.engine.session((*self._existing, *start))
        self._layout: tuple[int, ...] = start
        self._history: list[tuple[int, ...]] = [start]
        self._position = 0
        un = problem.uniqueness
        self._n_theta = int(un.states.n_theta)
        self._last_snapshot = self._snapshot()

    # -- locking --------------------------------------------------------------------------
    @contextmanager
    def _engine(self):
        """Hold the engine lock; :class:`BusyError` while Auto runs (it holds the lock)."""
        if self._job.running:
            raise BusyError("Auto placement is running; wait for it or stop it")
        if not self._lock.acquire(timeout=30.0):
            raise BusyError("the engine is busy; try again")
        try:
            if self._job.running:
                raise BusyError("Auto placement is running; wait for it or stop it")
            yield
        finally:
            self._lock.release()

    # -- validation -----------------------------------------------------------------------
    def _check_layout(self, landmark_ids) -> tuple[int, ...]:
        out: list[int] = []
        for s in landmark_ids:
            s = int(s)
            if s in self._existing:
                raise InputError(f"site {s} is an existing landmark already",
                                 field="landmarks")
            if s not in self._candidates:
                raise InputError(f"site {s} is not a candidate (no ideal beam hits it, or it "
                                 "is not allowed)", field="landmarks")
            if s not in out:
                out.append(s)
        return tuple(out)

    def _check_state(self, value) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"expected an integer state index, got {value!r}", field="state")
        m = self.problem.uniqueness.n_states
        if not 0 <= value < m:
            raise InputError(f"expected a state index in 0..{m - 1}, got {value}",
                             field="state")
        return int(value)

    # -- layout changes (all through _apply_layout) ---------------------------------------
    def _remove_landmarks(self, sites: Sequence[int]) -> None:
        """Take ``sites`` out of the live session (the one place removal happens), through
        the engine's :meth:`~lmplace.uniqueness.result.Session.remove`."""
        for site in sites:
            self._session.remove(int(site))

    def _apply_layout(self, target: tuple[int, ...]) -> None:
        """Make the session hold ``existing + target`` (in that order)."""
        start = time.perf_counter()
        gone = [s for s in self._layout if s not in target]
        kept = [s for s in self._layout if s in target]
        if tuple(kept) == target[:len(kept)]:
            if gone:
                self._remove_landmarks(gone)
            for s in target[len(kept):]:
                self._session.add(s)
        else:  # a reordering (undo of a removal in the middle): rebuild in the new order
            self._session = self.problem.engine.session((*self._existing, *target))
        self._layout = target
        self.version += 1
        self.last_change_seconds = time.perf_counter() - start

    def _push(self, target: tuple[int, ...]) -> None:
        self._apply_layout(target)
        del self._history[self._position + 1:]
        self._history.append(target)
        self._position += 1

    # -- public: reading ------------------------------------------------------------------
    @property
    def layout(self) -> tuple[int, ...]:
        """Current picks (site ids, in order; existing landmarks not included)."""
        return self._layout

    @property
    def existing_ids(self) -> tuple[int, ...]:
        return self._existing

    @property
    def session(self):
        """The live incremental session (read only; changes go through this object)."""
        return self._session

    def _site_xy(self, sites) -> np.ndarray:
        return self.problem.positions(sites)

    def _cell_of_sites(self, sites) -> list[int]:
        return [int(c) for c in np.asarray(self.problem.map.site_cells(
            np.asarray(sites, dtype=np.int64)), dtype=np.int64).ravel()]

    def map_payload(self) -> dict[str, Any]:
        """What does not change: the working raster, walls, states and candidate sites.

        Cells are flat ids ``row * cols + col`` of the working raster (row 0 at the bottom);
        ``native`` is the native map (:func:`native_payload`). The page draws both rasters in
        the map frame through their pose (origin and yaw).
        """
        p = self.problem
        grid = p.map.distance_grid(working=True)
        r = grid.raster
        st = p.uniqueness.states
        walls = np.flatnonzero(np.asarray(grid.obstacle_m).ravel() == 0.0)
        rows, cols, _ = r.cell_of(st.xy)
        state_cells = rows * r.cols + cols
        cand = np.asarray(p.candidates.ids, dtype=np.int64)
        return {
            "source": self.meta.get("map"),
            "rows": int(r.rows), "cols": int(r.cols), "resolution_m": float(r.resolution_m),
            "origin_x_m": float(r.origin_x_m), "origin_y_m": float(r.origin_y_m),
            "yaw_rad": float(r.yaw_rad),
            "walls": _b64(walls, "<i4"),
            "n_states": int(len(st)), "n_theta": self._n_theta,
            "state_cells": _b64(state_cells, "<i4"),
            "state_headings": _b64(st.heading_index, "<i4"),
            "candidates": [int(s) for s in cand],
            "candidate_cells": self._cell_of_sites(cand),
            "existing": [int(s) for s in self._existing],
            "existing_cells": self._cell_of_sites(self._existing),
            "objective": p.objective.name, "normalization": p.uniqueness.normalization,
            "epsilon": self.epsilon,
            "pairs": int(p.engine.n_pairs),
            "native": native_payload(getattr(p.map, "grid", None)),
            "reflector": None if self.reflector_layer is None else
            self.reflector_layer.static_payload(),
        }

    def mount(self, site) -> dict[str, Any]:
        """Where the tape of a landmark at ``site`` goes: its mount point and stripe (as
        ``Export`` and ``lmplace sheet`` compute them, with :attr:`mount_options`), the wall's
        ends.

        ``mount`` is ``None`` for a site without a wall face on the native map (clutter) or
        a map without a native grid. Cached per site (a mount depends on the site and the
        fixed :attr:`mount_options` only).
        """
        s = check_site(site)
        if s not in self._candidates and s not in self._existing:
            raise InputError(f"site {s} is not a candidate site", field="site")
        if s in self._mounts:
            return self._mounts[s]
        from lmplace.placement.mounts import wall_ends
        from lmplace.placement.sheet import stripe_offset_m

        grid = getattr(self.problem.map, "grid", None)
        m = None
        if grid is not None and hasattr(self.problem.map, "native_to_working"):
            m = mount_points(self.problem.uniqueness, [s], self.mount_options,
                             strict=False)[0]
        doc: dict[str, Any] = {"site": s, "mount": None, "ends": None, "stripe": None}
        if m is not None:
            ends = wall_ends(grid, m)
            n = np.array([m.normal_x, m.normal_y])
            t = np.array([-n[1], n[0]])  # the installer's right, facing the wall
            c = np.array([m.x_m, m.y_m]) + stripe_offset_m(m, ends) * t
            doc["mount"] = m.as_dict()
            doc["stripe"] = [[float(v) for v in c - 0.5 * m.width_m * t],
                             [float(v) for v in c + 0.5 * m.width_m * t]]
            if ends is not None:
                doc["ends"] = [{"side": side, "distance_m": float(e.distance_m),
                                "kind": e.kind, "x": float(e.x_m), "y": float(e.y_m)}
                               for side, e in zip(("left", "right"), ends, strict=True)]
        self._mounts[s] = doc
        return doc

    def _snapshot(self) -> dict[str, Any]:
        """The current snapshot (engine lock held); also kept for readers during Auto."""
        u_n = self._session.u_n
        p = self.problem
        xy = self._site_xy(self._layout)
        snap = {
            "version": self.version,
            "landmarks": [{"site": int(s), "number": k + 1, "x": float(xy[k, 0]),
                           "y": float(xy[k, 1])} for k, s in enumerate(self._layout)],
            "landmark_cells": self._cell_of_sites(self._layout),
            "average": float(np.mean(u_n)), "minimum": float(np.min(u_n)),
            "objective_value": float(p.objective(u_n, p.weights)),
            "u_n": _b64(u_n, "<f8"),
            "can_undo": self._position > 0,
            "can_redo": self._position < len(self._history) - 1,
            "engine_seconds": self.last_change_seconds,
        }
        if self.reflector_layer is not None:
            snap["reflector"] = self.reflector_layer.payload((*self._existing, *self._layout))
        self._last_snapshot = snap
        return snap

    def snapshot(self) -> dict[str, Any]:
        """The current layout, its per-state ``U_n`` (base64 float64) and average/minimum.

        While Auto runs: the snapshot after its latest pick (Auto refreshes it per pick).
        """
        if self._job.running:
            return self._last_snapshot
        with self._engine():
            return self._snapshot()

    def confusions(self, state, top: int = MAX_CONFUSERS) -> dict[str, Any]:
        """State ``state``'s ``U_n`` and the states it is confused with.

        From the fast engine's surviving pairs of that row: the posterior
        ``p(x~ | z^{x*}, m) = exp(rel) / sum exp(rel)`` of each ``x~`` given the ideal scan of
        ``x`` (pruned pairs are below ``tau`` of the row's maximum and never listed).
        """
        i = self._check_state(state)
        with self._engine():
            tilde, rel = self._session.row_pairs(i)
            u_n = float(self._session.u_n[i])
        share = np.exp(rel - rel.max())
        share /= share.sum()
        st = self.problem.uniqueness.states
        order = np.lexsort((tilde, -share))
        others = (tilde != i) & (share >= MIN_SHARE)
        listed = []
        for j in order:
            t = int(tilde[j])
            if t == i:
                continue
            if not others[j] or len(listed) >= top:
                break
            listed.append({"state": t, "x": float(st.xy[t, 0]), "y": float(st.xy[t, 1]),
                           "heading_deg": float(np.degrees(st.theta[t])),
                           "share": float(share[j])})
        self_share = float(share[tilde == i].sum())
        return {"state": i, "x": float(st.xy[i, 0]), "y": float(st.xy[i, 1]),
                "heading_deg": float(np.degrees(st.theta[i])), "u_n": u_n,
                "self_share": self_share, "pairs": int(len(tilde)),
                "n_confusers": int(others.sum()), "confused_with": listed}

    def reflector_place(self, cell) -> dict[str, Any]:
        """The reflector layer's hover panel for working cell ``cell`` under the current layout
        (:meth:`lmplace.explore.reflector.ReflectorLayer.place_at_cell`)."""
        if self.reflector_layer is None:
            raise InputError("this explorer has no reflector layer (start it with --sensor "
                             "reflector)", field="cell")
        c = check_site(cell, field="cell")
        layout = tuple(lm["site"] for lm in self._last_snapshot["landmarks"])  # as drawn
        return self.reflector_layer.place_at_cell((*self._existing, *layout), c)

    # -- public: changing the layout ------------------------------------------------------
    def add(self, site) -> dict[str, Any]:
        """Place a landmark at candidate ``site``; returns the new snapshot."""
        s = check_site(site)
        with self._engine():
            if s in self._existing:
                raise InputError(f"{s} already holds an existing landmark", field="site")
            self._session._check_new(s)  # the sessions' own check: a candidate, not placed
            self._push((*self._layout, s))
            return self._snapshot()

    def remove(self, site) -> dict[str, Any]:
        """Remove the landmark at ``site``; returns the new snapshot."""
        s = check_site(site)
        with self._engine():
            if s in self._existing:
                raise InputError(f"{s} is an existing landmark (--existing); it stays",
                                 field="site")
            if s not in self._layout:
                raise InputError(f"{s} holds no landmark", field="site")
            self._push(tuple(x for x in self._layout if x != s))
            return self._snapshot()

    def undo(self) -> dict[str, Any]:
        """Go back to the previous layout (400 when there is none)."""
        with self._engine():
            if self._position == 0:
                raise InputError("nothing to undo", field="undo")
            self._position -= 1
            self._apply_layout(self._history[self._position])
            return self._snapshot()

    def redo(self) -> dict[str, Any]:
        """Go forward to the next layout (400 when there is none)."""
        with self._engine():
            if self._position >= len(self._history) - 1:
                raise InputError("nothing to redo", field="redo")
            self._position += 1
            self._apply_layout(self._history[self._position])
            return self._snapshot()

    def _check_objective(self, objective) -> str:
        """``"uniqueness"`` (the problem's objective, Algorithm 1) or ``"coverage"`` (the
        reflector layer's rule); None is the layer's default (coverage with a reflector
        layer)."""
        if objective is None:
            return "uniqueness" if self.reflector_layer is None else "coverage"
        if objective not in ("uniqueness", "coverage"):
            raise InputError(f"expected 'uniqueness' or 'coverage', got {objective!r}",
                             field="objective")
        if objective == "coverage" and self.reflector_layer is None:
            raise InputError("coverage suggestions need the reflector layer (start the "
                             "explorer with --sensor reflector)", field="objective")
        return objective

    def _coverage_candidates(self) -> np.ndarray:
        if getattr(self, "_cov_candidates", None) is None:
            self._cov_candidates = self.reflector_layer.coverage_candidates(
                self.problem.candidates.ids)
        return self._cov_candidates

    def _coverage_step(self, count: int) -> tuple[list[dict[str, Any]], float]:
        """The ``count`` best candidates by the coverage rule (engine lock held): the first is
        the pick of ``place --objective coverage`` from this layout (gain: places below ``K``
        that see it; gains within the greedy's tie tolerance by the problem's objective
        after adding it, from the live session; then the lowest id), the rest by gain, then
        id. Empty when no candidate gains (every coverable place is covered)."""
        from lmplace.placement.coverage import _TIE

        p = self.problem
        layer = self.reflector_layer
        layout = (*self._existing, *self._layout)
        ids, gains, places, reach = layer.coverage_gains(layout, self._coverage_candidates())
        current = float(layer.evaluate_coverage(layout)[0].share)
        if not len(ids) or not gains.max() > _TIE:
            return [], current
        best = float(gains.max())
        order = np.lexsort((ids, -gains))
        tied = np.sort(ids[gains >= best - _TIE])
        values: dict[int, float] = {}
        first = int(tied[0])
        if len(tied) > 1:
            vals = np.asarray(self._session.values_of(tied, p.objective, p.weights),
                              dtype=np.float64)
            values = {int(t): float(v) for t, v in zip(tied, vals, strict=True)}
            if np.isfinite(vals).any():
                top = float(np.nanmax(vals))
                first = int(tied[np.flatnonzero(vals >= top - 1e-12)[0]])
        j = int(np.flatnonzero(ids == first)[0])
        order = np.concatenate([[j], order[order != j]])[:count]
        xy = self._site_xy(ids[order])
        return [{"site": int(ids[j]), "x": float(xy[k, 0]), "y": float(xy[k, 1]),
                 "gain": float(gains[j]), "places": int(places[j]), "reach": int(reach[j]),
                 "value": values.get(int(ids[j]))} for k, j in enumerate(order)], current

    def suggest(self, count: int = SUGGESTIONS, objective: str | None = None
                ) -> dict[str, Any]:
        """One exact greedy step: the ``count`` best candidates with their objective gains.

        Every remaining candidate is evaluated exactly
        (:meth:`~lmplace.uniqueness.result.Session.candidate_values`); ties go to the lowest
        id, so the first suggestion is the pick of Algorithm 1. With ``objective="coverage"``
        (the default with a reflector layer) the step is the coverage greedy's instead
        (:meth:`_coverage_step`): ``gain`` is the greedy's gain (the weight of the places
        below ``K`` that see the candidate, a place weighing its states), ``places`` their
        number, ``reach`` those it brings to ``K``, ``value`` the objective after it for the
        tied ones (None otherwise), ``current`` the covered share.
        """
        p = self.problem
        if self._check_objective(objective) == "coverage":
            with self._engine():
                start = time.perf_counter()
                cands, current = self._coverage_step(count)
                seconds = time.perf_counter() - start
            return {"objective": "coverage", "min_visible": self.reflector_layer.min_visible,
                    "current": current, "seconds": seconds, "candidates": cands}
        with self._engine():
            start = time.perf_counter()
            values = self._session.candidate_values(p.objective, p.weights)
            current = float(p.objective(self._session.u_n, p.weights))
            seconds = time.perf_counter() - start
        ids = np.asarray(p.uniqueness.candidates.ids, dtype=np.int64)
        ok = np.isfinite(values)
        ids, values = ids[ok], values[ok]
        order = np.lexsort((ids, -values))
        if len(order):  # the first is Algorithm 1's pick: near-ties (TIE_TOL) to the lowest id
            first, _ = argmax_lowest_id(values, ids)
            j = int(np.flatnonzero(ids == first)[0])
            order = np.concatenate([[j], order[order != j]])
        order = order[:count]
        xy = self._site_xy(ids[order]) if len(order) else np.zeros((0, 2))
        return {"objective": p.objective.name, "current": current, "seconds": seconds,
                "candidates": [{"site": int(ids[j]), "x": float(xy[k, 0]),
                                "y": float(xy[k, 1]), "value": float(values[j]),
                                "gain": float(values[j] - current)}
                               for k, j in enumerate(order)]}

    # -- Auto (greedy to the stop rule, in a thread) --------------------------------------
    def start_auto(self, objective: str | None = None) -> dict[str, Any]:
        """Start greedy placement from the current layout until the stop rule; returns the
        job status at once (poll :meth:`auto_status`). With ``objective="coverage"`` (the
        default with a reflector layer) the greedy is the coverage rule's
        (:meth:`_coverage_step`'s first pick each time) until no candidate gains, as ``place
        --objective coverage`` stops; the job's ``objective`` is then the covered share."""
        mode = self._check_objective(objective)
        with self._engine():
            value = float(self.problem.objective(self._session.u_n, self.problem.weights)) \
                if mode == "uniqueness" else float(self.reflector_layer.evaluate_coverage(
                    (*self._existing, *self._layout))[0].share)
            self._job = _AutoJob(running=True, started=time.perf_counter(), objective=value,
                                 mode=mode)
            target = self._run_auto if mode == "uniqueness" else self._run_auto_coverage
            self._thread = threading.Thread(target=target, name="lmplace-auto",
                                            daemon=True)
            self._thread.start()
            return self.auto_status()

    def _run_auto(self) -> None:
        job = self._job
        with self._lock:
            before = self._layout
            try:
                placed = set(self._session.landmark_ids)
                pick = ~np.isin(self.problem.candidates.ids, list(placed))
                cands = self.problem.candidates
                problem = dataclasses.replace(
                    self.problem, engine=_LiveEngine(self._session),
                    existing_ids=tuple(self._session.landmark_ids),
                    candidates=Sites(cands.ids[pick], cands.positions[pick]))
                placer = GreedyPlacer(epsilon=self.epsilon, objective=self.problem.objective)

                def on_pick(k: int, _site: int, value: float, _gain: float,
                            _session) -> None:
                    job.picks, job.objective = k, value
                    job.seconds = time.perf_counter() - job.started
                    self._layout = self._picks()
                    self.version += 1
                    self._snapshot()  # pages follow Auto pick by pick
                    if job.stop_requested:
                        raise _AutoStopped

                placer.on_pick = on_pick
                placer.place(problem)
                job.stopped_by = "rule"
            except _AutoStopped:
                job.stopped_by = "user"
            except Exception as exc:  # reported to the page; the layout so far is kept
                job.stopped_by, job.error = "error", f"{type(exc).__name__}: {exc}"
            finally:
                self._finish_auto(job, before)

    def _run_auto_coverage(self) -> None:
        job = self._job
        with self._lock:
            before = self._layout
            try:
                while not job.stop_requested:
                    cands, _ = self._coverage_step(1)
                    if not cands:
                        break
                    self._session.add(cands[0]["site"])
                    self._layout = self._picks()
                    job.picks += 1
                    job.objective = float(self.reflector_layer.evaluate_coverage(
                        (*self._existing, *self._layout))[0].share)
                    job.seconds = time.perf_counter() - job.started
                    self.version += 1
                    self._snapshot()  # pages follow Auto pick by pick
                job.stopped_by = "user" if job.stop_requested else "rule"
            except Exception as exc:  # reported to the page; the layout so far is kept
                job.stopped_by, job.error = "error", f"{type(exc).__name__}: {exc}"
            finally:
                self._finish_auto(job, before)

    def _finish_auto(self, job, before) -> None:
        after = self._picks()
        self._layout = after
        if after != before:
            del self._history[self._position + 1:]
            self._history.append(after)
            self._position += 1
            self.version += 1
        self._snapshot()
        job.seconds = time.perf_counter() - job.started
        job.running = False

    def _picks(self) -> tuple[int, ...]:
        return tuple(s for s in self._session.landmark_ids if s not in self._existing)

    def stop_auto(self) -> dict[str, Any]:
        """Ask a running Auto to stop after its current pick (the picks so far are kept)."""
        self._job.stop_requested = True
        return self.auto_status()

    def auto_status(self) -> dict[str, Any]:
        """Progress of the last Auto: running, picks so far, objective, how it stopped."""
        j = self._job
        return {"running": j.running, "picks": j.picks,
                "objective": None if math.isnan(j.objective) else j.objective,
                "seconds": (time.perf_counter() - j.started) if j.running else j.seconds,
                "stopped_by": j.stopped_by, "error": j.error, "version": self.version,
                "mode": j.mode}

    def wait_auto(self, timeout: float | None = None) -> None:
        """Block until a running Auto has finished (tests, shutdown)."""
        if self._thread is not None:
            self._thread.join(timeout)

    # -- export ---------------------------------------------------------------------------
    def export(self, out_dir: Path | str) -> dict[str, Any]:
        """Write ``landmarks.yaml`` and ``landmarks.csv`` as ``lmplace place`` does.

        Same writer (:func:`~lmplace.placement.landmarks.write_landmarks`) and fields (mount
        points with :attr:`mount_options`):
        existing landmarks (order 0) then the picks in order, each with its objective gain
        in that order (:meth:`~lmplace.placement.problem.PlacementProblem.trace`).
        """
        p = self.problem
        with self._engine():
            layout = self._layout
            trace = p.trace(layout)
        ids = (*self._existing, *layout)
        records = layout_records(layout, p.positions(ids), existing_ids=self._existing,
                                 gains=np.diff(trace),
                                 mounts=mount_points(p.uniqueness, ids, self.mount_options,
                                                     strict=False))
        meta = {"map": self.meta.get("map"),
                "working_resolution_m": self.meta.get("working_resolution_m"),
                "placer": "explore", "objective": p.objective.name,
                "objective_before": float(trace[0]), "objective_after": float(trace[-1])}
        yaml_path, csv_path = write_landmarks(records, out_dir, meta=meta)
        return {"files": [str(yaml_path), str(csv_path)], "landmarks": len(ids),
                "objective_before": float(trace[0]), "objective_after": float(trace[-1])}


def build_explorer(map, sensor=None, *, objective: str = "avg", n_theta: int = 4,
                   normalization: str = "self", existing_ids: Sequence[int] = (),
                   landmark_ids: Sequence[int] = (), epsilon: float = 1.0,
                   tau: float = 1e-12, weights=None,
                   progress: Callable[[int, int], None] | None = None,
                   meta: dict | None = None, registry=None,
                   mount_options=None, reflector_sensor=None,
                   min_visible: int = 3) -> ExplorerState:
    """Build the problem and the fast engine for ``map`` and wrap them in an explorer state.

    Parameters
    ----------
    map : MapModel
    sensor : SensorModel, optional
        A likelihood-field sensor (default: ``likelihood-field`` with its defaults).
    objective : str
        Registered objective name (``avg``, ``min``): Suggest and Auto maximize it.
    existing_ids : sequence of int
        Installed landmarks (kept, not removable).
    landmark_ids : sequence of int
        The starting layout (removable).
    epsilon : float
        Auto's gradient stop threshold.
    tau : float
        Fast-engine pruning threshold.
    progress : callable, optional
        ``progress(rows_done, rows_total)`` while the engine screens pairs.
    mount_options : MountOptions, optional
        Mount point and stripe sizing of the page's mounts and of Export.
    reflector_sensor : SensorModel, optional
        A landmark-only sensor: adds the reflector layer (coverage of ``min_visible``
        reflectors, constellation ambiguity; :mod:`lmplace.explore.reflector`).
    """
    from lmplace.registry import get_registry

    registry = registry or get_registry()
    sensor = sensor or registry.create("sensor", "likelihood-field")
    problem = build_placement_problem(
        map, sensor, objective=registry.create("objective", objective), engine="fast",
        n_theta=n_theta, normalization=normalization, existing_ids=existing_ids,
        weights=weights, engine_options={"tau": tau, "progress": progress})
    layer = None
    if reflector_sensor is not None:
        from lmplace.explore.reflector import ReflectorLayer

        layer = ReflectorLayer(map, reflector_sensor, n_theta=n_theta, min_visible=min_visible)
    return ExplorerState(problem, landmark_ids, epsilon=epsilon, meta=meta,
                         mount_options=mount_options, reflector_layer=layer)
