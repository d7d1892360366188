"""Localization metrics (paper sec. VI-A and VI-C).

- :func:`fraction_within`: weighted fraction of particles within ``radius_m`` (default 1.5 m)
  of the true position -- after resampling the weights are equal and this is the plain fraction
  of particles the paper plots (Fig. 4, 5, 7).
- :func:`pose_error`: position error (metres) and absolute heading error (radians) of an
  estimate, e.g. the weighted mean pose (Fig. 8).
- :func:`convergence_step`: the first update after which a per-step series stays on the good
  side of a threshold until the end.
"""

from __future__ import annotations

import numpy as np

from lmplace.localization.motion import wrap_angle

#: The paper's radius around the true pose.
DEFAULT_RADIUS_M = 1.5


def fraction_within(particles: np.ndarray, true_pose: np.ndarray,
                    radius_m: float = DEFAULT_RADIUS_M,
                    weights: np.ndarray | None = None) -> float:
    """Weighted fraction of particles whose position lies within ``radius_m`` of the truth.

    Parameters
    ----------
    particles : ndarray, shape (P, 3) or (P, 2)
    true_pose : array_like, shape (3,) or (2,)
    radius_m : float
        Radius (inclusive), metres.
    weights : ndarray, shape (P,), optional
        Particle weights (normalized or not); equal when omitted.
    """
    p = np.asarray(particles, dtype=np.float64)
    t = np.asarray(true_pose, dtype=np.float64)
    d2 = (p[:, 0] - t[0]) ** 2 + (p[:, 1] - t[1]) ** 2
    inside = d2 <= radius_m * radius_m
    if weights is None:
        return float(np.mean(inside))
    w = np.asarray(weights, dtype=np.float64)
    return float(w[inside].sum() / w.sum())


def pose_error(estimate: np.ndarray, true_pose: np.ndarray) -> tuple[float, float]:
    """``(position error m, |heading error| rad)`` of ``estimate`` ``(3,)``."""
    e = np.asarray(estimate, dtype=np.float64)
    t = np.asarray(true_pose, dtype=np.float64)
    return (float(np.hypot(e[0] - t[0], e[1] - t[1])),
            float(abs(wrap_angle(e[2] - t[2]))) if len(e) > 2 else float("nan"))


def position_errors(estimates: np.ndarray, true_poses: np.ndarray) -> np.ndarray:
    """Position errors ``(T,)`` of estimates ``(T, >=2)`` against truths ``(T, >=2)``."""
    e = np.asarray(estimates, dtype=np.float64)
    t = np.asarray(true_poses, dtype=np.float64)
    return np.hypot(e[:, 0] - t[:, 0], e[:, 1] - t[:, 1])


def convergence_step(values: np.ndarray, threshold: float, *, above: bool = False) -> int | None:
    """Number of updates after which ``values`` stays below (or above) ``threshold``.

    ``values[t]`` is the metric after ``t + 1`` measurement updates. The result is the
    smallest ``n >= 1`` such that ``values[t] < threshold`` (``> threshold`` with
    ``above=True``) for every ``t >= n - 1`` through the end of the run, or None if the last
    value is not on the good side (the filter did not converge, or diverged again).

    Examples: mean-pose error below 1 m (``convergence_step(err, 1.0)``), fraction of particles
    within 1.5 m above 0.5 (``convergence_step(frac, 0.5, above=True)``).
    """
    v = np.asarray(values, dtype=np.float64)
    good = v > threshold if above else v < threshold
    if len(v) == 0 or not good[-1]:
        return None
    bad = np.flatnonzero(~good)
    return 1 if len(bad) == 0 else int(bad[-1]) + 2


def rmse(errors: np.ndarray) -> float:
    """Root mean square of errors ``(T,)``."""
    e = np.asarray(errors, dtype=np.float64)
    return float(np.sqrt(np.mean(e * e)))
