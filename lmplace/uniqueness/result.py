"""Result and session types shared by the uniqueness engines (:class:`UniquenessResult` lives in
:mod:`lmplace.types`, beside the other values that flow between the steps, so that the engine
base class :class:`lmplace.interfaces.Engine` can return it; it is re-exported here)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Objective
from lmplace.types import UniquenessResult

__all__ = ["MIN_COUNT_RTOL", "TIE_TOL", "Session", "UniquenessResult", "argmax_lowest_id",
           "argmax_min_ties", "min_tie_keys"]

#: Objective values closer than ``TIE_TOL * max(1, |best|)`` count as ties (go to the lowest id),
#: so that rounding in different summation orders cannot change a pick.
TIE_TOL = 1e-12
#: For the *min u* tie rule: states with ``U_n <= min * (1 + MIN_COUNT_RTOL)`` count as at the
#: minimum (mirror states agree to rounding, ~1e-12; engines to the pruning bound, ~1e-9).
MIN_COUNT_RTOL = 1e-6


def argmax_lowest_id(values: np.ndarray, ids: np.ndarray) -> tuple[int | None, float]:
    """``(id, value)`` of the largest finite value; near-ties (:data:`TIE_TOL`) -> lowest id."""
    values = np.asarray(values, dtype=np.float64)
    ids = np.asarray(ids, dtype=np.int64)
    ok = np.isfinite(values)
    if not ok.any():
        return None, float("nan")
    best = float(values[ok].max())
    tied = ok & (values >= best - TIE_TOL * max(1.0, abs(best)))
    i = int(np.flatnonzero(tied)[np.argmin(ids[tied])])
    return int(ids[i]), float(values[i])


def min_tie_keys(u_n: np.ndarray, weights: np.ndarray | None = None) -> tuple[float, int, float]:
    """``(minimum, states at the minimum, mean)`` of ``U_n``: the keys of the *min u* rule.

    The minimum and the count are over the states with positive weight, the count within
    :data:`MIN_COUNT_RTOL`; the mean is weighted (eq. 6). See :func:`argmax_min_ties`.
    """
    u = np.asarray(u_n, dtype=np.float64)
    if weights is None:
        inside, mean = u, float(np.mean(u))
    else:
        w = np.asarray(weights, dtype=np.float64)
        inside, mean = u[w > 0], float(np.dot(w, u) / w.sum())
    low = float(np.min(inside))
    return low, int(np.count_nonzero(inside <= low * (1.0 + MIN_COUNT_RTOL))), mean


def argmax_min_ties(keys: np.ndarray, ids: np.ndarray) -> tuple[int | None, float]:
    """``(id, minimum)`` of the best candidate under the *min u* rule, lexicographically:

    1. the largest minimum of ``U_n`` (ties within :data:`TIE_TOL`, as in
       :func:`argmax_lowest_id`);
    2. then the fewest states at that minimum (within :data:`MIN_COUNT_RTOL`): a landmark that
       lifts one of two mirror states is progress even though the minimum stays;
    3. then the largest mean ``U_n`` (ties within :data:`TIE_TOL`);
    4. then the lowest id.

    ``keys`` ``(n, 3)``: the :func:`min_tie_keys` of each candidate (NaN rows are skipped).
    Without steps 2-3 every candidate ties when the minimum is a mirror pair that no single
    landmark lifts, and the picks degenerate to the lowest ids in a row (docs/placement.md).
    """
    keys = np.asarray(keys, dtype=np.float64).reshape(-1, 3)
    ids = np.asarray(ids, dtype=np.int64)
    ok = np.all(np.isfinite(keys), axis=1)
    if not ok.any():
        return None, float("nan")
    low, count, mean = keys[:, 0], keys[:, 1], keys[:, 2]
    best = float(low[ok].max())
    tied = ok & (low >= best - TIE_TOL * max(1.0, abs(best)))
    tied &= count == count[tied].min()
    best_mean = float(mean[tied].max())
    tied &= mean >= best_mean - TIE_TOL * max(1.0, abs(best_mean))
    i = int(np.flatnonzero(tied)[np.argmin(ids[tied])])
    return int(ids[i]), float(low[i])


def check_weights(weights, m: int) -> np.ndarray | None:
    """Validated per-state weights ``(M,)`` (finite, >= 0, not all 0) or None."""
    if weights is None:
        return None
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (m,):
        raise InputError(f"expected {m} state weights, got shape {w.shape}", field="weights")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise InputError("expected finite weights >= 0, not all zero", field="weights")
    return w


class Session(ABC):
    """Incremental evaluation for greedy placement (one landmark set that grows).

    Attributes
    ----------
    u_n : ndarray, shape (M,)
        Current normalized uniqueness.
    landmark_ids : tuple of int
        Current landmarks in the order added.
    """

    def __init__(self, problem):
        self.problem = problem
        self._cand_ids = np.asarray(problem.candidates.ids, dtype=np.int64)
        self._cand_index = {int(s): i for i, s in enumerate(self._cand_ids)}

    @property
    @abstractmethod
    def u_n(self) -> np.ndarray:
        """Current normalized uniqueness ``(M,)``."""

    @property
    def log_un(self) -> np.ndarray:
        """Log of :attr:`u_n`."""
        return np.log(self.u_n)

    @property
    @abstractmethod
    def landmark_ids(self) -> tuple[int, ...]:
        """Current landmarks, in the order added."""

    @abstractmethod
    def candidate_values(self, objective: Objective, weights=None) -> np.ndarray:
        """Objective ``(N,)`` after adding each candidate (NaN for candidates already placed)."""

    def candidate_min_keys(self, weights=None) -> np.ndarray:
        """:func:`min_tie_keys` ``(N, 3)`` after adding each candidate (NaN rows for placed
        ones): what :meth:`best_candidate` ranks by for a ``min`` objective."""
        raise NotImplementedError(f"{type(self).__name__} has no min-u tie keys")

    def best_candidate(self, objective: Objective, weights=None) -> tuple[int | None, float]:
        """``(site_id, value)`` of the candidate maximizing the objective (ties: lowest id).

        For an objective with ``reduction == "min"`` (*min u*) ties of the minimum are broken
        by :func:`argmax_min_ties` (fewest states at the minimum, then the largest mean, then
        the lowest id). ``(None, nan)`` when every candidate is placed.
        """
        if getattr(objective, "reduction", None) == "min":
            return argmax_min_ties(self.candidate_min_keys(weights), self._cand_ids)
        return argmax_lowest_id(self.candidate_values(objective, weights), self._cand_ids)

    @abstractmethod
    def add(self, site_id: int) -> None:
        """Place a landmark at candidate ``site_id``."""

    def remove(self, site_id: int) -> None:
        """Take away the landmark at ``site_id`` (placed by :meth:`add` or at the start).

        Afterwards :attr:`u_n` / :attr:`log_un` equal those of a fresh session with the
        remaining landmarks (within the engine's pruning bound), and :attr:`landmark_ids`
        keeps the order of the remaining ones.
        """
        raise NotImplementedError(f"{type(self).__name__} cannot remove landmarks")

    @staticmethod
    def _site(site_id) -> int:
        try:
            s = int(site_id)
        except (TypeError, ValueError):
            raise InputError(f"expected a site id, got {site_id!r}", field="site_id") from None
        if s != site_id:
            raise InputError(f"expected an integer site id, got {site_id!r}", field="site_id")
        return s

    def _check_placed(self, site_id) -> int:
        s = self._site(site_id)
        if s not in self.landmark_ids:
            raise InputError(f"site {s} holds no landmark", field="site_id")
        return s

    def _check_new(self, site_id) -> int:
        s = self._site(site_id)
        if s not in self._cand_index:
            raise InputError(f"site {s} is not a candidate (no ideal beam hits it, or it is "
                             "not allowed)", field="site_id")
        if s in self.landmark_ids:
            raise InputError(f"site {s} already holds a landmark", field="site_id")
        return s
