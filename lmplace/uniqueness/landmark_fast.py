"""Fast eq. 5 for landmark-only sensors: only the pairs of states whose constellations overlap.

The ``landmark`` engine (:mod:`lmplace.uniqueness.landmark`) scores every state's ideal
detections from every state, ``O(M²)``. Most of those pairs share nothing: the constellation
likelihood (:class:`~lmplace.sensing.reflector.ReflectorEvaluator`) associates a detection
with an expected reflector only when the association beats "clutter + miss",
``g = log p_D + log N(Δr; σ_r) + log N(Δφ; σ_φ) > log κ + log(1 - p_D)``, that is when the
normalized range-bearing distance is within the gate ``Δr²/σ_r² + Δφ²/σ_φ² < 2c`` with
``c = log p_D - log 2π - log σ_r - log σ_φ - log κ - log(1 - p_D)`` (about 6 σ with the
defaults). A pair ``(x, x~)`` with no detection of ``x`` inside the gate of a reflector
``x~`` expects has no association, and its log-likelihood is exactly

    D_x · log κ + E_x~ · log(1 - p_D)

(every detection clutter, every expected reflector missed): it depends on the two
constellations' *sizes* only. So this engine

1. puts every (state, visible reflector) pair as a point ``(range, bearing)`` (relative to the
   state's heading, what the state detects and what it expects: the same set) into a grid of
   gate-sized cells, bearing wrapping around;
2. joins the points with their neighbours within the gate (a fixed-radius self-join over the
   3 × 3 cells around each): the *associable* entries ``(x, i, x~, j, g)``;
3. per pair ``(x, x~)`` with any associable entry, runs the evaluator's greedy one-to-one
   association on those entries (in descending ``g``, ties by detection then reflector index:
   the same picks in the same order as the evaluator's repeated argmax, so the same sum);
4. adds every other state through the histogram of constellation sizes: with ``H_n`` the
   states expecting ``n`` reflectors and ``A_n(x)`` those among ``x``'s associable partners,
   ``Σ_n (H_n - A_n(x)) exp(D_x log κ + n log(1 - p_D))`` (integer counts, no cancellation).

The result is eq. 5 over *all* pairs, equal to the ``landmark`` engine up to the summation
order of the log-sum-exp (``1e-12`` in ``log U``; tests/uniqueness/test_landmark_fast.py);
the cost follows the associable entries (:attr:`LandmarkFastEngine.last_stats`), not ``M²``.
What every state detects (:meth:`~lmplace.sensing.reflector.ReflectorEvaluator.expected`, the
raycasts) is computed once per landmark set as in the ``landmark`` engine.

References
----------
D. Meyer-Delius, M. Beinhofer, A. Kleiner, W. Burgard, ICRA 2011, eq. (5).
J. L. Bentley, D. F. Stanat, E. H. Williams, "The complexity of finding fixed-radius near
neighbors", Information Processing Letters 6(6), 1977 (the cell grid).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import numba
import numpy as np

from lmplace.errors import InputError
from lmplace.resources import check_memory
from lmplace.uniqueness.landmark import LandmarkEngine
from lmplace.uniqueness.result import UniquenessResult

__all__ = ["LandmarkFastEngine", "association_gate"]

_LOG_2PI = math.log(2.0 * math.pi)
#: Bytes per associable entry (state pair, indices, value, sort keys and order).
_ENTRY_BYTES = 64


def association_gate(params: tuple) -> float:
    """``2c``: the squared normalized range-bearing distance below which a detection can be
    associated with an expected reflector (module docstring); ``<= 0`` when none can.

    ``params`` are the evaluator's ``(σ_r, σ_φ, log p_D, log(1 - p_D), log κ)``.
    """
    sr, sb, log_pd, log_miss, log_clutter = params
    norm = -_LOG_2PI - math.log(sr) - math.log(sb)
    return 2.0 * (log_pd + norm - (log_clutter + log_miss))


@numba.njit(cache=True)
def _join(pr, pb, key, order, ukeys, ustart, ucount, nb, br, from_row, sigma_r, sigma_b,
          log_pd, thr, fill, e_x, e_i, e_y, e_j, e_g):  # pragma: no cover - compiled
    """Entries of every point ``p`` (from a row with ``from_row``) against the points ``q`` in
    the 3 x 3 cells around it with ``g > thr``; counts only unless ``fill``."""
    norm = -_LOG_2PI - math.log(sigma_r) - math.log(sigma_b)
    n = 0
    n_pts = len(pr)
    for p in range(n_pts):
        if not from_row[p]:
            continue
        k = key[p]
        kr = k // nb
        kb = k % nb
        for dkr in range(-1, 2):
            r2 = kr + dkr
            if r2 < 0:
                continue
            for dkb in range(-1, 2):
                if nb < 3 and dkb != 0:
                    continue
                b2 = (kb + dkb) % nb
                k2 = r2 * nb + b2
                u = np.searchsorted(ukeys, k2)
                if u >= len(ukeys) or ukeys[u] != k2:
                    continue
                for t in range(ustart[u], ustart[u] + ucount[u]):
                    q = order[t]
                    # the evaluator's arithmetic (lmplace.sensing.reflector), operand by operand
                    dr = (pr[p] - pr[q]) / sigma_r
                    db = pb[p] - pb[q]
                    db = (db + math.pi) % (2.0 * math.pi) - math.pi
                    db /= sigma_b
                    g = log_pd + norm - 0.5 * (dr * dr + db * db)
                    if g > thr:
                        if fill:
                            e_x[n] = br[p, 0]
                            e_i[n] = br[p, 1]
                            e_y[n] = br[q, 0]
                            e_j[n] = br[q, 2]
                            e_g[n] = g
                        n += 1
    return n


@numba.njit(cache=True)
def _pair_logliks(e_x, e_i, e_y, e_j, e_g, n_vis, n_refl, max_det, log_miss, log_clutter
                  ):  # pragma: no cover - compiled
    """Per pair ``(x, x~)`` of the sorted entries: the greedy association's log-likelihood.
    Returns ``(pair_x, pair_y, pair_ll)``."""
    n = len(e_x)
    n_pairs = 0
    for t in range(n):
        if t == 0 or e_x[t] != e_x[t - 1] or e_y[t] != e_y[t - 1]:
            n_pairs += 1
    px = np.empty(n_pairs, np.int64)
    py = np.empty(n_pairs, np.int64)
    pll = np.empty(n_pairs)
    used_i = np.full(max(max_det, 1), -1, np.int64)
    used_j = np.full(max(n_refl, 1), -1, np.int64)
    k = -1
    total = 0.0
    assigned = 0
    for t in range(n + 1):
        new = t == n or t == 0 or e_x[t] != e_x[t - 1] or e_y[t] != e_y[t - 1]
        if new and k >= 0:
            d = n_vis[px[k]]
            pll[k] = total + (d - assigned) * log_clutter + (n_vis[py[k]] - assigned) * log_miss
        if t == n:
            break
        if new:
            k += 1
            px[k] = e_x[t]
            py[k] = e_y[t]
            total = 0.0
            assigned = 0
        if used_i[e_i[t]] != k and used_j[e_j[t]] != k:
            used_i[e_i[t]] = k
            used_j[e_j[t]] = k
            total += e_g[t]
            assigned += 1
    return px, py, pll


@numba.njit(cache=True)
def _rows_lse(rows, pair_ptr, py, pll, n_vis, hist, log_miss, log_clutter
              ):  # pragma: no cover - compiled
    """``(log_u, log_un)`` of each row from its pairs and the size histogram of the rest."""
    m = len(rows)
    log_u = np.empty(m)
    log_un = np.empty(m)
    n_max = len(hist)
    a = np.zeros(n_max, np.int64)
    for r in range(m):
        x = rows[r]
        lo, hi = pair_ptr[x], pair_ptr[x + 1]
        d = n_vis[x]
        self_ll = d * log_clutter + n_vis[x] * log_miss
        top = -np.inf
        for t in range(lo, hi):
            a[n_vis[py[t]]] += 1
            if py[t] == x:
                self_ll = pll[t]
            if pll[t] > top:
                top = pll[t]
        for n in range(n_max):
            if hist[n] - a[n] > 0:
                v = d * log_clutter + n * log_miss
                if v > top:
                    top = v
        s = 0.0
        for t in range(lo, hi):
            s += math.exp(pll[t] - top)
        for n in range(n_max):
            c = hist[n] - a[n]
            if c > 0:
                s += c * math.exp(d * log_clutter + n * log_miss - top)
            a[n] = 0
        lse = top + math.log(s)
        log_u[r] = -lse
        log_un[r] = self_ll - lse
    return log_u, log_un


class LandmarkFastEngine(LandmarkEngine):
    """Eq. 5 for a landmark-only sensor over the associable pairs only (module docstring).

    Same problems, results and session as :class:`~lmplace.uniqueness.landmark.LandmarkEngine`
    (``normalization`` ``"self"``); :attr:`last_stats` tells what the last evaluation compared.

    Parameters
    ----------
    problem : UniquenessProblem
        Its sensor must observe landmarks (``observes = "landmarks"``) and have the
        reflector's evaluator (``expected``, ``score`` and its parameters).
    """

    name = "landmark-fast"

    def __init__(self, problem):
        super().__init__(problem)
        self.last_stats: dict = {}

    def evaluate_rows(self, landmark_ids: Iterable[int], rows: Iterable[int]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``(log_u, log_un)`` for the given state indices only (every state enters each sum)."""
        landmarks = self._checked_landmarks(landmark_ids)
        rows = np.asarray(list(rows), dtype=np.int64).reshape(-1)
        ev, exp = self._model(tuple(int(i) for i in landmarks))
        params = getattr(ev, "_params", None)
        if params is None or not hasattr(exp, "visible"):
            raise InputError(f"the landmark-fast engine needs the reflector's evaluator, got "
                             f"{type(ev).__name__}", field="engine")
        start = time.process_time()
        m = len(self.problem.states)
        vis = np.asarray(exp.visible, dtype=bool)
        n_vis = vis.sum(1).astype(np.int64)
        sx, sj = np.nonzero(vis)  # row-major: per state, reflectors ascending
        pr = np.ascontiguousarray(exp.ranges[sx, sj], dtype=np.float64)
        pb = np.ascontiguousarray(exp.bearings_rad[sx, sj], dtype=np.float64)
        first = np.concatenate([[0], np.cumsum(n_vis)])[:-1]
        si = np.arange(len(sx)) - first[sx]  # detection index within its state
        sr, sb, log_pd, log_miss, log_clutter = params
        gate2 = association_gate(params)
        thr = log_clutter + log_miss
        n_entries = 0
        if gate2 > 0 and len(sx):
            # cells at least the gate wide (a hair more: the kernel decides exactly)
            half_r = sr * math.sqrt(gate2) * (1 + 1e-9) + 1e-12
            half_b = sb * math.sqrt(gate2) * (1 + 1e-9) + 1e-12
            nb = max(1, int(math.floor(2.0 * math.pi / half_b)))
            if nb < 3:
                nb = 1
            kb = np.minimum(np.floor((pb + math.pi) / (2.0 * math.pi / nb)).astype(np.int64),
                            nb - 1)
            kr = np.floor(pr / half_r).astype(np.int64)
            key = kr * nb + kb
            order = np.argsort(key, kind="stable").astype(np.int64)
            ukeys, ustart, ucount = np.unique(key[order], return_index=True,
                                              return_counts=True)
            br = np.ascontiguousarray(np.column_stack([sx, si, sj]).astype(np.int64))
            from_row = np.zeros(m, bool)
            from_row[rows] = True
            from_row = from_row[sx]
            args = (pr, pb, key, order, ukeys.astype(np.int64), ustart.astype(np.int64),
                    ucount.astype(np.int64), nb, br, from_row, sr, sb, log_pd, thr)
            z_i, z_f = np.zeros(0, np.int64), np.zeros(0)
            n_entries = _join(*args, False, z_i, z_i, z_i, z_i, z_f)
            check_memory(n_entries * _ENTRY_BYTES, self.problem.memory_limit_bytes,
                         f"the landmark-fast engine ({n_entries:,} associable entries)")
            e_x, e_i, e_y, e_j = (np.empty(n_entries, np.int64) for _ in range(4))
            e_g = np.empty(n_entries)
            _join(*args, True, e_x, e_i, e_y, e_j, e_g)
            srt = np.lexsort((e_j, e_i, -e_g, e_y, e_x))
            e_x, e_i, e_y, e_j, e_g = e_x[srt], e_i[srt], e_y[srt], e_j[srt], e_g[srt]
        else:
            e_x = e_i = e_y = e_j = np.zeros(0, np.int64)
            e_g = np.zeros(0)
        px, py, pll = _pair_logliks(e_x, e_i, e_y, e_j, e_g, n_vis, vis.shape[1],
                                    int(n_vis.max()) if m else 0, log_miss, log_clutter)
        pair_ptr = np.searchsorted(px, np.arange(m + 1)).astype(np.int64)
        hist = np.bincount(n_vis, minlength=1).astype(np.int64)
        log_u, log_un = _rows_lse(rows, pair_ptr, py, pll, n_vis, hist, log_miss, log_clutter)
        self.last_stats = {"pairs_compared": int(len(px)), "pairs_all": int(len(rows)) * m,
                           "entries": int(n_entries), "points": int(len(sx)),
                           "cpu_seconds": time.process_time() - start}
        return log_u, log_un

    def evaluate(self, landmark_ids: Iterable[int] = ()) -> UniquenessResult:
        """Uniqueness of every state with landmarks at ``landmark_ids``."""
        start = time.perf_counter()
        landmarks = self.problem.check_landmarks(landmark_ids)
        log_u, log_un = self.evaluate_rows(landmarks, range(len(self.problem.states)))
        return UniquenessResult(log_u, log_un, landmarks, self.name,
                                time.perf_counter() - start, self.problem.normalization,
                                {"pairs": self.last_stats["pairs_compared"],
                                 "pairs_all": self.last_stats["pairs_all"]})
