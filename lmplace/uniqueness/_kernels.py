"""Numba kernels of the fast uniqueness engine (docs/design.md, section 4).

Notation: state ``x`` (row) with ideal scan ``ranges[x, k]``; a *pair* ``p`` is a surviving
``(x, x~)`` with ``x~ = tilde[p]``, stored row by row (CSR ``row_ptr``, ``x~`` ascending).

Cells are indexed in a *padded* raster: the working raster with a border of ``B`` cells on every
side (``B`` beyond the longest beam), so that every endpoint of every pair falls inside it and
off-raster endpoints need no bounds check: border cells score the off-raster penalty and never
hold landmarks (``real[c]`` is False there). The endpoint of beam ``k`` of ``x`` seen from ``x~``
is the cell ``base[x~] + delta[x, heading[x~], k]``: states sit on cell centres, so the endpoint
``pos(x~) + r[x,k] u(θ~ + φ_k)`` is a fixed cell offset per ``(x, heading of x~, k)``. Offsets
whose endpoint lies within ``1e-9`` cells of a cell boundary are marked :data:`AMBIGUOUS` and
evaluated with the floating-point formula of the reference engine instead
(``xy[x~] + r * (ucos, usin)[heading, k]``, then :func:`endpoint_cell`), so both engines pick the
same cell for every beam.

Per pair the engine keeps the *relative* log-likelihood
``rel[p] = log p(z^x | x~, m) - C[x] = -sum_k min(d_k, d_max)^2 / (2 sigma_k^2) <= 0`` where
``C[x] = sum_k log N(0; 0, sigma_k)`` over x's beams with a return, and per row
``S[x] = sum_p exp(rel[p])``: a log-sum-exp shifted by the row maximum 0, which the self pair
``x~ = x`` reaches (its endpoints lie in their own hit cells). Then
``log U(x) = -C[x] - log S[x]`` and ``log U_n(x) = rel[self] - log S[x]`` (``"self"``) or
``B - C[x] - log S[x]`` (``"bound"``).

Penalties ``pen = min(d, d_max)^2 / (2 sigma^2)`` are tabulated per padded cell: ``pen_r`` from the
obstacle distance, ``pen_l`` from the current landmark distance.

Kernel arguments are named records (``NamedTuple`` s of arrays and numbers, which numba
passes like plain tuples), built by :class:`lmplace.uniqueness.fast.FastEngine`:
:class:`PaddedGrid` (``geo``), :class:`PairArrays` (``st``, static), :class:`ModelParams`
(``par``), :class:`LandmarkState` (``dyn``, changes with landmarks), :class:`LivePairs`
(``live``), :class:`RowRecords` (``store``), :class:`KeptBounds` (``cache``) and
:class:`Scratch`.

The *endpoint index* of :class:`LandmarkState` holds pair entries by padded cell, one per
landmark-beam endpoint of a pair in that cell, to find the pairs whose landmark beams score
better when a landmark appears nearby. ``ent_ptr``/``ent_pair`` is the main CSR; ``rec_ptr``
``(L, n_cells + 1)`` holds the CSR pointers of the ``L`` most recent commits' entries into
``rec_pair`` (merged into the main CSR every few commits, so a commit does not rewrite the
whole index). Entries on landmark cells are never read (``dlm = 0``). ``imp_*``/``irec_*`` are
the same layout for the *important* subset of the entries (:data:`B_IMPORTANT`): only entries
whose pair could reach a non-negligible value through all its beams of that landmark when the
landmark was placed (``FastEngine._important`` in :mod:`lmplace.uniqueness.fast`). Any subset
of the entries gives an upper bound, so how it is chosen only affects how tight the bound is.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from lmplace.sensing._kernels import endpoint_cell

#: Marks a cell offset whose endpoint is too close to a cell boundary for integer arithmetic.
AMBIGUOUS = np.int32(-(2**31))
_AMB = -(2**31)
#: Margin (cells) below which an endpoint counts as on a boundary.
BOUNDARY_EPS = 1e-9
#: Effect (b) modes of :func:`_gather` (``bmode``): left out (upper bound ``ub1``), every
#: entry of the endpoint index (exact), only the important entries (upper bound ``ub2``),
#: only the important entries of the pairs of rows not hitting the site and no effect (a)
#: (the outside part of ``ub2``, added to a bound of the rows hitting the site).
B_NONE, B_FULL, B_IMPORTANT, B_OUTSIDE = 0, 1, 2, 3


class PaddedGrid(NamedTuple):
    """``geo``: the working raster in the map frame and its padded layout (cells)."""

    origin_x_m: float
    origin_y_m: float
    cos_yaw: float
    sin_yaw: float
    yaw_is_zero: bool
    resolution_m: float
    rows: int
    cols: int
    #: Border cells on every side of the padded raster.
    border: int
    #: Columns of the padded raster.
    cols_padded: int


class PairArrays(NamedTuple):
    """``st``: what does not change with landmarks (``M`` states, ``K`` beams, ``P`` pairs)."""

    #: ``(M,)`` heading index of each state.
    heading: np.ndarray
    #: ``(M,)`` padded cell of each state.
    base: np.ndarray
    #: ``(M, n_theta, K)`` cell offsets of the endpoints (:func:`cell_offsets`).
    delta: np.ndarray
    #: ``(M, 2)`` state positions, metres.
    xy: np.ndarray
    #: ``(M, K)`` ideal ranges (``inf``: no return).
    ranges: np.ndarray
    #: ``(n_theta, K)`` map-frame beam directions per heading.
    ucos: np.ndarray
    usin: np.ndarray
    #: ``(M, K)`` the beams with a return, first ``nvalid[x]`` of each row.
    validk: np.ndarray
    nvalid: np.ndarray
    #: ``(M, K)`` padded cell each ideal beam hits.
    hit: np.ndarray
    #: ``(M + 1,)`` CSR of the pairs by row; ``tilde`` ``(P,)`` their ``x~`` (ascending per
    #: row), ``pair_row`` ``(P,)`` their row, ``selfp`` ``(M,)`` the self pair of each row.
    row_ptr: np.ndarray
    tilde: np.ndarray
    pair_row: np.ndarray
    selfp: np.ndarray
    #: Inverted index: padded cell -> (row, beam) of the ideal beams hitting it (CSR).
    inv_ptr: np.ndarray
    inv_row: np.ndarray
    inv_beam: np.ndarray
    #: The disc of radius ``d_max``: cell offsets and centre distances (metres).
    disc_dr: np.ndarray
    disc_dc: np.ndarray
    disc_dist: np.ndarray
    #: ``(n_cells,)`` plain-beam penalty per padded cell.
    pen_r: np.ndarray
    #: ``(n_cells,)`` True on the real raster (False on the border).
    real: np.ndarray


class ModelParams(NamedTuple):
    """``par``: the observation model's numbers (:func:`lmplace.sensing._kernels.
    penalty_scale`, :func:`~lmplace.sensing._kernels.beam_constant`) and the normalization."""

    #: Penalties of an endpoint off the raster (``d = d_max``): plain and landmark beam.
    pen_r_off: float
    pen_l_off: float
    #: ``log N(0; 0, sigma)`` of a plain and a landmark beam.
    c_r: float
    c_l: float
    #: ``1 / (2 sigma_l^2)``.
    inv_2sl2: float
    max_dist: float
    #: Normalization ``"self"`` (else ``"bound"``).
    norm_self: bool
    #: ``B = min_x log p(z^{x*} | x, ∅)`` (``"bound"``).
    bound_const: float


class LandmarkState(NamedTuple):
    """``dyn``: what changes with the landmarks (see the module docstring on the endpoint
    index)."""

    #: ``(n_cells,)`` landmark cells, distance to the nearest landmark, its penalty.
    is_lm: np.ndarray
    dlm: np.ndarray
    pen_l: np.ndarray
    #: ``(P,)`` relative log-likelihood per pair; ``(M,)`` row sums and constants; ``log U_n``.
    rel: np.ndarray
    S: np.ndarray
    C: np.ndarray
    log_un: np.ndarray
    ent_ptr: np.ndarray
    ent_pair: np.ndarray
    rec_ptr: np.ndarray
    rec_pair: np.ndarray
    #: ``(P,)`` ``exp(rel)``.
    erel: np.ndarray
    imp_ptr: np.ndarray
    imp_pair: np.ndarray
    irec_ptr: np.ndarray
    irec_pair: np.ndarray


class LivePairs(NamedTuple):
    """``live``: per row ``x`` its live pairs ``live_pair[row_ptr[x]:row_ptr[x] +
    n_live[x]]`` and the sum of the others' ``exp(rel)``, ``dead[x]`` (:func:`live_rows`;
    empty arrays: every pair)."""

    live_pair: np.ndarray
    n_live: np.ndarray
    dead: np.ndarray


class RowRecords(NamedTuple):
    """``store`` of :func:`candidate_values`: per-row values to keep (:func:`_candidate_one`).

    ``row_ub`` per inverted-index entry; the rows each candidate changes with their values,
    those of slot ``s`` one after another in ``rec_rows[s]``/``rec_vals[s]`` (``(slots,
    capacity)``; one row and no capacity: none), candidate ``i``'s at ``rec_pos[i] = (start,
    count)`` (count -1: the slot had no room)."""

    row_ub: np.ndarray
    rec_rows: np.ndarray
    rec_vals: np.ndarray
    rec_pos: np.ndarray
    #: ``(slots, capacity)`` like ``rec_vals``: the row sum ``S`` when a row outside the
    #: site's hit rows was recorded (:func:`candidate_bounds` reads ``S + D`` then)
    rec_base: np.ndarray


class KeptBounds(NamedTuple):
    """``cache`` of :func:`candidate_bounds`: the kept per-row values of earlier steps, per
    candidate of the call (:mod:`lmplace.uniqueness._bound_store`)."""

    row_ub: np.ndarray
    ub_step: np.ndarray
    near: np.ndarray
    row_hit_step: np.ndarray
    rec_rows: np.ndarray
    rec_vals: np.ndarray
    rec_start: np.ndarray
    rec_len: np.ndarray
    rec_step: np.ndarray
    #: per recorded row: its row sum ``S`` when recorded (rows outside the hit rows)
    rec_base: np.ndarray
    #: per row: the last commit that changed any of its pairs (hit it, or raised its pairs)
    row_changed_step: np.ndarray


class Scratch(NamedTuple):
    """Scratch arrays of the candidate kernels, one row per slot (parallel worker): per pair
    two floats and a flag, per row a float and two flags; all zero/False between calls."""

    acc: np.ndarray
    mark: np.ndarray
    fac: np.ndarray
    rds: np.ndarray
    rmark: np.ndarray
    #: per row: it hits the site of the candidate being evaluated (:func:`_candidate_one`)
    hit: np.ndarray


#: The ``live`` argument of :func:`candidate_values` that visits every pair (inside kernels:
#: :func:`_no_live`).
NO_LIVE = LivePairs(np.zeros(0, np.int32), np.zeros(0, np.int64), np.zeros(0))
#: The ``store`` argument of :func:`candidate_values` that keeps no per-row values.
NO_STORE = RowRecords(np.zeros(0), np.zeros((1, 0), np.int32), np.zeros((1, 0)),
                      np.zeros((0, 2), np.int64), np.zeros((1, 0)))
#: The ``cache`` argument of :func:`candidate_bounds` without kept per-row values (``ub0``).
NO_CACHE = KeptBounds(np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64),
                      np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0),
                      np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64),
                      np.zeros(0), np.zeros(0, np.int64))

@numba.njit(cache=True, parallel=True)
def cell_offsets(ranges, ucos, usin, cos_yaw, sin_yaw, resolution, cols_p):
    """``delta`` ``(M, n_theta, K)`` int32: padded-cell offset of each beam endpoint.

    For a state at a cell centre, the endpoint of beam ``k`` of ``x`` from a state with heading
    ``j`` lies ``o = R(-yaw) r[x,k] u_jk / resolution`` cells from the centre, i.e. in the cell
    ``floor(0.5 + o)`` relative to the state's cell. :data:`AMBIGUOUS` where ``0.5 + o`` is within
    :data:`BOUNDARY_EPS` of an integer, or the beam has no return.
    """
    m, k_beams = ranges.shape
    n_theta = ucos.shape[0]
    out = np.empty((m, n_theta, k_beams), np.int32)
    for x in numba.prange(m):
        for j in range(n_theta):
            for k in range(k_beams):
                r = ranges[x, k]
                if not math.isfinite(r):
                    out[x, j, k] = _AMB
                    continue
                ox = r * ucos[j, k]
                oy = r * usin[j, k]
                lx = (cos_yaw * ox + sin_yaw * oy) / resolution + 0.5
                ly = (-sin_yaw * ox + cos_yaw * oy) / resolution + 0.5
                fx = math.floor(lx)
                fy = math.floor(ly)
                if (lx - fx < BOUNDARY_EPS or fx + 1.0 - lx < BOUNDARY_EPS
                        or ly - fy < BOUNDARY_EPS or fy + 1.0 - ly < BOUNDARY_EPS):
                    out[x, j, k] = _AMB
                else:
                    out[x, j, k] = np.int32(int(fy) * cols_p + int(fx))
    return out


@numba.njit(cache=True, inline="always")
def _pc(x, t, k, heading, base, delta, xy, ranges, ucos, usin, geo):
    """Padded cell of the endpoint of beam ``k`` of ``x`` seen from ``t`` (0: off the raster)."""
    j = heading[t]
    d = delta[x, j, k]
    if d != _AMB:
        return base[t] + d
    r = ranges[x, k]
    c = endpoint_cell(xy[t, 0] + r * ucos[j, k], xy[t, 1] + r * usin[j, k], geo.origin_x_m,
                      geo.origin_y_m, geo.cos_yaw, geo.sin_yaw, geo.yaw_is_zero,
                      geo.resolution_m, geo.rows, geo.cols)
    if c < 0:
        return 0
    rr = c // geo.cols
    cc = c - rr * geo.cols
    return (rr + geo.border) * geo.cols_padded + cc + geo.border


@numba.njit(cache=True)
def distinct_offsets(delta):
    """The sorted distinct non-ambiguous cell offsets of ``delta`` and a lookup table from an
    offset ``d`` to its index, ``lut[d - lo]`` (offsets span a few beam lengths of cells, so
    the table is small)."""
    lo, hi = np.int64(2**62), np.int64(-(2**62))
    flat = delta.ravel()
    for d in flat:
        if d != _AMB:
            lo = min(lo, np.int64(d))
            hi = max(hi, np.int64(d))
    if hi < lo:
        return np.zeros(1, np.int64), np.zeros(1, np.int32), np.int64(0)
    lut = np.full(hi - lo + 1, -1, np.int32)
    for d in flat:
        if d != _AMB:
            lut[d - lo] = 0
    n = 0
    for i in range(lut.shape[0]):
        if lut[i] == 0:
            lut[i] = n
            n += 1
    offsets = np.empty(n, np.int64)
    for i in range(lut.shape[0]):
        if lut[i] >= 0:
            offsets[lut[i]] = lo + i
    return offsets, lut, lo


@numba.njit(cache=True, parallel=True)
def beam_order(heading, base, delta, validk, nvalid, pen_s, n_sample, offsets, lut, lo):
    """Screening order ``(M, n_theta, K)`` int16: per row and heading of ``x~``, beams by
    decreasing mean screening penalty over ``n_sample`` evenly spread states of that heading
    (a beam that lands far from walls for most poses prunes most pairs), ties in beam order.
    Ambiguous offsets go last (screening skips them).

    The mean depends only on the heading and the cell offset, so it is computed once per
    heading and distinct offset (``offsets``, ``lut``, ``lo``: :func:`distinct_offsets`), and
    each row sorts the ranks of its beams' means (equal means, equal ranks; beam position as
    the tie-break, as a stable sort of the means)."""
    m = heading.shape[0]
    n_theta, k_beams = delta.shape[1], delta.shape[2]
    n_off = offsets.shape[0]
    n_cells = m // n_theta
    step = max(1, n_cells // max(1, n_sample))
    score = np.empty((n_theta, n_off))
    for jo in numba.prange(n_theta * n_off):
        j, o = jo // n_off, jo % n_off
        d = offsets[o]
        s = 0.0
        cnt = 0
        for c in range(0, n_cells, step):
            t = c * n_theta + j
            if t >= m or heading[t] != j:
                continue
            s += pen_s[base[t] + d]
            cnt += 1
        score[j, o] = -s / max(cnt, 1)
    rank = np.empty((n_theta, n_off), np.int64)
    for j in numba.prange(n_theta):
        srt = np.argsort(score[j])
        r = 0
        for i in range(n_off):
            if i > 0 and score[j, srt[i]] != score[j, srt[i - 1]]:
                r += 1
            rank[j, srt[i]] = r
    order = np.zeros((m, n_theta, k_beams), np.int16)
    for x in numba.prange(m):
        nv = nvalid[x]
        key = np.empty(nv, np.int64)
        for j in range(n_theta):
            for q in range(nv):
                d = delta[x, j, validk[x, q]]
                rk = n_off if d == _AMB else rank[j, lut[d - lo]]
                key[q] = rk * k_beams + q
            key.sort()
            for q in range(nv):
                order[x, j, q] = validk[x, key[q] % k_beams]
    return order


@numba.njit(cache=True)
def counting_sort(keys, n_keys):
    """``(ptr (n_keys + 1,), perm)``: the stable order of ``keys`` in ``0..n_keys-1`` (a
    counting sort), and where each key's run starts in it."""
    ptr = np.zeros(n_keys + 1, np.int64)
    for i in range(keys.shape[0]):
        ptr[keys[i] + 1] += 1
    for c in range(n_keys):
        ptr[c + 1] += ptr[c]
    fill = ptr[:-1].copy()
    perm = np.empty(keys.shape[0], np.int64)
    for i in range(keys.shape[0]):
        c = keys[i]
        perm[fill[c]] = i
        fill[c] += 1
    return ptr, perm


@numba.njit(cache=True, inline="always")
def _screen_offsets(x, delta, order, nvalid):
    """Per heading of ``x~``: the non-ambiguous cell offsets of row ``x`` in screening order."""
    n_theta = delta.shape[1]
    nv = nvalid[x]
    sd = np.empty((n_theta, nv), np.int64)
    ns = np.zeros(n_theta, np.int64)
    for j in range(n_theta):
        for q in range(nv):
            d = delta[x, j, order[x, j, q]]
            if d != _AMB:
                sd[j, ns[j]] = d
                ns[j] += 1
    return sd, ns


@numba.njit(cache=True, inline="always")
def _screen_sum(pen, b, row, n, log_tau):
    """``(q, acc)``: ``acc = -sum(pen[b + row[:q]])`` stopped once below ``log_tau``
    (``q == n``: the pair survives)."""
    acc = 0.0
    q = 0
    while q < n:
        acc -= pen[b + row[q]]
        if acc < log_tau:
            break
        q += 1
    return q, acc


@numba.njit(cache=True, parallel=True)
def screen_block(r0, r1, heading, base, delta, order, nvalid, pen_s, log_tau, buf, buf_val):
    """Pair screening of rows ``r0..r1-1`` against every state (parallel over rows).

    For each ``x~`` the landmark-free relative log-likelihood with the screening sigma is
    accumulated beam by beam in ``order`` and the pair is dropped as soon as it falls below
    ``log_tau`` (ambiguous offsets are left out, which only keeps more pairs). Survivors' ``x~``
    go to ``buf[x - r0, :count]`` (``buf`` ``(r1 - r0, M)`` int32) and their accumulated value
    to ``buf_val`` (the exact landmark-free ``rel`` when the screening sigma is ``sigma_r`` and
    the row has no ambiguous offset); the self pair is always kept. Returns the counts.
    """
    m = heading.shape[0]
    counts = np.zeros(r1 - r0, np.int64)
    for i in numba.prange(r1 - r0):
        x = r0 + i
        sd, ns = _screen_offsets(x, delta, order, nvalid)
        cnt = 0
        for t in range(m):
            j = heading[t]
            n = ns[j]
            q, acc = _screen_sum(pen_s, base[t], sd[j], n, log_tau)
            if q == n or t == x:
                buf[i, cnt] = t
                buf_val[i, cnt] = acc
                cnt += 1
        counts[i] = cnt
    return counts


@numba.njit(cache=True, parallel=True)
def row_values(rows, st, par, geo, is_lm, pen_l, rel, S, C):
    """Recompute ``rel`` of every pair of ``rows``, and ``S``, ``C`` of those rows, in place."""
    heading, base, delta, xy = st.heading, st.base, st.delta, st.xy
    ranges, ucos, usin = st.ranges, st.ucos, st.usin
    validk, nvalid, hit, row_ptr, tilde = st.validk, st.nvalid, st.hit, st.row_ptr, st.tilde
    pen_r = st.pen_r
    c_r, c_l = par.c_r, par.c_l
    for i in numba.prange(rows.shape[0]):
        x = rows[i]
        nv = nvalid[x]
        lm = np.empty(nv, np.bool_)
        cx = 0.0
        for q in range(nv):
            lm[q] = is_lm[hit[x, validk[x, q]]]
            cx += c_l if lm[q] else c_r
        C[x] = cx
        s = 0.0
        for p in range(row_ptr[x], row_ptr[x + 1]):
            t = tilde[p]
            acc = 0.0
            for q in range(nv):
                c = _pc(x, t, validk[x, q], heading, base, delta, xy, ranges, ucos, usin, geo)
                acc -= pen_l[c] if lm[q] else pen_r[c]
            rel[p] = acc
            s += math.exp(acc)
        S[x] = s


@numba.njit(cache=True)
def _count_in(sorted_rows, lo, hi, x):
    """Occurrences of ``x`` in ``sorted_rows[lo:hi]`` (sorted ascending)."""
    a = np.searchsorted(sorted_rows[lo:hi], x, side="left")
    b = np.searchsorted(sorted_rows[lo:hi], x, side="right")
    return b - a


@numba.njit(cache=True)
def landmark_entries(site, st, geo, dlm):
    """``(pairs, cells)`` of the new landmark beams' endpoints after adding padded cell ``site``.

    One entry per surviving pair of every row hitting ``site`` and per beam hitting it, where
    the endpoint is on the raster and not on a landmark cell (``dlm > 0``: such entries can
    never change again).
    """
    heading, base, delta, xy = st.heading, st.base, st.delta, st.xy
    ranges, ucos, usin = st.ranges, st.ucos, st.usin
    row_ptr, tilde, real = st.row_ptr, st.tilde, st.real
    inv_ptr, inv_row, inv_beam = st.inv_ptr, st.inv_row, st.inv_beam
    a0 = inv_ptr[site]
    a1 = inv_ptr[site + 1]
    n = 0
    for q in range(a0, a1):
        x = inv_row[q]
        n += row_ptr[x + 1] - row_ptr[x]
    pairs = np.empty(n, np.int32)
    cells = np.empty(n, np.int64)
    n = 0
    for q in range(a0, a1):
        x = inv_row[q]
        k = inv_beam[q]
        for p in range(row_ptr[x], row_ptr[x + 1]):
            c = _pc(x, tilde[p], k, heading, base, delta, xy, ranges, ucos, usin, geo)
            if real[c] and dlm[c] > 0.0:
                pairs[n] = p
                cells[n] = c
                n += 1
    return pairs[:n], cells[:n]


# -- greedy steps: candidate evaluation with scratch arrays, bounds, commits, endpoint index --


@numba.njit(cache=True, inline="always")
def _qualifies(c, nd, real, dlm):
    """Effect (b) reads cell ``c`` at distance ``nd`` from the site: nearer than the nearest
    landmark."""
    return real[c] and nd < dlm[c]


@numba.njit(cache=True)
def _push(p, dl, f, acc, mark, fac, plist, npair):
    """Add the effect-(b) delta ``dl`` (``f = expm1(dl)``) to pair ``p``."""
    if mark[p]:
        acc[p] += dl
        mark[p] = 1
        return npair
    mark[p] = 2  # one effect-(b) delta only: exp(acc) - 1 is f
    acc[p] = dl
    fac[p] = f
    plist[npair] = p
    return npair + 1


@numba.njit(cache=True, inline="always")
def _no_live():
    """:data:`NO_LIVE` inside a kernel: every pair."""
    return LivePairs(np.zeros(0, np.int32), np.zeros(0, np.int64), np.zeros(0))


@numba.njit(cache=True, inline="always")
def _reads(p, outside, use_live, mark, hit, pair_row):
    """Effect (b) of :func:`_gather` reads pair ``p``: for ``outside``, only when its row does
    not hit the site; with live pairs, when its row does not hit the site or ``p`` is live
    (marked by effect (a)); else always. ``hit``: per row, it hits the site (one read, not a
    search of the site's inverted-index rows per entry)."""
    if outside:
        return not hit[pair_row[p]]
    return not use_live or mark[p] or not hit[pair_row[p]]


@numba.njit(cache=True)
def _gather(site, st, par, geo, dyn, bmode, acc, mark, fac, live, hit):
    """Per-pair change of ``rel`` if a landmark is added at padded cell ``site``.

    Two effects: (a) beams of rows hitting ``site`` turn into landmark beams, scored against
    the landmark field including ``site`` (every pair of those rows); (b) unless
    ``bmode == B_NONE``, existing landmark beams ending in cells within ``d_max`` of ``site``
    where it is nearer than the current nearest landmark score better (the pairs of the
    endpoint index there: every entry for ``B_FULL``, only the important ones for
    ``B_IMPORTANT``; for ``B_OUTSIDE`` only the important entries of the pairs of rows not
    hitting ``site``, and no effect (a)).
    Writes ``acc[p]`` (the sum of the pair's deltas) and sets ``mark[p]`` for every touched
    pair ``p`` (scratch: all zero on entry): 2 if the pair got a single effect-(b) delta, whose
    ``expm1`` is then in ``fac[p]``, else 1. Returns ``(plist, npair, na)``, the touched pairs
    in first-touch order: (a) row by row (the first ``na``), then (b) cell by cell.

    ``live = (live_pair, n_live, dead)`` (:func:`live_rows`; empty arrays: not used) restricts
    an upper bound (``bmode != B_FULL``) to the *live* pairs of the rows hitting ``site``:
    effect (a) visits only those, and effect (b) leaves out the other pairs of those rows
    (:func:`_touched_rows` then drops their current terms, ``dead``, from the row sums: a
    lower bound of the new sum, whatever their deltas). ``hit``: per row, True for the rows
    hitting ``site`` (read only by the bound modes; :func:`_candidate_one` sets it).
    """
    heading, base, delta, xy = st.heading, st.base, st.delta, st.xy
    ranges, ucos, usin = st.ranges, st.ucos, st.usin
    row_ptr, tilde, pair_row, real, pen_r = st.row_ptr, st.tilde, st.pair_row, st.real, st.pen_r
    inv_ptr, inv_row, inv_beam = st.inv_ptr, st.inv_row, st.inv_beam
    disc_dr, disc_dc, disc_dist = st.disc_dr, st.disc_dc, st.disc_dist
    pen_r_off, pen_l_off, inv_l, dmax = par.pen_r_off, par.pen_l_off, par.inv_2sl2, par.max_dist
    dlm, pen_l = dyn.dlm, dyn.pen_l
    if bmode == B_IMPORTANT or bmode == B_OUTSIDE:
        ent_ptr, ent_pair = dyn.imp_ptr, dyn.imp_pair
        rec_ptr, rec_pair = dyn.irec_ptr, dyn.irec_pair
    else:
        ent_ptr, ent_pair = dyn.ent_ptr, dyn.ent_pair
        rec_ptr, rec_pair = dyn.rec_ptr, dyn.rec_pair
    res = geo.resolution_m
    cols_p = geo.cols_padded
    live_pair, n_live = live.live_pair, live.n_live
    use_live = bmode != B_FULL and n_live.shape[0] > 0
    outside = bmode == B_OUTSIDE
    lr = site // cols_p
    lc = site - lr * cols_p
    a0 = inv_ptr[site]
    a1 = inv_ptr[site + 1]
    a_end = a0 if outside else a1  # the rows of effect (a): inv_row[a0:a_end]
    n = 0
    i = a0
    while i < a_end:
        x = inv_row[i]
        n += n_live[x] if use_live else row_ptr[x + 1] - row_ptr[x]
        while i < a_end and inv_row[i] == x:
            i += 1
    n_disc = disc_dr.shape[0] if bmode != B_NONE else 0
    for d in range(n_disc):
        c = (lr + disc_dr[d]) * cols_p + lc + disc_dc[d]
        if _qualifies(c, disc_dist[d], real, dlm):
            n += ent_ptr[c + 1] - ent_ptr[c]
            for layer in range(rec_ptr.shape[0]):
                n += rec_ptr[layer, c + 1] - rec_ptr[layer, c]
    plist = np.empty(n, np.int64)
    npair = 0
    i = a0
    while i < a_end:
        x = inv_row[i]
        i0 = i
        while i < a_end and inv_row[i] == x:
            i += 1
        n_x = n_live[x] if use_live else row_ptr[x + 1] - row_ptr[x]
        for j in range(n_x):
            p = live_pair[row_ptr[x] + j] if use_live else row_ptr[x] + j
            t = tilde[p]
            dl = 0.0
            for q in range(i0, i):
                c = _pc(x, t, inv_beam[q], heading, base, delta, xy, ranges, ucos, usin, geo)
                if not real[c]:
                    dl += pen_r_off - pen_l_off
                else:
                    cr = c // cols_p
                    dr = (cr - lr) * res
                    dc = (c - cr * cols_p - lc) * res
                    dd = math.sqrt(dr * dr + dc * dc)
                    if dlm[c] < dd:
                        dd = dlm[c]
                    if dd > dmax:
                        dd = dmax
                    dl += pen_r[c] - dd * dd * inv_l
            acc[p] = dl
            mark[p] = 1
            plist[npair] = p
            npair += 1
    na = npair
    for d in range(n_disc):
        c = (lr + disc_dr[d]) * cols_p + lc + disc_dc[d]
        nd = disc_dist[d]
        if _qualifies(c, nd, real, dlm):
            dl = pen_l[c] - nd * nd * inv_l
            f = math.expm1(dl)
            for e in range(ent_ptr[c], ent_ptr[c + 1]):
                p = ent_pair[e]
                if _reads(p, outside, use_live, mark, hit, pair_row):
                    npair = _push(p, dl, f, acc, mark, fac, plist, npair)
            for layer in range(rec_ptr.shape[0]):
                for e in range(rec_ptr[layer, c], rec_ptr[layer, c + 1]):
                    p = rec_pair[e]
                    if _reads(p, outside, use_live, mark, hit, pair_row):
                        npair = _push(p, dl, f, acc, mark, fac, plist, npair)
    return plist, npair, na


@numba.njit(cache=True)
def _touched_rows(plist, npair, na, pair_row, rel, erel, acc, mark, fac, rds, rmark, dead):
    """Rows of the touched pairs (first-touch order; ``rmark`` set) and, in ``rds``, the
    change of their row sums ``sum_p exp(rel + acc) - exp(rel)``: ``erel * fac`` for a pair
    with a single effect-(b) delta (no ``exp`` per pair; ``fac <= expm1(d_max^2 / 2σ_l^2)``
    is finite), else ``exp(rel + acc) - erel`` (``rel + acc <= 0``: no overflow, where
    ``erel * expm1(acc)`` could meet ``0 * inf``). With ``dead`` (not empty: the live pairs
    of :func:`_gather`), a row first touched by effect (a) (``j < na``) also loses the terms
    of its other pairs, ``dead[x]``."""
    rlist = np.empty(npair, np.int64)
    nr = 0
    with_dead = dead.shape[0] > 0
    for j in range(npair):
        p = plist[j]
        x = pair_row[p]
        if not rmark[x]:
            rmark[x] = True
            rds[x] = -dead[x] if with_dead and j < na else 0.0
            rlist[nr] = x
            nr += 1
        if mark[p] == 2:
            rds[x] += erel[p] * fac[p]
        else:
            rds[x] += math.exp(rel[p] + acc[p]) - erel[p]
    return rlist, nr


@numba.njit(cache=True, inline="always")
def _new_log_un(x, site, st, par, dyn, acc, mark, rds):
    """``log U_n`` of row ``x`` after the landmark (``acc``/``rds`` from :func:`_gather`,
    :func:`_touched_rows`)."""
    selfp, inv_ptr, inv_row = st.selfp, st.inv_ptr, st.inv_row
    c_r, c_l, norm_self, bconst = par.c_r, par.c_l, par.norm_self, par.bound_const
    rel, S, C = dyn.rel, dyn.S, dyn.C
    if norm_self:
        sp = selfp[x]
        self_rel = rel[sp] + acc[sp] if mark[sp] else rel[sp]
        return self_rel - math.log(S[x] + rds[x])
    nb = _count_in(inv_row, inv_ptr[site], inv_ptr[site + 1], x)
    return bconst - (C[x] + nb * (c_l - c_r)) - math.log(S[x] + rds[x])


#: A record keeps the rows outside ``H`` whose change is at least this share of the record's
#: total change outside ``H`` (the rows left out change the bound by at most this share each).
NEGLIGIBLE_SHARE = 1e-6


@numba.njit(cache=True, inline="always")
def _outside_change(x, d, dyn):
    """How much a row outside ``H`` loses, ``U_n D / (S + D)``, when its row sum rises by
    ``d``."""
    S, log_un = dyn.S, dyn.log_un
    return math.exp(log_un[x]) * d / (S[x] + d)


@numba.njit(cache=True, inline="always")
def _outside_change_from(x, s_new, dyn):
    """How much a row outside ``H`` loses, ``U_n (1 - S / S')``, when its row sum with the
    candidate is at least ``s_new = S'`` (none when ``S' <= S``)."""
    S, log_un = dyn.S, dyn.log_un
    return math.exp(log_un[x]) * (s_new - S[x]) / s_new


@numba.njit(cache=True)
def _drop_negligible(dyn, rec_r, rec_v, rec_b, n, n_hit, total):
    """Compact a record of :func:`_candidate_one` in place: keep its first ``n_hit`` rows (the
    rows hitting the site), and of the others only those whose change
    (:func:`_outside_change`) is at least :data:`NEGLIGIBLE_SHARE` of their ``total`` (any
    subset of them gives a bound, and most of the total sits in few rows: on Intel after 60
    picks, 99.9 % in 90 of 940); returns the rows kept."""
    kept = n_hit
    for j in range(n_hit, n):
        if _outside_change(rec_r[j], rec_v[j], dyn) >= NEGLIGIBLE_SHARE * total:
            rec_r[kept] = rec_r[j]
            rec_v[kept] = rec_v[j]
            rec_b[kept] = rec_b[j]
            kept += 1
    return kept


@numba.njit(cache=True)
def _candidate_one(site, st, par, geo, dyn, weights, mode_min, order_rows, bmode, live, row_ub,
                   rec_r, rec_v, rec_b, acc, mark, fac, rds, rmark, hit, keys, i):
    """Objective change of a landmark at padded cell ``site``.

    ``mode_min = False``: ``sum_x w_x (U_n'(x) - U_n(x))`` over the rows it changes (add it to
    the weighted sum, divide by the weight total for the new mean). ``mode_min = True``: the
    new minimum of ``U_n`` over rows with ``w > 0`` (``order_rows``: those rows by current
    ``U_n`` ascending); then, if ``keys`` has rows, also the *min u* tie keys in ``keys[i]``:
    the number of rows with ``w > 0`` and ``U_n' <= min (1 + rtol)`` (``rtol = keys[i, 0]``
    on entry, :data:`~lmplace.uniqueness.result.MIN_COUNT_RTOL`) and the weighted sum change
    as for the mean. ``bmode = B_NONE`` leaves out effect (b) of :func:`_gather` and
    ``B_IMPORTANT`` keeps only part of it; effect (b) only raises non-self pairs, so it can
    only lower ``U_n`` (see :func:`candidate_bounds`), and both give upper bounds, cheaper to
    compute than the exact ``B_FULL``; with ``live`` (:func:`_gather`) they visit only the
    live pairs of the rows hitting the site, cheaper again and still upper bounds.
    ``acc``/``mark``/``fac`` (per pair) and ``rds``/``rmark`` (per row) are scratch arrays that
    enter and leave all-zero/False, so no sort is needed to gather the deltas of a pair or the
    pairs of a row (``hit``, per row, likewise: the rows hitting the site while the candidate
    is evaluated). ``bmode = B_OUTSIDE`` (mean only) returns the part of ``ub2`` of the rows
    not hitting the site (at most 0: add it to a bound of the rows hitting it).

    Per-row values for :func:`candidate_bounds` to reuse: with ``row_ub`` not empty (one float
    per entry of the inverted index) the new ``log U_n`` of every row hitting the site is
    written to the site's entries (rows untouched: ``inf``); with ``rec_r`` not shorter than
    the rows changed, those rows go to ``rec_r`` in first-touch order (the rows hitting the
    site first, ascending) and to ``rec_v`` the new ``log U_n`` of those hitting the site and
    the rise of the row sum ``S`` of the others, leaving out the others whose change is
    negligible (:func:`_drop_negligible`). Returns ``(value, rows recorded or -1)``.
    """
    log_un = dyn.log_un
    store = row_ub.shape[0] > 0
    inv_ptr, inv_row = st.inv_ptr, st.inv_row
    for q in range(inv_ptr[site], inv_ptr[site + 1]):
        hit[inv_row[q]] = True
    plist, npair, na = _gather(site, st, par, geo, dyn, bmode, acc, mark, fac, live, hit)
    dead = live.dead if bmode != B_FULL else live.dead[:0]
    rlist, nr = _touched_rows(plist, npair, na, st.pair_row, dyn.rel, dyn.erel, acc, mark, fac,
                              rds, rmark, dead)
    out = 0.0
    with_keys = mode_min and keys.shape[0] > 0
    if mode_min:
        out = np.inf
        for o in range(order_rows.shape[0]):  # the lowest U_n among the unchanged rows
            x = order_rows[o]
            if not rmark[x]:
                out = math.exp(log_un[x])
                break
    change = 0.0
    n_rec = nr if rec_r.shape[0] >= nr and rec_r.shape[0] > 0 else -1
    n_hit = 0  # recorded rows hitting the site (they come first)
    outside_total = 0.0
    for j in range(nr):
        x = rlist[j]
        v = _new_log_un(x, site, st, par, dyn, acc, mark, rds)
        if n_rec >= 0:
            rec_r[j] = x
            if hit[x]:
                rec_v[j] = v
                n_hit += 1
            else:
                rec_v[j] = rds[x]
                rec_b[j] = dyn.S[x]
                outside_total += _outside_change(x, rds[x], dyn)
        if mode_min:
            if weights[x] > 0:
                out = min(out, math.exp(v))
            if with_keys:
                change += weights[x] * (math.exp(v) - math.exp(log_un[x]))
        else:
            out += weights[x] * (math.exp(v) - math.exp(log_un[x]))
        if with_keys or store:
            rds[x] = v  # scratch: no longer needed for this row
    if n_rec > 0:
        n_rec = _drop_negligible(dyn, rec_r, rec_v, rec_b, n_rec, n_hit, outside_total)
    if store:
        for q in range(inv_ptr[site], inv_ptr[site + 1]):
            row_ub[q] = rds[inv_row[q]] if rmark[inv_row[q]] else np.inf
    if with_keys:
        thr = out * (1.0 + keys[i, 0])
        count = 0
        for o in range(order_rows.shape[0]):  # unchanged rows at the minimum
            x = order_rows[o]
            if math.exp(log_un[x]) > thr:
                break
            if not rmark[x]:
                count += 1
        for j in range(nr):
            x = rlist[j]
            if weights[x] > 0 and math.exp(rds[x]) <= thr:
                count += 1
        keys[i, 0] = count
        keys[i, 1] = change
    for j in range(nr):
        rmark[rlist[j]] = False
    for j in range(npair):
        mark[plist[j]] = 0
    for q in range(inv_ptr[site], inv_ptr[site + 1]):
        hit[inv_row[q]] = False
    return out, n_rec


@numba.njit(cache=True, parallel=True)
def candidate_values(sites, st, par, geo, dyn, weights, mode_min, order_rows, bmode, live,
                     store, acc, mark, fac, rds, rmark, hit):
    """:func:`_candidate_one` per candidate, parallel over the ``acc.shape[0]`` scratch slots
    (candidates ``i, i + slots, ...`` use slot ``i``). ``live``: see :func:`_gather`
    (:data:`NO_LIVE`: every pair). ``store = (row_ub, rec_rows, rec_vals, rec_pos)``
    (:data:`NO_STORE`: nothing kept) keeps per-row values (:func:`_candidate_one`): ``row_ub``
    per inverted-index entry, and the rows each candidate changes with their values, those of
    slot ``s`` one after another in ``rec_rows[s]``/``rec_vals[s]`` (``(slots, capacity)``;
    one row and no capacity: none), candidate ``i``'s at ``rec_pos[i] = (start, count)``
    (count -1: the slot had no room)."""
    row_ub, rec_pos = store.row_ub, store.rec_pos
    rec_rows, rec_vals, rec_base = store.rec_rows, store.rec_vals, store.rec_base
    n = sites.shape[0]
    slots = acc.shape[0]
    out = np.empty(n)
    keys = np.empty((0, 2))
    for s in numba.prange(slots):
        r = min(np.int64(s), np.int64(rec_rows.shape[0] - 1))
        off = 0
        for i in range(s, n, slots):
            out[i], n_rec = _candidate_one(
                sites[i], st, par, geo, dyn, weights, mode_min, order_rows, bmode, live, row_ub,
                rec_rows[r, off:], rec_vals[r, off:], rec_base[r, off:], acc[s], mark[s],
                fac[s], rds[s], rmark[s], hit[s], keys, i)
            if rec_pos.shape[0] > 0:
                rec_pos[i, 0] = off
                rec_pos[i, 1] = n_rec
            off += max(n_rec, 0)
    return out


@numba.njit(cache=True, parallel=True)
def candidate_min_keys(sites, st, par, geo, dyn, weights, order_rows, rtol, acc, mark, fac,
                       rds, rmark, hit):
    """The *min u* tie keys per candidate (:func:`_candidate_one`, exact): ``(n, 3)`` with the
    new minimum, the rows at it (within ``rtol``) and the weighted sum change of ``U_n``."""
    n = sites.shape[0]
    slots = acc.shape[0]
    out = np.empty((n, 3))
    keys = np.full((n, 2), rtol)
    live = _no_live()
    no_rec = np.zeros(0, np.int32)
    for s in numba.prange(slots):
        for i in range(s, n, slots):
            out[i, 0], _ = _candidate_one(sites[i], st, par, geo, dyn, weights, True,
                                          order_rows, B_FULL, live, live.dead, no_rec,
                                          live.dead, live.dead, acc[s], mark[s], fac[s],
                                          rds[s], rmark[s], hit[s], keys, i)
    out[:, 1] = keys[:, 0]
    out[:, 2] = keys[:, 1]
    return out


@numba.njit(cache=True)
def candidate_effect(site, st, par, geo, dyn):
    """Rows whose uniqueness changes if a landmark is added at padded cell ``site``, and their
    new ``log U_n``: ``(rows ascending, log_un_new)`` (for objectives without a reduction)."""
    n_pairs = st.tilde.shape[0]
    m = st.heading.shape[0]
    acc = np.zeros(n_pairs)
    mark = np.zeros(n_pairs, np.int8)
    fac = np.zeros(n_pairs)
    rds = np.zeros(m)
    rmark = np.zeros(m, np.bool_)
    live = _no_live()
    plist, npair, na = _gather(site, st, par, geo, dyn, B_FULL, acc, mark, fac, live,
                               np.zeros(0, np.bool_))  # B_FULL reads no row flags
    rlist, nr = _touched_rows(plist, npair, na, st.pair_row, dyn.rel, dyn.erel, acc, mark, fac,
                              rds, rmark, live.dead)
    rows = np.sort(rlist[:nr])
    vals = np.empty(nr)
    for j in range(nr):
        vals[j] = _new_log_un(rows[j], site, st, par, dyn, acc, mark, rds)
    return rows, vals


@numba.njit(cache=True, parallel=True)
def candidate_bounds(sites, st, par, geo, dyn, weights, mode_min, order_rows, exact_self, cache):
    """Exact upper bound per candidate of what :func:`candidate_values` returns.

    Only the rows hitting the site (set ``H``) can gain. A row that only has landmark-beam
    endpoints near the site (effect (b) of :func:`_gather`) keeps its self pair (its landmark
    beams end on their landmark cells, ``d = 0``, when ``exact_self``) while other pairs score
    better, so its ``S`` grows and ``U_n`` cannot rise (``C`` is unchanged too, for
    ``"bound"``). A row of ``H`` reaches at best ``U_n = 1`` (``"self"``) or ``exp(B - C'[x])``
    (``"bound"``: ``S >= 1`` because the self pair scores 0), its *cap*. Hence mean:
    ``sum_{x in H} w_x (b_x - U_n(x))``; min: the smaller of the lowest ``U_n`` outside
    ``H`` and the lowest ``b_x`` in ``H``. Without ``exact_self`` the bound is infinite. A pass
    over the inverted index only.

    ``b_x`` is the cap, or smaller where ``cache`` keeps per-row values of earlier steps that
    are still upper bounds (:data:`NO_CACHE`: none, the bound ``ub0``; docs/design.md,
    section 4). ``cache = (row_ub, ub_step, near, row_hit_step, rec_rows, rec_vals,
    rec_start, rec_len, rec_step)``: ``row_ub`` the new ``log U_n`` per inverted-index entry
    from the last ``ub1`` of the site (effect (a) only), computed after ``ub_step[i]``
    commits; ``rec_*`` a record of the rows a richer evaluation (the outside part of ``ub2``
    or the exact value) changed (:func:`_candidate_one`: the new ``log U_n`` of the rows of
    ``H``, the rise ``D`` of the row sum of the others and, in ``rec_base``, their row sum ``S``
    then), after ``rec_step[i]`` commits (``rec_len[i]`` -1: none); ``row_hit_step[x]`` the
    last commit whose landmark row ``x`` hits, ``row_changed_step[x]`` the last that changed
    its pairs and ``near[i]`` the last commit within ``2 d_max`` of the site.

    Why they stay bounds: every kept value of a row of ``H`` is ``K_x / S'_x``, the row's
    self term over a lower bound of its row sum with the candidate (``ub1`` drops terms, the
    exact value has them all). A commit whose landmark row ``x`` does not hit changes the row
    only through its effect (b): it raises some of the row's pairs and lowers none, and keeps
    ``K_x`` (the self pair; ``C[x]`` for ``"bound"``); it also lowers the landmark field, which
    can only raise the candidate's effect (a) on the row's pairs. Every term of ``S'_x`` is
    then at least as large as before, so ``K_x / S'_x`` stays an upper bound of the new
    ``U_n'(x)`` while ``row_hit_step[x] <= ub_step[i]``. The candidate's effect (b) also reads
    the field within ``d_max`` of the site and the row's entries there; a commit changes the
    field only within ``d_max`` of itself and adds entries only to the rows hitting it. A row
    outside ``H`` changes by ``U_n' - U_n = -U_n D / (S + D) <= 0``; under commits farther
    than ``2 d_max`` ``D`` can only grow (the same entries and deltas, larger ``exp(rel)``), so
    this change with the recorded ``D`` and the current ``S`` and ``U_n`` is at least the
    current one: the recorded rows outside ``H`` add it (for the mean; each is at most 0, so
    any subset of them gives a bound). A commit within ``2 d_max`` lowers the field where the
    site's effect (b) reads it and can shrink ``D``, but not the row sum with the candidate:
    per landmark beam the value with the candidate and the commit is at least the value with
    the candidate alone (the beam scores against the nearest landmark), so the recorded
    ``S_then + D`` stays below the new sum with the candidate, and the row's change is at most
    ``U_n (S / (S_then + D) - 1)`` (and 0), used for the rows such a commit may have changed
    (``near[i] > rec_step[i]`` and ``row_changed_step[x] > rec_step[i]``); the values of the
    rows of ``H`` are row sums already (the same argument) and need nothing more.

    Returns ``(bound, fresh, inside)``: ``inside`` is the mean bound's part of the rows of
    ``H`` (the min bound for the min); ``fresh[i, 0]``, every row of ``H`` has a valid kept
    value (so ``ub1`` computed again could not be lower); ``fresh[i, 1]`` (mean only), also the
    record is valid in every row and no commit within ``2 d_max`` came since (so the bound is
    as tight as the evaluation that made it, computed again, except through rows it did not
    change then; after a nearby commit it would also see that commit's landmark beams).
    """
    inv_ptr, inv_row = st.inv_ptr, st.inv_row
    c_r, c_l, norm_self, bconst = par.c_r, par.c_l, par.norm_self, par.bound_const
    C, log_un = dyn.C, dyn.log_un
    row_ub, ub_step, near = cache.row_ub, cache.ub_step, cache.near
    row_hit_step = cache.row_hit_step
    rec_rows, rec_vals, rec_start = cache.rec_rows, cache.rec_vals, cache.rec_start
    rec_len, rec_step = cache.rec_len, cache.rec_step
    rec_base, changed = cache.rec_base, cache.row_changed_step
    cached = row_ub.shape[0] > 0
    n = sites.shape[0]
    out = np.empty(n)
    fresh = np.zeros((n, 2), np.bool_)
    inside = np.empty(n)
    for i in numba.prange(n):
        if not exact_self:
            out[i] = inside[i] = np.inf
            continue
        site = sites[i]
        a0 = inv_ptr[site]
        a1 = inv_ptr[site + 1]
        mn = np.inf
        if mode_min:  # the lowest U_n outside H (inv_row[a0:a1] is sorted)
            for o in range(order_rows.shape[0]):
                x = order_rows[o]
                if _count_in(inv_row, a0, a1, x) == 0:
                    mn = math.exp(log_un[x])
                    break
        rec = cached and rec_len[i] >= 0
        near_since = rec and near[i] > rec_step[i]  # a commit within 2 d_max since
        k = rec_start[i] if rec else 0
        k_end = k + rec_len[i] if rec else 0
        every = cached
        stale = False  # a recorded row changed since the record
        s = 0.0
        q = a0
        while q < a1:
            x = inv_row[q]
            q0 = q
            nb = 0
            while q < a1 and inv_row[q] == x:
                nb += 1
                q += 1
            if norm_self:
                cap = 1.0
            else:
                cap = math.exp(bconst - (C[x] + nb * (c_l - c_r)))
            if cached:
                ok = row_hit_step[x] <= ub_step[i]
                if ok:
                    cap = min(cap, math.exp(row_ub[q0]))
                if k < k_end and rec_rows[k] == x:  # the record lists H first, ascending
                    if row_hit_step[x] <= rec_step[i]:
                        cap = min(cap, math.exp(rec_vals[k]))
                        ok = True
                    else:
                        stale = True
                    k += 1
                every = every and ok
            if mode_min:
                if weights[x] > 0:
                    mn = min(mn, cap)
            else:
                s += weights[x] * (cap - math.exp(log_un[x]))
        inside[i] = mn if mode_min else s
        if rec and not mode_min:
            for k2 in range(k, k_end):  # recorded rows outside H (still valid ones only)
                x = rec_rows[k2]
                if row_hit_step[x] > rec_step[i]:
                    stale = True
                elif near_since and changed[x] > rec_step[i]:
                    # the rise D may have shrunk, the row sum with the candidate not
                    s -= weights[x] * max(0.0, _outside_change_from(
                        x, rec_base[k2] + rec_vals[k2], dyn))
                else:
                    s -= weights[x] * max(0.0, _outside_change(x, rec_vals[k2], dyn))
        out[i] = mn if mode_min else s
        fresh[i, 0] = every
        # after a commit within 2 d_max the record still bounds, but the evaluation computed
        # again would also see that commit's landmark beams near the site: not as tight
        fresh[i, 1] = rec and every and not stale and not near_since and not mode_min
    return out, fresh, inside


@numba.njit(cache=True)
def commit_deltas(site, st, par, geo, dyn, acc, mark, fac, rmark):
    """Add the landmark's effects (a) and (b) (:func:`_gather`, with the landmark field
    *before* the commit) to ``rel`` (and ``erel = exp(rel)``) in place; returns the changed
    rows, ascending. The caller then lowers the field and calls :func:`row_sums`. Scratch as in
    :func:`_candidate_one`."""
    rel, erel = dyn.rel, dyn.erel
    pair_row = st.pair_row
    live = _no_live()
    plist, npair, _ = _gather(site, st, par, geo, dyn, B_FULL, acc, mark, fac, live,
                              np.zeros(0, np.bool_))  # B_FULL reads no row flags
    rows = np.empty(npair, np.int64)
    nr = 0
    for j in range(npair):
        p = plist[j]
        rel[p] += acc[p]
        erel[p] = math.exp(rel[p])
        acc[p] = 0.0
        mark[p] = 0
        x = pair_row[p]
        if not rmark[x]:
            rmark[x] = True
            rows[nr] = x
            nr += 1
    rows = np.sort(rows[:nr])
    for j in range(nr):
        rmark[rows[j]] = False
    return rows


# -- removing a landmark: undo only what it changed (FastEngine._uncommit) -------------------


@numba.njit(cache=True)
def removal_rows(site, rows, st, geo, is_lm, pen_l_old, pen_l, dlm, base_rel, base_erel, rel,
                 erel):
    """Take the landmark at padded cell ``site`` out of the pairs of ``rows`` (the rows
    hitting it), in place: their beams hitting ``site`` score against the obstacles again
    (``pen_l_old[c] - pen_r[c]`` per endpoint) and their other landmark beams against the
    raised field (``pen_l_old[c] - pen_l[c]``; ``is_lm``, ``pen_l`` and ``dlm`` are already
    without the landmark). A row left without landmark beams gets the landmark-free
    ``base_rel``/``base_erel`` back exactly.

    Returns ``(pairs, cells, free)``: the endpoint-index entries of the rows' remaining
    landmark beams (on the raster, off landmark cells, as :func:`landmark_entries`) and per
    row whether it is landmark-free now.
    """
    heading, base, delta, xy = st.heading, st.base, st.delta, st.xy
    ranges, ucos, usin = st.ranges, st.ucos, st.usin
    validk, nvalid, hit, row_ptr, tilde = st.validk, st.nvalid, st.hit, st.row_ptr, st.tilde
    pen_r, real = st.pen_r, st.real
    n = 0
    for i in range(rows.shape[0]):
        x = rows[i]
        nb = 0
        for q in range(nvalid[x]):
            if is_lm[hit[x, validk[x, q]]]:
                nb += 1
        n += nb * (row_ptr[x + 1] - row_ptr[x])
    pairs = np.empty(n, np.int32)
    cells = np.empty(n, np.int64)
    free = np.zeros(rows.shape[0], np.bool_)
    beams = np.empty(validk.shape[1], np.int64)
    gone = np.empty(validk.shape[1], np.bool_)
    n = 0
    for i in range(rows.shape[0]):
        x = rows[i]
        na = 0  # landmark beams before the removal
        nb = 0  # ... after it
        for q in range(nvalid[x]):
            k = validk[x, q]
            h = hit[x, k]
            if h == site or is_lm[h]:
                beams[na] = k
                gone[na] = h == site
                nb += 0 if h == site else 1
                na += 1
        lo, hi = row_ptr[x], row_ptr[x + 1]
        if nb == 0:
            free[i] = True
            for p in range(lo, hi):
                rel[p] = base_rel[p]
                erel[p] = base_erel[p]
            continue
        for p in range(lo, hi):
            t = tilde[p]
            dl = 0.0
            for a in range(na):
                c = _pc(x, t, beams[a], heading, base, delta, xy, ranges, ucos, usin, geo)
                if gone[a]:
                    dl += pen_l_old[c] - pen_r[c]
                else:
                    dl += pen_l_old[c] - pen_l[c]
                    if real[c] and dlm[c] > 0.0:
                        pairs[n] = p
                        cells[n] = c
                        n += 1
            rel[p] += dl
            erel[p] = math.exp(rel[p])
    return pairs[:n], cells[:n], free


@numba.njit(cache=True)
def _append(buf, n, value):
    """``buf[n] = value``, doubling ``buf`` when full; returns ``buf``."""
    if n == buf.shape[0]:
        bigger = np.empty(2 * n + 16, buf.dtype)
        bigger[:n] = buf
        buf = bigger
    buf[n] = value
    return buf


@numba.njit(cache=True)
def pairs_ending_at(cell, lm_cells, st, geo, state_keys, key_states, skip_row):
    """Pairs whose landmark beams (of the landmarks at padded cells ``lm_cells``) end in
    ``cell``, one per beam, for rows without ``skip_row``: the endpoint-index entries of a cell
    that held a landmark (the index leaves out entries on landmark cells).

    The endpoint of beam ``k`` of ``x`` from a state of heading ``j`` is ``base + delta[x,j,k]``,
    so the state it must be seen from sits at ``cell - delta[x,j,k]``: found by binary search
    in ``state_keys`` (``base * n_theta + heading``, sorted, unique; ``key_states`` the states)
    and then in row ``x``'s pairs. Ambiguous offsets scan the row's pairs of that heading with
    the floating-point endpoint of :func:`_pc`. An empty ``state_keys`` scans every pair.
    """
    heading, base, delta, xy = st.heading, st.base, st.delta, st.xy
    ranges, ucos, usin = st.ranges, st.ucos, st.usin
    row_ptr, tilde = st.row_ptr, st.tilde
    inv_ptr, inv_row, inv_beam = st.inv_ptr, st.inv_row, st.inv_beam
    n_theta = delta.shape[1]
    lookup = state_keys.shape[0] > 0
    out = np.empty(16, np.int64)
    n = 0
    for s in lm_cells:
        for q in range(inv_ptr[s], inv_ptr[s + 1]):
            x = inv_row[q]
            if skip_row[x]:
                continue
            k = inv_beam[q]
            lo, hi = row_ptr[x], row_ptr[x + 1]
            for j in range(n_theta):
                d = delta[x, j, k]
                if d == _AMB or not lookup:
                    for p in range(lo, hi):
                        t = tilde[p]
                        if heading[t] == j and _pc(x, t, k, heading, base, delta, xy, ranges,
                                                    ucos, usin, geo) == cell:
                            out = _append(out, n, p)
                            n += 1
                    continue
                key = (cell - d) * n_theta + j
                a = np.searchsorted(state_keys, key)
                if a == state_keys.shape[0] or state_keys[a] != key:
                    continue
                t = key_states[a]
                b = lo + np.searchsorted(tilde[lo:hi], t)
                if b < hi and tilde[b] == t:
                    out = _append(out, n, b)
                    n += 1
    return out[:n]


@numba.njit(cache=True)
def raise_field(cells, dls, ent_ptr, ent_pair, rec_ptr, rec_pair, pair_row, skip_pair,
                extra_pairs, extra_dl, rel, erel):
    """Add ``dls[i]`` (``pen_l`` before minus after the removal, <= 0) to ``rel`` of every
    endpoint-index entry in ``cells[i]`` (main CSR and recent layers) of a pair without
    ``skip_pair``, and ``extra_dl`` to ``extra_pairs`` (the entries of the removed landmark's
    cell, :func:`pairs_ending_at`); ``erel`` follows. Returns the changed rows, ascending."""
    out = np.empty(16, np.int64)
    n = 0
    for i in range(cells.shape[0]):
        c = cells[i]
        dl = dls[i]
        if dl == 0.0:
            continue
        for e in range(ent_ptr[c], ent_ptr[c + 1]):
            p = ent_pair[e]
            if not skip_pair[p]:
                rel[p] += dl
                out = _append(out, n, p)
                n += 1
        for layer in range(rec_ptr.shape[0]):
            for e in range(rec_ptr[layer, c], rec_ptr[layer, c + 1]):
                p = rec_pair[e]
                if not skip_pair[p]:
                    rel[p] += dl
                    out = _append(out, n, p)
                    n += 1
    if extra_dl != 0.0:
        for p in extra_pairs:
            rel[p] += extra_dl
            out = _append(out, n, p)
            n += 1
    rows = np.empty(n, np.int64)
    for j in range(n):
        p = out[j]
        erel[p] = math.exp(rel[p])
        rows[j] = pair_row[p]
    return np.unique(rows)


@numba.njit(cache=True)
def merge_removal(ent_ptr, ent_pair, rec_ptr, rec_pair, dlm, skip_pair, drop_cell, add_ptr,
                  add_pair):
    """One CSR by cell from the main index and the recent layers (main first, then layers in
    order, within a cell; no entries on landmark cells), dropping the entries of pairs with
    ``skip_pair`` (empty: none) and every entry in ``drop_cell``, and appending the entries
    ``add_ptr``/``add_pair`` (a CSR by cell) last within each cell. One pass. Returns
    ``(ptr, pairs)``."""
    n_cells = ent_ptr.shape[0] - 1
    skip = skip_pair.shape[0] > 0
    ptr = np.zeros(n_cells + 1, np.int64)
    out = np.empty(ent_pair.shape[0] + rec_pair.shape[0] + add_pair.shape[0], np.int32)
    k = 0
    for c in range(n_cells):
        if dlm[c] > 0.0:
            if c != drop_cell:
                for e in range(ent_ptr[c], ent_ptr[c + 1]):
                    p = ent_pair[e]
                    if not (skip and skip_pair[p]):
                        out[k] = p
                        k += 1
                for layer in range(rec_ptr.shape[0]):
                    for e in range(rec_ptr[layer, c], rec_ptr[layer, c + 1]):
                        p = rec_pair[e]
                        if not (skip and skip_pair[p]):
                            out[k] = p
                            k += 1
            for e in range(add_ptr[c], add_ptr[c + 1]):
                out[k] = add_pair[e]
                k += 1
        ptr[c + 1] = k
    return ptr, out[:k]


@numba.njit(cache=True, inline="always")
def _row_sum(x, st, par, is_lm, erel, S, C):
    """``S[x]`` (from ``erel``) and ``C[x]`` (from ``is_lm``), in place."""
    validk, nvalid, hit, row_ptr = st.validk, st.nvalid, st.hit, st.row_ptr
    c_r, c_l = par.c_r, par.c_l
    cx = 0.0
    for q in range(nvalid[x]):
        cx += c_l if is_lm[hit[x, validk[x, q]]] else c_r
    C[x] = cx
    s = 0.0
    for p in range(row_ptr[x], row_ptr[x + 1]):
        s += erel[p]
    S[x] = s


@numba.njit(cache=True)
def row_sums_serial(rows, st, par, is_lm, erel, S, C):
    """:func:`row_sums` in the calling thread: for the few rows of a removal, where waking
    the parallel workers costs more than the sums (milliseconds on a busy machine)."""
    for i in range(rows.shape[0]):
        _row_sum(rows[i], st, par, is_lm, erel, S, C)


@numba.njit(cache=True, parallel=True)
def row_sums(rows, st, par, is_lm, erel, S, C):
    """``S`` (from the current ``erel = exp(rel)``) and ``C`` (from ``is_lm``) of ``rows``, in
    place."""
    for i in numba.prange(rows.shape[0]):
        _row_sum(rows[i], st, par, is_lm, erel, S, C)


@numba.njit(cache=True, parallel=True)
def exp_of(rel):
    """``exp(rel)`` elementwise (the ``erel`` of ``dyn``, with the kernels' ``exp``)."""
    out = np.empty_like(rel)
    for i in numba.prange(rel.shape[0]):
        out[i] = math.exp(rel[i])
    return out


@numba.njit(cache=True, parallel=True)
def exp_rows(rows, row_ptr, rel, erel):
    """``erel = exp(rel)`` for the pairs of ``rows``, in place."""
    for i in numba.prange(rows.shape[0]):
        x = rows[i]
        for p in range(row_ptr[x], row_ptr[x + 1]):
            erel[p] = math.exp(rel[p])


@numba.njit(cache=True)
def _split_live(x, row_ptr, selfp, erel, threshold, live_pair, n_live, dead):
    """Row ``x``'s live pairs (ascending) and the sum of its other pairs' ``exp(rel)``: the
    body of :func:`live_rows` and :func:`row_sums_live`."""
    k = row_ptr[x]
    d = 0.0
    for p in range(row_ptr[x], row_ptr[x + 1]):
        if erel[p] >= threshold or p == selfp[x]:
            live_pair[k] = p
            k += 1
        else:
            d += erel[p]
    n_live[x] = k - row_ptr[x]
    dead[x] = d


@numba.njit(cache=True, parallel=True)
def live_rows(rows, row_ptr, selfp, erel, threshold, live_pair, n_live, dead):
    """Rebuild the *live* pairs of ``rows`` in place: per row ``x``, ``live_pair[row_ptr[x]:
    row_ptr[x] + n_live[x]]`` are its pairs with ``exp(rel) >= threshold`` and its self pair
    (ascending), and ``dead[x]`` is the sum of ``exp(rel)`` over its other pairs.

    Most pairs of a row end far below its maximum once landmarks are placed (on Intel at 0.5
    m, three quarters below ``1e-9`` after 75 picks), so a bound over the live pairs only
    (:func:`_gather`) costs a fraction of one over every pair.
    """
    for i in numba.prange(rows.shape[0]):
        x = rows[i]
        _split_live(x, row_ptr, selfp, erel, threshold, live_pair, n_live, dead)


@numba.njit(cache=True)
def merge_layers(ent_ptr, ent_pair, rec_ptr, rec_pair, dlm):
    """One CSR by cell from the main index and the recent layers (main first, then layers
    in order, within a cell), dropping entries on landmark cells (``dlm == 0``: no landmark
    can bring them nearer): :func:`merge_removal` with nothing removed or added. Returns
    ``(ptr, pairs)``."""
    return merge_removal(ent_ptr, ent_pair, rec_ptr, rec_pair, dlm, np.zeros(0, np.int8), -1,
                         np.zeros(ent_ptr.shape[0], np.int64), np.zeros(0, np.int32))


@numba.njit(cache=True)
def compact_rows(buf, buf_val, counts):
    """The first ``counts[i]`` entries of each row of ``buf``/``buf_val``, concatenated (the
    screening chunks' survivors, without an ``(rows, M)`` mask)."""
    total = 0
    for i in range(counts.shape[0]):
        total += counts[i]
    out_t = np.empty(total, np.int32)
    out_v = np.empty(total)
    k = 0
    for i in range(counts.shape[0]):
        for q in range(counts[i]):
            out_t[k] = buf[i, q]
            out_v[k] = buf_val[i, q]
            k += 1
    return out_t, out_v


@numba.njit(cache=True, parallel=True)
def self_pairs(row_ptr, tilde):
    """Position of the self pair ``x~ = x`` in each row (rows hold ``x~`` ascending)."""
    m = row_ptr.shape[0] - 1
    out = np.empty(m, np.int64)
    for x in numba.prange(m):
        lo, hi = row_ptr[x], row_ptr[x + 1]
        out[x] = lo + np.searchsorted(tilde[lo:hi], x)
    return out


@numba.njit(cache=True)
def important_entries(pairs, cells, rel, pen_l, log_threshold, reach):
    """Per endpoint-index entry ``(pairs[i], cells[i])`` of one landmark's beams: whether its
    pair could reach ``log_threshold`` if all its beams of the landmark scored ``d = 0``,
    ``rel[p] + sum pen_l[c] >= log_threshold`` (``FastEngine._important``). ``reach`` is a
    float per pair, zero on entry and on return: the sums are gathered there in entry order
    (as a ``bincount`` would) instead of sorting the entries by pair."""
    n = pairs.shape[0]
    for i in range(n):
        reach[pairs[i]] += pen_l[cells[i]]
    out = np.empty(n, np.bool_)
    for i in range(n):
        p = pairs[i]
        out[i] = rel[p] + reach[p] >= log_threshold
    for i in range(n):
        reach[pairs[i]] = 0.0
    return out


@numba.njit(cache=True, parallel=True)
def row_sums_live(rows, st, par, is_lm, erel, S, C, threshold, live_pair, n_live, dead):
    """:func:`row_sums` and :func:`live_rows` of ``rows`` in one pass over their pairs (a
    commit's changed rows: each pair's ``exp(rel)`` is read once), with the same sums in the
    same order as the two kernels."""
    row_ptr, selfp = st.row_ptr, st.selfp
    for i in numba.prange(rows.shape[0]):
        x = rows[i]
        _row_sum(x, st, par, is_lm, erel, S, C)
        _split_live(x, row_ptr, selfp, erel, threshold, live_pair, n_live, dead)
