"""Vectorized pair screening of the fast engine (docs/design.md, section 4, "Screening").

The pair-by-pair screening (:func:`~lmplace.uniqueness._kernels.screen_block`) adds a pair's
penalties ``pen[base[x~] + delta[x, heading(x~), k]]`` beam by beam and drops the pair once the
sum falls below ``log tau``. In buildings one beam adds little (most endpoints land within a
metre of some wall), so a pair needs about 30 beams to drop, and every step is a scalar random
read: the cost is ``M^2`` pairs times those steps. Bounding whole blocks of states by the block
minimum (``tiles``) saves little, since a block wider than a cell or two nearly always has a
wall nearby.

The *sweep* screening does the same sums as wide vector arithmetic instead:

1. States of one heading are cut into *tiles* of :data:`TILE` states near each other (Z-order
   of their cells). For a tile, the penalty of every distinct cell offset ``o`` at each member,
   ``tab[o, s] = pen[base[state s] + o]``, is gathered once into a table (``n_offsets x TILE``).
2. For every row ``x``, the tile's ``TILE`` partial sums are then one contiguous row of the
   table per beam: ``acc -= tab[offset id of beam k]``, which compiles to SIMD subtractions
   with no gather. Every :data:`BEAMS_PER_CHECK` beams the tile is abandoned for this row when
   no member is still above the threshold.
3. The filter runs in ``float32`` against ``log tau`` minus a margin that covers its rounding
   (:func:`filter_threshold`), so it keeps every pair the exact screening keeps, and a few more.
   The pairs it keeps are screened again exactly (``float64``, beam order, early stop: the very
   sum of the pair-by-pair screening), so the result is the same pairs with bit-identical
   values, sorted by ``x~``.

The work is ``M^2 K / (vector width)`` subtractions from tables that fit the cache, instead of
``M^2`` times ~30 scalar random reads.
"""

from __future__ import annotations

import numba
import numpy as np

from lmplace.uniqueness._kernels import _AMB, _screen_offsets, _screen_sum

#: States per tile: one 64-bit survivor mask per (tile, row).
TILE = 64
#: Beams added between two "is any member of the tile still alive" tests.
BEAMS_PER_CHECK = 8
#: Filter value of a tile slot without a state (never survives).
_NO_STATE = np.float32(1e30)


