"""Objectives: reduce per-state normalized uniqueness to one number to maximize.

References
----------
D. Meyer-Delius, M. Beinhofer, A. Kleiner, W. Burgard, "Using Artificial Landmarks to Reduce the
Ambiguity in the Environment of a Mobile Robot", ICRA 2011: eq. (6) (``avg``) and the *min u*
baseline of section VI-A (``min``).
"""

from __future__ import annotations

import numpy as np

from lmplace.interfaces import Objective, ObjectiveContext, objective_value

__all__ = ["AverageUniqueness", "MinimumUniqueness", "ObjectiveContext", "objective_value"]


def _check_weights(u_n: np.ndarray, weights: np.ndarray | None) -> np.ndarray | None:
    if weights is None:
        return None
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != u_n.shape:
        raise ValueError(f"weights must have shape {u_n.shape}, got {weights.shape}")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0) or not np.any(weights > 0):
        raise ValueError("weights must be finite, >= 0 and not all zero")
    return weights


class AverageUniqueness(Objective):
    """Weighted mean of normalized uniqueness, ``sum_x w_x U_n(x) / sum_x w_x`` (eq. 6).

    Weights (for example how often robots pass a state) default to 1.
    """

    name = "avg"
    reduction = "mean"

    def __call__(self, u_n: np.ndarray, weights: np.ndarray | None = None, *,
                 context: ObjectiveContext | None = None) -> float:
        u_n = np.asarray(u_n, dtype=np.float64)
        if u_n.size == 0:
            raise ValueError("no states to average over")
        w = _check_weights(u_n, weights)
        if w is None:
            return float(np.mean(u_n))
        return float(np.dot(w, u_n) / w.sum())


class MinimumUniqueness(Objective):
    """Minimum normalized uniqueness over the states with positive weight (*min u*)."""

    name = "min"
    reduction = "min"

    def __call__(self, u_n: np.ndarray, weights: np.ndarray | None = None, *,
                 context: ObjectiveContext | None = None) -> float:
        u_n = np.asarray(u_n, dtype=np.float64)
        if u_n.size == 0:
            raise ValueError("no states to take the minimum over")
        w = _check_weights(u_n, weights)
        if w is None:
            return float(np.min(u_n))
        return float(np.min(u_n[w > 0]))
