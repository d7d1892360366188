"""The reference uniqueness engine: paper eq. (5) literally, over all pairs of states.

For every state ``x`` it scores x's ideal scan from every state ``x~`` with the sensor model and
takes ``log U(x) = -logsumexp_x~ log p(z^{x*} | x~, m)``. Plain numpy, ``O(M² K)`` per
evaluation; its session (:class:`ReferenceSession`) re-evaluates everything for each candidate,
which is the paper's Algorithm 1 done literally. It is the ground truth the fast engine is
tested against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import numpy as np
from scipy.special import logsumexp

from lmplace.interfaces import Objective, objective_value
from lmplace.types import Scan
from lmplace.uniqueness.problem import UniquenessProblem, check_memory
from lmplace.uniqueness.result import Session, UniquenessResult, check_weights, min_tie_keys

__all__ = ["ReferenceEngine", "ReferenceSession"]


class ReferenceEngine:
    """Brute-force uniqueness (eq. 5) over all ``M²`` pairs.

    Parameters
    ----------
    problem : UniquenessProblem
    """

    name = "reference"

    def __init__(self, problem: UniquenessProblem):
        self.problem = problem
        st, sc = problem.states, problem.scans
        m, k = len(st), sc.ranges.shape[1]
        # per-row temporaries: endpoints, cells, distances, terms: ~10 (M, K) float arrays
        check_memory(m * k * 8 * 12 + m * k * 17, problem.memory_limit_bytes,
                     f"the reference engine ({m:,} states x {k} beams)")
        self._lf = bool(getattr(problem.sensor, "likelihood_field", False))
        self._bound_const: float | None = None
        if self._lf:
            grid = problem.map.distance_grid(working=True)
            self._raster = grid.raster
            self._obst = np.asarray(grid.obstacle_m, dtype=np.float64)
            ucos, usin = problem.directions
            self._ucos = ucos[st.heading_index]  # (M, K): cos(theta~ + phi_k) per state x~
            self._usin = usin[st.heading_index]

    # -- literal log-likelihoods ------------------------------------------------------------
    def _landmark_field(self, landmarks: tuple[int, ...]) -> np.ndarray:
        if not landmarks:
            return np.full(self._obst.shape, np.inf)
        lm = self.problem.map.landmark_distance_grid(np.asarray(landmarks, dtype=np.int64),
                                                     working=True)
        return np.asarray(lm, dtype=np.float64)

    def _terms(self, r, flags, ex, ey, lm_field) -> np.ndarray:
        """Per-beam log N(min(d, d_max); 0, sigma) for endpoints ``(..., Kv)``; summed."""
        s = self.problem.sensor
        rows, cols, inside = self._raster.cell_of(np.stack([ex, ey], -1))
        rr = np.where(inside, rows, 0)
        cc = np.where(inside, cols, 0)
        d_obst = np.where(inside, self._obst[rr, cc], np.inf)
        d_lm = np.where(inside, lm_field[rr, cc], np.inf)
        d = np.minimum(np.where(flags, d_lm, d_obst), s.max_dist_m)
        sigma = np.where(flags, s.sigma_landmark_m, s.sigma_range_m)
        term = -0.5 * math.log(2 * math.pi) - np.log(sigma) - d * d / (2.0 * sigma * sigma)
        return term.sum(axis=-1)

    def loglik_row(self, x: int, landmarks: tuple[int, ...] = (),
                   lm_field: np.ndarray | None = None) -> np.ndarray:
        """``log p(z^{x*} | x~, m)`` for every state ``x~`` ``(M,)``."""
        p = self.problem
        sc = p.scans
        flags = np.isin(sc.hit_ids[x], np.asarray(landmarks, dtype=np.int64)) & (
            sc.hit_ids[x] >= 0)
        if not self._lf:
            scan = Scan(sc.ranges[x], flags, sc.bearings_rad, sc.hit_ids[x])
            return np.asarray(p.sensor.log_likelihood(p.map, np.asarray(landmarks, np.int64),
                                                      scan, p.states.poses, working=True))
        if lm_field is None:
            lm_field = self._landmark_field(landmarks)
        r = sc.ranges[x]
        valid = np.isfinite(r)
        rv = r[valid]
        xy = p.states.xy
        ex = xy[:, 0:1] + rv[None, :] * self._ucos[:, valid]
        ey = xy[:, 1:2] + rv[None, :] * self._usin[:, valid]
        return self._terms(rv, flags[valid][None, :], ex, ey, lm_field)

    def self_loglik(self, landmarks: tuple[int, ...] = ()) -> np.ndarray:
        """``log p(z^{x*} | x, m)`` ``(M,)`` (the diagonal)."""
        p = self.problem
        sc = p.scans
        m = len(p.states)
        if not self._lf:
            return np.array([self.loglik_row(x, landmarks)[x] for x in range(m)])
        lm_field = self._landmark_field(landmarks)
        flags = np.isin(sc.hit_ids, np.asarray(landmarks, dtype=np.int64)) & (sc.hit_ids >= 0)
        valid = np.isfinite(sc.ranges)
        r = np.where(valid, sc.ranges, 0.0)
        xy = p.states.xy
        ex = xy[:, 0:1] + r * self._ucos
        ey = xy[:, 1:2] + r * self._usin
        s = p.sensor
        rows, cols, inside = self._raster.cell_of(np.stack([ex, ey], -1))
        rr, cc = np.where(inside, rows, 0), np.where(inside, cols, 0)
        d = np.where(flags, np.where(inside, lm_field[rr, cc], np.inf),
                     np.where(inside, self._obst[rr, cc], np.inf))
        d = np.minimum(d, s.max_dist_m)
        sigma = np.where(flags, s.sigma_landmark_m, s.sigma_range_m)
        term = -0.5 * math.log(2 * math.pi) - np.log(sigma) - d * d / (2.0 * sigma * sigma)
        return np.where(valid, term, 0.0).sum(axis=1)

    @property
    def bound_constant(self) -> float:
        """``min_x log p(z^{x*} | x, ∅)``: the paper's normalizer (``"bound"``)."""
        if self._bound_const is None:
            self._bound_const = float(np.min(self.self_loglik(())))
        return self._bound_const

    # -- evaluation -----------------------------------------------------------------------
    def evaluate_rows(self, landmark_ids: Iterable[int], rows: Iterable[int]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``(log_u, log_un)`` for the given state indices only (for timing subsets)."""
        landmarks = self.problem.check_landmarks(landmark_ids)
        rows = np.asarray(list(rows), dtype=np.int64)
        lm_field = self._landmark_field(landmarks) if self._lf else None
        log_u = np.empty(len(rows))
        log_un = np.empty(len(rows))
        bound = self.bound_constant if self.problem.normalization == "bound" else 0.0
        for i, x in enumerate(rows):
            ll = self.loglik_row(int(x), landmarks, lm_field)
            lse = float(logsumexp(ll))
            log_u[i] = -lse
            log_un[i] = ll[x] - lse if self.problem.normalization == "self" else bound - lse
        return log_u, log_un

    def evaluate(self, landmark_ids: Iterable[int] = ()) -> UniquenessResult:
        """Uniqueness of every state with landmarks at ``landmark_ids``."""
        start = time.perf_counter()
        landmarks = self.problem.check_landmarks(landmark_ids)
        log_u, log_un = self.evaluate_rows(landmarks, range(len(self.problem.states)))
        return UniquenessResult(log_u, log_un, landmarks, self.name,
                                time.perf_counter() - start, self.problem.normalization,
                                {"pairs": len(log_u) ** 2})

    def session(self, landmark_ids: Iterable[int] = ()) -> ReferenceSession:
        """A literal incremental session (full re-evaluation per candidate)."""
        return ReferenceSession(self, landmark_ids)


class ReferenceSession(Session):
    """Algorithm 1 done literally: every candidate value is a full :meth:`evaluate`."""

    def __init__(self, engine: ReferenceEngine, landmark_ids: Iterable[int] = ()):
        super().__init__(engine.problem)
        self.engine = engine
        self._landmarks = list(engine.problem.check_landmarks(landmark_ids))
        self._result = engine.evaluate(self._landmarks)

    @property
    def u_n(self) -> np.ndarray:
        return self._result.u_n

    @property
    def log_un(self) -> np.ndarray:
        return self._result.log_un

    @property
    def landmark_ids(self) -> tuple[int, ...]:
        return tuple(self._landmarks)

    def candidate_values(self, objective: Objective, weights=None) -> np.ndarray:
        placed = set(self._landmarks)
        out = np.full(len(self._cand_ids), np.nan)
        for i, site in enumerate(self._cand_ids):
            if int(site) in placed:
                continue
            ids = (*self._landmarks, int(site))
            out[i] = objective_value(objective, self.engine.evaluate(ids).u_n, weights,
                                     engine=self.engine, landmark_ids=ids)
        return out

    def candidate_min_keys(self, weights=None) -> np.ndarray:
        w = check_weights(weights, len(self.problem.states))
        placed = set(self._landmarks)
        out = np.full((len(self._cand_ids), 3), np.nan)
        for i, site in enumerate(self._cand_ids):
            if int(site) not in placed:
                out[i] = min_tie_keys(self.engine.evaluate([*self._landmarks, int(site)]).u_n, w)
        return out

    def add(self, site_id: int) -> None:
        s = self._check_new(site_id)
        self._landmarks.append(s)
        self._result = self.engine.evaluate(self._landmarks)

    def remove(self, site_id: int) -> None:
        s = self._check_placed(site_id)
        self._landmarks.remove(s)
        self._result = self.engine.evaluate(self._landmarks)
