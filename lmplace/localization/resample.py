"""Compiled particle resamplers (numba), drawing from a numpy ``Generator``.

filterpy's resamplers are Python loops (2.5-4.6 ms at 10,000 particles, more than the whole
weight update) and draw from numpy's global random state. The compiled systematic and
stratified resamplers here perform filterpy's exact arithmetic (positions ``(u + i) / N``
against ``cumsum(w)``), and they take the very draws filterpy would make after the filter seeds
it from its Generator (a ``RandomState`` seeded with the same word), without touching numpy's
global state: a filter run gives bit for bit the particles it gave with filterpy. filterpy's
resamplers stay selectable as references (:data:`RESAMPLERS`, names ``filterpy-*``).

References
----------
G. Kitagawa, "Monte Carlo filter and smoother for non-Gaussian nonlinear state space models",
J. Comput. Graph. Stat. 5(1), 1996 (systematic resampling). R. Douc, O. Cappé, E. Moulines,
"Comparison of resampling schemes for particle filtering", ISPA 2005.
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np

__all__ = ["RESAMPLERS", "resample_indices", "systematic_indices", "stratified_indices"]


@nb.njit(cache=True, nogil=True)
def _resample(cumulative, u):
    """Sample ``i`` takes the particle whose cumulative-weight interval holds ``(u[i] + i) / N``
    (stratified; systematic is the case of one ``u`` for every stratum)."""
    n = cumulative.shape[0]
    out = np.empty(n, np.int64)
    j = 0
    for i in range(n):
        pos = (u[i] + i) / n
        # filterpy's loop: advance j until the position falls below the cumulative weight;
        # the guard keeps float round-off in the last cumulative weight from running off.
        while j < n - 1 and not pos < cumulative[j]:
            j += 1
        out[i] = j
    return out


def systematic_indices(weights: np.ndarray, u: float) -> np.ndarray:
    """Systematic resampling: indices ``(N,)`` for normalized ``weights`` and one draw ``u``.

    ``u`` is uniform in ``[0, 1)``; sample ``i`` takes the particle whose cumulative-weight
    interval holds ``(u + i) / N``.
    """
    w = np.ascontiguousarray(weights, dtype=np.float64)
    return _resample(np.cumsum(w), np.full(len(w), float(u)))


def stratified_indices(weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Stratified resampling: one uniform draw per stratum, ``u`` ``(N,)`` in ``[0, 1)``."""
    w = np.ascontiguousarray(weights, dtype=np.float64)
    return _resample(np.cumsum(w), np.ascontiguousarray(u, dtype=np.float64))


def _filterpy(name: str) -> Callable[[np.ndarray, np.random.Generator], np.ndarray]:
    def resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        import filterpy.monte_carlo as fmc

        # filterpy draws from numpy's global state: seed it from the filter's Generator.
        np.random.seed(int(rng.integers(2**32)))  # noqa: NPY002
        idx = np.asarray(getattr(fmc, f"{name}_resample")(weights), dtype=np.int64)
        return np.minimum(idx, len(weights) - 1)

    resample.__doc__ = f"filterpy's ``{name}_resample`` (reference), seeded from ``rng``."
    return resample


def _filterpy_draws(rng: np.random.Generator, size: int | None = None):
    """The uniform draw(s) filterpy makes once numpy's global state is seeded from ``rng``."""
    return np.random.RandomState(int(rng.integers(2**32))).random_sample(size)


def _compiled_systematic(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return systematic_indices(weights, _filterpy_draws(rng))


def _compiled_stratified(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return stratified_indices(weights, _filterpy_draws(rng, len(weights)))


#: Resamplers by name: ``(weights, rng) -> indices``. ``systematic`` and ``stratified`` are
#: compiled; ``residual`` and ``multinomial`` are filterpy's (no compiled form); ``filterpy-*``
#: are filterpy's loops (the references of the compiled ones).
RESAMPLERS: dict[str, Callable[[np.ndarray, np.random.Generator], np.ndarray]] = {
    "systematic": _compiled_systematic,
    "stratified": _compiled_stratified,
    "residual": _filterpy("residual"),
    "multinomial": _filterpy("multinomial"),
    "filterpy-systematic": _filterpy("systematic"),
    "filterpy-stratified": _filterpy("stratified"),
    "filterpy-residual": _filterpy("residual"),
    "filterpy-multinomial": _filterpy("multinomial"),
}


def resample_indices(name: str, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices ``(N,)`` drawn by the resampler ``name`` (:data:`RESAMPLERS`)."""
    return RESAMPLERS[name](weights, rng)
