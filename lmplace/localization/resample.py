"""Compiled particle resamplers (numba), drawing from a numpy ``Generator``.

filterpy's resamplers are Python loops (2.5-4.6 ms at 10,000 particles, more than the whole
weight update) and draw from numpy's global random state. The compiled systematic and
stratified resamplers here perform filterpy's exact arithmetic (positions ``(u + i) / N``
against ``cumsum(w)``), and they take the very draws filterpy would make after the filter seeds
it from its Generator (a ``RandomState`` seeded with the same word), without touching numpy's
global state: a filter run gives bit for bit the particles it gave with filterpy. filterpy's
resamplers stay selectable as references (:data:`RESAMPLERS`, names ``filterpy-*``).

Those draws (``RandomState(seed).random_sample(n)``, legacy MT19937 seeding) are computed by a
compiled MT19937 (:func:`legacy_uniforms`, tested equal to ``RandomState``): building a
``RandomState`` costs about 90 µs, more than the resampling itself.

References
----------
M. Matsumoto, T. Nishimura, "Mersenne Twister: a 623-dimensionally equidistributed uniform
pseudo-random number generator", ACM TOMACS 8(1), 1998 (``init_genrand``, ``genrand_int32``).
G. Kitagawa, "Monte Carlo filter and smoother for non-Gaussian nonlinear state space models",
J. Comput. Graph. Stat. 5(1), 1996 (systematic resampling). R. Douc, O. Cappé, E. Moulines,
"Comparison of resampling schemes for particle filtering", ISPA 2005.
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np

__all__ = ["RESAMPLERS", "legacy_uniforms", "reference_resample_indices", "resample_indices",
           "stratified_indices", "systematic_indices"]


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


_MT_N, _MT_M = 624, 397
_U32 = np.uint64(0xFFFFFFFF)


@nb.njit(cache=True, nogil=True)
def _mt_twist(key):
    upper, lower, matrix_a = np.uint64(0x80000000), np.uint64(0x7FFFFFFF), np.uint64(0x9908B0DF)
    one, zero = np.uint64(1), np.uint64(0)
    for i in range(_MT_N):
        y = (key[i] & upper) | (key[(i + 1) % _MT_N] & lower)
        key[i] = key[(i + _MT_M) % _MT_N] ^ (y >> one) ^ (matrix_a if y & one else zero)


@nb.njit(cache=True, nogil=True, inline="always")
def _mt_next(key, pos):
    """``(word, pos)``: the next tempered 32-bit output of the MT19937 state ``key`` at
    ``pos``, twisting the state first when it is used up."""
    if pos == _MT_N:
        _mt_twist(key)
        pos = 0
    y = key[pos]
    y ^= y >> np.uint64(11)
    y ^= (y << np.uint64(7)) & np.uint64(0x9D2C5680)
    y ^= (y << np.uint64(15)) & np.uint64(0xEFC60000)
    y ^= y >> np.uint64(18)
    return y & _U32, pos + 1


@nb.njit(cache=True, nogil=True)
def _legacy_uniforms(seed, n):
    """MT19937 seeded by ``init_genrand(seed)``; ``n`` doubles ``(a >> 5, b >> 6)`` as numpy's
    legacy ``random_sample`` makes them."""
    key = np.empty(_MT_N, np.uint64)
    s = np.uint64(seed) & _U32
    for pos in range(_MT_N):
        key[pos] = s
        s = (np.uint64(1812433253) * (s ^ (s >> np.uint64(30))) + np.uint64(pos + 1)) & _U32
    out = np.empty(n, np.float64)
    pos = _MT_N
    for i in range(n):
        a, pos = _mt_next(key, pos)
        b, pos = _mt_next(key, pos)
        out[i] = ((a >> np.uint64(5)) * 67108864.0 + (b >> np.uint64(6))) / 9007199254740992.0
    return out


def legacy_uniforms(seed: int, n: int | None = None):
    """``np.random.RandomState(seed).random_sample(n)`` without building a ``RandomState``.

    ``seed`` in ``[0, 2**32)`` (numpy's legacy integer seeding, ``init_genrand``); a float
    when ``n`` is None, else an array ``(n,)``.
    """
    if not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed must be in [0, 2**32), got {seed}")
    out = _legacy_uniforms(np.uint64(seed), 1 if n is None else int(n))
    return float(out[0]) if n is None else out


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
    return legacy_uniforms(int(rng.integers(2**32)), size)


def _randomstate_draws(rng: np.random.Generator, size: int | None = None):
    """:func:`_filterpy_draws` from a freshly built ``RandomState`` (the reference)."""
    return np.random.RandomState(int(rng.integers(2**32))).random_sample(size)


def _compiled_systematic(weights: np.ndarray, rng: np.random.Generator,
                         draws=_filterpy_draws) -> np.ndarray:
    return systematic_indices(weights, draws(rng))


def _compiled_stratified(weights: np.ndarray, rng: np.random.Generator,
                         draws=_filterpy_draws) -> np.ndarray:
    return stratified_indices(weights, draws(rng, len(weights)))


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


def reference_resample_indices(name: str, weights: np.ndarray,
                               rng: np.random.Generator) -> np.ndarray:
    """:func:`resample_indices` with the compiled resamplers' uniforms drawn by a fresh
    ``numpy.random.RandomState`` instead of :func:`legacy_uniforms` (the reference path)."""
    compiled = {"systematic": _compiled_systematic, "stratified": _compiled_stratified}
    if name in compiled:
        return compiled[name](weights, rng, draws=_randomstate_draws)
    return RESAMPLERS[name](weights, rng)
