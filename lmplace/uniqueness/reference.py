"""The reference uniqueness engine: paper eq. (5) literally, over all pairs of states.

For every state ``x`` it scores x's ideal scan from every state ``x~`` with the sensor's own
weighting function (:meth:`lmplace.interfaces.SensorModel.evaluator` on the working map, so any
sensor plugin works here) and takes ``log U(x) = -logsumexp_x~ log p(z^{x*} | x~, m)``.
``O(M² K)`` per evaluation; its session (:class:`ReferenceSession`) re-evaluates everything for
each candidate, which is the paper's Algorithm 1 done literally (keeping each candidate's
evaluation until the landmarks change, so that scoring a round under several objectives and
weights evaluates each candidate once). It is the ground truth the fast engine is tested against.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy.special import logsumexp

from lmplace._recent import RecentValues
from lmplace.interfaces import Engine, Objective, objective_value
from lmplace.types import Scan
from lmplace.uniqueness.problem import UniquenessProblem, check_memory
from lmplace.uniqueness.result import Session, check_weights, min_tie_keys

__all__ = ["ReferenceEngine", "ReferenceSession"]

#: :meth:`ReferenceEngine.evaluate_rows` scores this many ``log p`` values (rows x states) at a
#: time (32 MB of float64)
ROW_BLOCK_VALUES = 2 ** 22


class ReferenceEngine(Engine):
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
        # per row: endpoints, cells and terms of (M, K) float arrays inside the evaluator;
        # a block of rows' log-likelihoods
        check_memory(m * k * 8 * 12 + m * k * 17 + 8 * min(m * m, ROW_BLOCK_VALUES + m),
                     problem.memory_limit_bytes,
                     f"the reference engine ({m:,} states x {k} beams)")
        self._bound_const: float | None = None
        self._evaluators: RecentValues = RecentValues(4)

    # -- literal log-likelihoods ------------------------------------------------------------
    def evaluator(self, landmarks: tuple[int, ...] = ()):
        """The sensor's weighting function on the working map with ``landmarks`` (cached for
        the last few landmark sets: a session re-evaluates one set per candidate)."""
        key = tuple(sorted(int(i) for i in landmarks))
        p = self.problem
        return self._evaluators.get(key, lambda: p.sensor.evaluator(
            p.map, np.asarray(key, dtype=np.int64), working=True))

    def _scan(self, x: int, landmarks: tuple[int, ...]) -> Scan:
        sc = self.problem.scans
        flags = np.isin(sc.hit_ids[x], np.asarray(landmarks, dtype=np.int64)) & (
            sc.hit_ids[x] >= 0)
        return Scan(sc.ranges[x], flags, sc.bearings_rad, sc.hit_ids[x])

    def loglik_row(self, x: int, landmarks: tuple[int, ...] = (),
                   evaluator=None) -> np.ndarray:
        """``log p(z^{x*} | x~, m)`` for every state ``x~`` ``(M,)``."""
        ev = self.evaluator(landmarks) if evaluator is None else evaluator
        return np.asarray(ev.log_likelihood(self._scan(x, landmarks), self.problem.states.poses),
                          dtype=np.float64)

    def self_loglik(self, landmarks: tuple[int, ...] = ()) -> np.ndarray:
        """``log p(z^{x*} | x, m)`` ``(M,)`` (the diagonal)."""
        ev = self.evaluator(landmarks)
        poses = self.problem.states.poses
        return np.array([float(ev.log_likelihood(self._scan(x, landmarks), poses[x:x + 1])[0])
                         for x in range(len(poses))])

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
        ev = self.evaluator(landmarks)
        log_u = np.empty(len(rows))
        log_un = np.empty(len(rows))
        bound = self.bound_constant if self.problem.normalization == "bound" else 0.0
        block = max(1, ROW_BLOCK_VALUES // max(1, self.problem.n_states))
        for start in range(0, len(rows), block):
            xs = rows[start:start + block]
            ll = np.stack([self.loglik_row(int(x), landmarks, ev) for x in xs])
            # one logsumexp per block of rows: the values row by row calls give, bit for bit,
            # without scipy's per-call overhead (most of the reference's time on tiny maps)
            lse = logsumexp(ll, axis=1)
            log_u[start:start + len(xs)] = -lse
            log_un[start:start + len(xs)] = (ll[np.arange(len(xs)), xs] - lse
                                             if self.problem.normalization == "self"
                                             else bound - lse)
        return log_u, log_un

    def session(self, landmark_ids: Iterable[int] = ()) -> ReferenceSession:
        """A literal incremental session (full re-evaluation per candidate)."""
        return ReferenceSession(self, landmark_ids)


#: a session keeps the round's evaluations (one ``(M,)`` float array per candidate) only while
#: they take at most this much memory; beyond it every call evaluates again
ROUND_CACHE_BYTES = 64 * 2 ** 20


class ReferenceSession(Session):
    """Algorithm 1 done literally: every candidate value is a full :meth:`evaluate` (of any
    :class:`~lmplace.interfaces.Engine`: the landmark engine's sessions are these too).

    ``evaluate`` is a function of the landmark set alone, so the ``U_n`` of the current
    landmarks plus one candidate is kept from the first call that needs it until a landmark is
    added or removed (when the round's arrays fit :data:`ROUND_CACHE_BYTES`): the values are
    the ones a fresh evaluation gives, bit for bit.
    """

    def __init__(self, engine: Engine, landmark_ids: Iterable[int] = ()):
        super().__init__(engine.problem)
        self.engine = engine
        self._landmarks = list(engine.problem.check_landmarks(landmark_ids))
        self._result = engine.evaluate(self._landmarks)
        self._keep_round = (len(self._cand_ids) * len(engine.problem.states) * 8
                            <= ROUND_CACHE_BYTES)
        self._round: dict[int, np.ndarray] = {}

    def _u_n_with(self, site: int) -> np.ndarray:
        """``U_n`` with the current landmarks and ``site`` (a full evaluation, kept for the
        round)."""
        if site in self._round:
            return self._round[site]
        u_n = self.engine.evaluate([*self._landmarks, site]).u_n
        if self._keep_round:
            self._round[site] = u_n
        return u_n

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
            out[i] = objective_value(objective, self._u_n_with(int(site)), weights,
                                     engine=self.engine, landmark_ids=ids)
        return out

    def candidate_min_keys(self, weights=None) -> np.ndarray:
        w = check_weights(weights, len(self.problem.states))
        placed = set(self._landmarks)
        out = np.full((len(self._cand_ids), 3), np.nan)
        for i, site in enumerate(self._cand_ids):
            if int(site) not in placed:
                out[i] = min_tie_keys(self._u_n_with(int(site)), w)
        return out

    def add(self, site_id: int) -> None:
        s = self._check_new(site_id)
        self._landmarks.append(s)
        self._round.clear()
        self._result = self.engine.evaluate(self._landmarks)

    def remove(self, site_id: int) -> None:
        s = self._check_placed(site_id)
        self._landmarks.remove(s)
        self._round.clear()
        self._result = self.engine.evaluate(self._landmarks)
