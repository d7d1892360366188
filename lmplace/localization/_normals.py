"""Standard normals of a numpy ``Generator`` in bulk: ``rng.standard_normal`` bit for bit, faster.

numpy's ``Generator.standard_normal`` (and numba's port of it, which the filter step used)
draws each normal by a call through the bit generator's function pointer. For the default
bit generator (``PCG64``) this module instead takes the generator's raw 64-bit words in one
block (``bit_generator.random_raw``, a C loop), turns them into normals by numpy's ziggurat
in compiled code (:func:`_ziggurat`: the same tables, the same branches, the same word per
branch, ``log1p``/``exp`` of the C library as numpy's), asking for more words only as the
draws need them (never one that numpy would not have drawn). The values and the generator's
state afterwards are those of ``rng.standard_normal(shape)`` (tested on millions of draws,
wedge and tail branches included, ``tests/localization/test_compiled_step.py``). Other bit
generators take numba's port (:func:`_standard_normal`).

References
----------
G. Marsaglia, W. W. Tsang, "The ziggurat method for generating random variables", J. Stat.
Softw. 5(8), 2000; numpy ``random/src/distributions/distributions.c``
(``random_standard_normal``) and ``ziggurat_constants.h`` (numba ships the same tables).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.np.random._constants import (
    fi_double,
    ki_double,
    wi_double,
    ziggurat_nor_inv_r,
    ziggurat_nor_r,
)

__all__ = ["bulk_standard_normal"]

_KI = np.ascontiguousarray(ki_double, dtype=np.uint64)
_WI = np.ascontiguousarray(wi_double, dtype=np.float64)
_FI = np.ascontiguousarray(fi_double, dtype=np.float64)
_R = float(ziggurat_nor_r)
_INV_R = float(ziggurat_nor_inv_r)
_TO_DOUBLE = 1.0 / 9007199254740992.0


@nb.njit(cache=True, nogil=True, boundscheck=False)
def _ziggurat(words, out, i):
    """Fill ``out[i:]`` with normals from ``words``; returns ``(i, used)``: the first normal
    not drawn and the words consumed. A draw that would need a word past the end is left
    whole (``used`` stops at its first word) so that it can be redone with more words."""
    ki, wi, fi, r_tail, inv_r = _KI, _WI, _FI, _R, _INV_R  # compiled in as constants
    n = out.shape[0]
    n_words = words.shape[0]
    pos = 0
    while i < n:
        start = pos
        done = False
        x = 0.0
        while True:  # numpy's random_standard_normal, one iteration per rejected word
            if pos >= n_words:
                break
            r = words[pos]
            pos += 1
            idx = r & np.uint64(0xFF)
            r >>= np.uint64(8)
            sign = r & np.uint64(1)
            rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
            # rabs < 2**52 converts exactly through int64; times +-1 is exact: numpy's
            # ``if sign: x = -x`` without a branch that a random sign would mispredict
            x = float(np.int64(rabs)) * wi[idx] * (1.0 - 2.0 * float(np.int64(sign)))
            if rabs < ki[idx]:
                done = True
                break
            if idx == 0:  # the tail: pairs of doubles until accepted
                while pos + 1 < n_words:
                    u1 = float(np.int64(words[pos] >> np.uint64(11))) * _TO_DOUBLE
                    u2 = float(np.int64(words[pos + 1] >> np.uint64(11))) * _TO_DOUBLE
                    pos += 2
                    xx = -inv_r * np.log1p(-u1)
                    yy = -np.log1p(-u2)
                    if yy + yy > xx * xx:
                        x = -(r_tail + xx) if (rabs >> np.uint64(8)) & np.uint64(1) else (
                            r_tail + xx)
                        done = True
                        break
                break  # accepted, or out of words inside the tail (redo the draw)
            if pos >= n_words:
                break
            u = float(np.int64(words[pos] >> np.uint64(11))) * _TO_DOUBLE
            pos += 1
            if (fi[idx - 1] - fi[idx]) * u + fi[idx] < np.exp(-0.5 * x * x):
                done = True
                break
        if not done:
            return i, start
        out[i] = x
        i += 1
    return i, pos


@nb.njit(cache=True, nogil=True)
def _standard_normal(rng, rows, cols):
    """numba's port of numpy's ziggurat, one draw at a time (any bit generator)."""
    return rng.standard_normal((rows, cols))


def bulk_standard_normal(rng: np.random.Generator, shape: tuple[int, int],
                         out: np.ndarray | None = None) -> np.ndarray:
    """``rng.standard_normal(shape)`` (float64, C order), leaving ``rng`` in the same state,
    written into ``out`` when given (a C-contiguous float64 array of that shape)."""
    rows, cols = (int(v) for v in shape)
    if out is None:
        out = np.empty((rows, cols))
    bits = rng.bit_generator
    if type(bits) is not np.random.PCG64:
        out[...] = _standard_normal(rng, rows, cols)
        return out
    flat = out.reshape(-1)
    n = flat.shape[0]
    # Never draw a word that the ziggurat will not use: numpy's own sampler would leave it
    # for the next draw (and stepping back with ``advance`` would drop the bit generator's
    # buffered 32-bit half word, which ``integers`` uses). Each normal takes at least one
    # word and an unfinished draw at least one more than it was given, so asking for as
    # many words as normals remain never overshoots; about 1 % of the draws take a second
    # word (wedges, tail), so a few short rounds follow the first.
    words = bits.random_raw(n)
    i, used = _ziggurat(words, flat, 0)
    while i < n:
        words = np.concatenate([words[used:], bits.random_raw(n - i)])
        i, used = _ziggurat(words, flat, i)
    return out
