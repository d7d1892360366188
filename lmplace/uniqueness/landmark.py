"""Uniqueness for landmark-only sensors: paper eq. 5 with the sensor's own ideal detections.

The reference engine replays a state's ideal *beam* scan; a landmark-only sensor (the reflector
scanner, ``observes = "landmarks"``) observes the landmarks it detects, and what it detects
depends on the landmark set (range, incidence, line of sight, angular separation). This engine
does eq. 5 literally for it: for a landmark set ``m`` it computes, once, what every state
detects (:meth:`~lmplace.sensing.reflector.ReflectorSensor.landmark_visibility`), takes state
``x``'s detections as its ideal scan ``z^{x*}`` and scores it from every state ``x~`` with the
sensor's constellation likelihood::

    log U(x, m) = -logsumexp_x~ log p(z^{x*} | x~, m)

``O(M² D E)`` per evaluation (``D`` detections, ``E`` expected reflectors per state); its
session re-evaluates everything per candidate (the paper's Algorithm 1 done literally), so it
is for small maps and for checking layouts. Without landmarks every state's scan is empty and
all states score alike: ``U_n = 1/M``.

References
----------
D. Meyer-Delius, M. Beinhofer, A. Kleiner, W. Burgard, ICRA 2011, eq. (5).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy.special import logsumexp

from lmplace._recent import RecentValues
from lmplace.errors import InputError
from lmplace.interfaces import Engine
from lmplace.uniqueness.problem import UniquenessProblem, check_memory
from lmplace.uniqueness.reference import ReferenceSession

__all__ = ["LandmarkEngine"]


class LandmarkEngine(Engine):
    """Eq. 5 over all pairs of states for a landmark-only sensor (module docstring).

    Parameters
    ----------
    problem : UniquenessProblem
        Its sensor must observe landmarks (``observes = "landmarks"``, with
        ``reflectors``/``evaluator``).
    """

    name = "landmark"

    def __init__(self, problem: UniquenessProblem):
        if getattr(problem.sensor, "observes", "beams") != "landmarks":
            raise InputError(f"the landmark engine needs a landmark-only sensor (such as "
                             f"reflector), got {problem.sensor.label}", field="engine")
        self.problem = problem
        m = len(problem.states)
        check_memory(m * 64 * 24, problem.memory_limit_bytes,
                     f"the landmark engine ({m:,} states)")
        self._models: RecentValues[tuple] = RecentValues(4)

    def _model(self, landmarks: tuple[int, ...]):
        """``(evaluator, expected)`` for a landmark set (the last few kept)."""
        key = tuple(sorted(landmarks))
        p = self.problem

        def model() -> tuple:
            ev = p.sensor.evaluator(p.map, np.asarray(key, dtype=np.int64), working=True)
            return ev, ev.expected(p.states.poses)

        return self._models.get(key, model)

    def loglik_row(self, x: int, landmarks: Iterable[int] = ()) -> np.ndarray:
        """``log p(z^{x*} | x~, m)`` for every state ``x~`` ``(M,)``."""
        ev, exp = self._model(tuple(int(i) for i in landmarks))
        seen = exp.visible[x]
        return ev.score(exp.ranges[x, seen], exp.bearings_rad[x, seen], exp)

    def evaluate_rows(self, landmark_ids: Iterable[int], rows: Iterable[int]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``(log_u, log_un)`` for the given state indices only."""
        landmarks = self._checked_landmarks(landmark_ids)
        rows = np.asarray(list(rows), dtype=np.int64)
        log_u, log_un = np.empty(len(rows)), np.empty(len(rows))
        for i, x in enumerate(rows):
            ll = self.loglik_row(int(x), landmarks)
            lse = float(logsumexp(ll))
            log_u[i] = -lse
            log_un[i] = ll[x] - lse
        return log_u, log_un

    def _checked_landmarks(self, landmark_ids: Iterable[int]) -> np.ndarray:
        """The problem's checked landmark ids; only the ``"self"`` normalization exists here."""
        landmarks = self.problem.check_landmarks(landmark_ids)
        if self.problem.normalization != "self":
            raise _self_normalization_only()
        return landmarks

    @property
    def bound_constant(self) -> float:
        """Not defined for a landmark-only sensor: its landmark-free scan is empty."""
        raise _self_normalization_only()

    def session(self, landmark_ids: Iterable[int] = ()) -> ReferenceSession:
        """A literal incremental session (full re-evaluation per candidate)."""
        return ReferenceSession(self, landmark_ids)


def _self_normalization_only() -> InputError:
    return InputError("the landmark engine supports normalization 'self' only (the paper's "
                      "bound is a laser's landmark-free scan)", field="normalization")