def _morton(row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Z-order code of non-negative cell coordinates (< 2**21): bits of ``col`` at even and of
    ``row`` at odd positions, so every aligned ``2^L x 2^L`` block of cells is one contiguous
    range of codes (the codes shifted right by ``2L`` are equal)."""
    code = np.zeros(len(row), dtype=np.int64)
    row = np.asarray(row, dtype=np.int64)
    col = np.asarray(col, dtype=np.int64)
    for b in range(21):
        code |= ((col >> b) & 1) << (2 * b)
        code |= ((row >> b) & 1) << (2 * b + 1)
    return code


def filter_threshold(log_tau: float, pen_max: float, n_beams: int) -> np.float32:
    """``float32`` threshold of the filter: ``log tau`` lowered by a bound of the filter's
    rounding (each of up to ``n_beams`` penalties, at most ``pen_max`` or the threshold's size,
    rounded to ``float32`` once and summed in ``float32``: relative error far below ``2^-20``
    per operation), so the filter never drops a pair the exact screening keeps."""
    scale = abs(float(log_tau)) + float(pen_max)
    margin = 4.0 * n_beams * scale * 2.0 ** -20 + 1e-6
    return np.float32(float(log_tau) - margin)


def state_tiles(heading: np.ndarray, base: np.ndarray, n_theta: int, cols_p: int):
    """Tiles of :data:`TILE` states of one heading, nearby in Z-order of their padded cells.

    Returns ``(tile_state (T, TILE) int64, -1 for an empty slot; tile_head (T,) int64)``.
    """
    heading = np.asarray(heading, np.int64)
    row, col = np.divmod(np.asarray(base, np.int64), cols_p)
    order = np.lexsort((np.arange(len(heading)), _morton(row, col), heading))
    tiles, heads = [], []
    h_sorted = heading[order]
    for j in range(n_theta):
        members = order[h_sorted == j]
        n_t = -(-len(members) // TILE)
        block = np.full(n_t * TILE, -1, np.int64)
        block[:len(members)] = members
        tiles.append(block.reshape(n_t, TILE))
        heads.append(np.full(n_t, j, np.int64))
    return np.concatenate(tiles), np.concatenate(heads)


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
def screen_offset_ids(delta, order, nvalid, lut, lo):
    """Per row and heading of ``x~``: the ids (:func:`distinct_offsets`) of the row's
    non-ambiguous cell offsets in screening order, and their count (as
    :func:`~lmplace.uniqueness._kernels._screen_offsets`)."""
    m, n_theta, k_beams = delta.shape
    ids = np.zeros((m, n_theta, k_beams), np.int32)
    count = np.zeros((m, n_theta), np.int64)
    for x in numba.prange(m):
        for j in range(n_theta):
            c = 0
            for q in range(nvalid[x]):
                d = delta[x, j, order[x, j, q]]
                if d != _AMB:
                    ids[x, j, c] = lut[d - lo]
                    c += 1
            count[x, j] = c
    return ids, count


@numba.njit(cache=True, parallel=True)
def filter_masks(r0, r1, ids, count, tile_state, tile_head, base, pen32, offsets, thr):
    """``mask[tile, x - r0]``: bit ``s`` set when state ``s`` of the tile passes the ``float32``
    filter for row ``x`` (parallel over tiles)."""
    n_tiles = tile_state.shape[0]
    n_off = offsets.shape[0]
    mask = np.zeros((n_tiles, r1 - r0), np.uint64)
    for tile in numba.prange(n_tiles):
        j = tile_head[tile]
        tab = np.empty((n_off, TILE), np.float32)
        _tile_table(tab, tile, tile_state, base, pen32, offsets, _NO_STATE)
        acc = np.empty(TILE, np.float32)
        for x in range(r0, r1):
            n = count[x, j]
            for s in range(TILE):
                acc[s] = 0.0
            alive = True
            for q0 in range(0, n, BEAMS_PER_CHECK):
                for q in range(q0, min(n, q0 + BEAMS_PER_CHECK)):
                    line = tab[ids[x, j, q]]
                    for s in range(TILE):
                        acc[s] -= line[s]
                live = 0
                for s in range(TILE):
                    live += acc[s] >= thr
                if live == 0:
                    alive = False
                    break
            if alive:
                bits = np.uint64(0)
                for s in range(TILE):
                    if acc[s] >= thr:
                        bits |= np.uint64(1) << np.uint64(s)
                mask[tile, x - r0] = bits
    return mask


@numba.njit(cache=True, inline="always")
def _tile_table(tab, tile, tile_state, base, pen, offsets, empty):
    """``tab[o, s] = pen[base[state s of the tile] + offsets[o]]`` (``empty`` for a slot
    without a state)."""
    cells = np.empty(TILE, np.int64)
    for s in range(TILE):
        t = tile_state[tile, s]
        cells[s] = base[t] if t >= 0 else base[tile_state[tile, 0]]
    for o in range(offsets.shape[0]):
        off = offsets[o]
        for s in range(TILE):
            tab[o, s] = pen[cells[s] + off]
    for s in range(TILE):
        if tile_state[tile, s] < 0:
            for o in range(offsets.shape[0]):
                tab[o, s] = empty


@numba.njit(cache=True, parallel=True)
def exact_tile_pairs(r0, mask, ids, count, tile_state, tile_head, base, pen_s, offsets,
                     log_tau):
    """The exact screening of the pairs the filter's ``mask`` keeps, tile by tile (parallel
    over tiles): the ``float64`` sums of the same penalties in the same beam order as
    :func:`~lmplace.uniqueness._kernels._screen_sum` for the members the filter kept. A partial
    sum only decreases, so "the sum over every beam is at least ``log tau``" is "never dropped".
    Returns ``(start, x~, value)``: the kept pairs grouped by tile, then by row; those of row
    ``r0 + i`` in tile ``b`` are ``start[b, i]:start[b, i + 1]``."""
    n_tiles, rows = mask.shape
    cap = np.zeros(n_tiles + 1, np.int64)
    for tile in numba.prange(n_tiles):
        c = 0
        for i in range(rows):
            bits = mask[tile, i]
            while bits:
                bits &= bits - np.uint64(1)
                c += 1
        cap[tile + 1] = c
    ptr = np.cumsum(cap)
    start = np.empty((n_tiles, rows + 1), np.int64)
    out_t = np.empty(ptr[-1], np.int32)
    out_v = np.empty(ptr[-1])
    for tile in numba.prange(n_tiles):
        if cap[tile + 1] == 0:
            start[tile, :] = ptr[tile]
            continue
        j = tile_head[tile]
        tab = np.empty((offsets.shape[0], TILE))
        _tile_table(tab, tile, tile_state, base, pen_s, offsets, np.inf)
        lanes = np.empty(TILE + 3, np.int64)
        k = ptr[tile]
        for i in range(rows):
            start[tile, i] = k
            bits = mask[tile, i]
            if bits == 0:
                continue
            x = r0 + i
            n_lanes = 0
            s = 0
            while bits:
                if bits & np.uint64(1):
                    lanes[n_lanes] = s
                    n_lanes += 1
                bits >>= np.uint64(1)
                s += 1
            for g in range(n_lanes, n_lanes + 3):
                lanes[g] = lanes[0]  # padding of the last group of four
            n = count[x, j]
            # four members at a time: four independent sums hide the subtraction latency
            for g in range(0, n_lanes, 4):
                s0, s1, s2, s3 = lanes[g], lanes[g + 1], lanes[g + 2], lanes[g + 3]
                a0 = a1 = a2 = a3 = 0.0
                for q in range(n):
                    line = tab[ids[x, j, q]]
                    a0 -= line[s0]
                    a1 -= line[s1]
                    a2 -= line[s2]
                    a3 -= line[s3]
                for h, a in ((0, a0), (1, a1), (2, a2), (3, a3)):
                    if g + h < n_lanes and a >= log_tau:
                        out_t[k] = tile_state[tile, lanes[g + h]]
                        out_v[k] = a
                        k += 1
        start[tile, rows] = k
    return start, out_t, out_v


@numba.njit(cache=True, parallel=True)
def rows_of_tile_pairs(r0, start, out_t, out_v, heading, base, delta, order, nvalid, pen_s,
                       log_tau):
    """Tile-grouped kept pairs (:func:`exact_tile_pairs`) to rows (parallel over rows):
    ``(counts (rows,), x~ int32, value)`` row by row with ``x~`` ascending, each row's self
    pair added when the screening dropped it (with its partial sum, as
    :func:`~lmplace.uniqueness._kernels.screen_block` keeps it)."""
    n_tiles = start.shape[0]
    rows = start.shape[1] - 1
    counts = np.zeros(rows, np.int64)
    has_self = np.zeros(rows, np.bool_)
    for i in numba.prange(rows):
        c = 0
        for tile in range(n_tiles):
            for k in range(start[tile, i], start[tile, i + 1]):
                c += 1
                if out_t[k] == r0 + i:
                    has_self[i] = True
        counts[i] = c + (0 if has_self[i] else 1)
    row_ptr = np.zeros(rows + 1, np.int64)
    for i in range(rows):
        row_ptr[i + 1] = row_ptr[i] + counts[i]
    kept_t = np.empty(row_ptr[rows], np.int32)
    kept_v = np.empty(row_ptr[rows])
    for i in numba.prange(rows):
        lo, hi = row_ptr[i], row_ptr[i + 1]
        f = lo
        for tile in range(n_tiles):
            for k in range(start[tile, i], start[tile, i + 1]):
                kept_t[f] = out_t[k]
                kept_v[f] = out_v[k]
                f += 1
        if not has_self[i]:
            x = r0 + i
            sd, ns = _screen_offsets(x, delta, order, nvalid)
            j = heading[x]
            q, a = _screen_sum(pen_s, base[x], sd[j], ns[j], log_tau)
            kept_t[f] = x
            kept_v[f] = a
        srt = np.argsort(kept_t[lo:hi], kind="mergesort")
        tmp_t = kept_t[lo:hi][srt].copy()
        tmp_v = kept_v[lo:hi][srt].copy()
        kept_t[lo:hi] = tmp_t
        kept_v[lo:hi] = tmp_v
    return counts, kept_t, kept_v


class SweepScreening:
    """The sweep screening's tables for one engine build (see the module docstring).

    Parameters
    ----------
    heading, base, delta, order, nvalid, pen_s
        The engine's arrays (:mod:`lmplace.uniqueness._kernels` notation).
    n_theta, cols_p : int
        Headings and padded raster width.
    log_tau : float
        Screening threshold.
    """

    #: Survivor masks and row starts held at once (bytes): sets how many rows one call screens.
    mask_budget_bytes = 64 << 20

    def __init__(self, heading, base, delta, order, nvalid, pen_s, n_theta, cols_p, log_tau):
        self.heading, self.base, self.delta = heading, base, delta
        self.order, self.nvalid, self.pen_s = order, nvalid, pen_s
        self.log_tau = float(log_tau)
        self.offsets, lut, lo = distinct_offsets(delta)
        self.ids, self.count = screen_offset_ids(delta, order, nvalid, lut, lo)
        self.tile_state, self.tile_head = state_tiles(heading, base, n_theta, cols_p)
        self.pen32 = pen_s.astype(np.float32)
        self.thr = filter_threshold(log_tau, float(pen_s.max()) if pen_s.size else 0.0,
                                    delta.shape[2])

    def rows_per_call(self, m: int) -> int:
        """Rows per :meth:`screen` call (:meth:`rows_for`)."""
        return self.rows_for(m, len(self.tile_state))

    @classmethod
    def rows_for(cls, m: int, n_tiles: int) -> int:
        """Rows per call for ``m`` states in ``n_tiles`` tiles: the survivor masks within
        :attr:`mask_budget_bytes`, and at least four calls for a progress bar on large maps
        (each call gathers the tiles' tables again, which is cheap next to the sums)."""
        by_memory = cls.mask_budget_bytes // max(1, 16 * n_tiles)
        return int(max(256, min(m, by_memory, max(1024, -(-m // 4)))))

    @classmethod
    def mask_bytes(cls, m: int, n_theta: int) -> int:
        """Bytes of the survivor masks and the per-tile row starts of one call (at most one
        part-filled tile per heading)."""
        n_tiles = -(-m // TILE) + n_theta
        return 16 * n_tiles * min(m, cls.rows_for(m, n_tiles))  # masks + row starts

    def screen(self, r0: int, r1: int):
        """``(counts, x~, values)`` of rows ``r0..r1-1`` (:func:`rows_of_tile_pairs`)."""
        mask = filter_masks(r0, r1, self.ids, self.count, self.tile_state, self.tile_head,
                            self.base, self.pen32, self.offsets, self.thr)
        pairs = exact_tile_pairs(r0, mask, self.ids, self.count, self.tile_state,
                                 self.tile_head, self.base, self.pen_s, self.offsets,
                                 self.log_tau)
        return rows_of_tile_pairs(r0, *pairs, self.heading, self.base, self.delta, self.order,
                                  self.nvalid, self.pen_s, self.log_tau)
