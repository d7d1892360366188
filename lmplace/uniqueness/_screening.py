"""Vectorized pair screening of the fast engine (docs/design.md, section 4, "Screening").

The pair-by-pair screening (:func:`~lmplace.uniqueness._kernels.screen_block`) adds a pair's
penalties ``pen[base[x~] + delta[x, heading(x~), k]]`` beam by beam and drops the pair once the
sum falls below ``log tau``. In buildings one beam adds little (most endpoints land within a
metre of some wall), so a pair needs about 30 beams to drop, and every step is a scalar random
read: the cost is ``M^2`` pairs times those steps. Bounding whole blocks of *nearby* states by
the block minimum saves little, since a block wider than a cell or two nearly always has a
wall nearby; blocks of states whose scans look alike bound well (:func:`scan_tiles`).

The *sweep* screening does the same sums as wide vector arithmetic instead:

1. States of one heading are cut into *tiles* of :data:`TILE` states whose ideal scans look
   alike (:func:`scan_tiles`: a k-d split on the beam ranges). For a tile, the penalty of
   every distinct cell offset ``o`` at each member, ``tab[o, s] = pen[base[state s] + o]``,
   is gathered once into a table (``n_offsets x TILE``), and its minimum over the members
   per offset (the *tile bound*).
2. For every row ``x`` and tile, the tile bound summed over the row's offsets in screening
   order (eight rows at a time) is at least every member's sum: when it falls below the
   threshold, the (row, tile) block is skipped. Otherwise the tile's ``TILE`` partial sums
   are one contiguous row of the table per beam: ``acc -= tab[offset id of beam k]``, which
   compiles to SIMD subtractions with no gather. Every :data:`BEAMS_PER_CHECK` beams the tile
   is abandoned for this row when no member is still above the threshold.
3. The filter runs in ``float32`` against ``log tau`` minus a margin that covers its rounding
   (:func:`filter_threshold`), so it keeps every pair the exact screening keeps, and a few more
   (:func:`filter_masks`: one bit per tile member and row; the tile bound changes no bit).
4. Row by row, the members the filter kept in every tile are screened again exactly
   (``float64``, beam order: the very sum of the pair-by-pair screening, eight members of one
   heading at a time), so the result is the same pairs with bit-identical values; a bitmap over
   the states orders each row by ``x~`` without a sort, and the row is written straight into
   the engine's per-pair arrays at a slot the filter's counts reserve (:func:`emit_rows`,
   :class:`SweepScreening`).

The work is at most ``M^2 K / (vector width)`` subtractions from tables that fit the cache
(about half of it on a real floor, where the tile bound rules out half of the blocks),
instead of ``M^2`` times ~30 scalar random reads, plus one ``float64`` sum per kept pair.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from lmplace.uniqueness._kernels import _AMB, _screen_offsets, _screen_sum, distinct_offsets

#: States per tile: one 64-bit survivor mask per (tile, row).
TILE = 64
#: Beams added between two "is any member of the tile still alive" tests.
BEAMS_PER_CHECK = 8
#: Rows whose tile bounds :func:`filter_masks` sums together (independent chains).
BOUND_ROWS = 8
#: A tile's bound is computed for the first :data:`BOUND_PROBE` rows of every
#: :data:`BOUND_PERIOD` rows of a call, and for the rest of the period only when it ruled out
#: at least the share :data:`BOUND_MIN_SHARE` of the probed blocks (below that the bound costs
#: about what it saves). Which blocks are swept changes no survivor bit.
BOUND_PERIOD = 512
BOUND_PROBE = 64
BOUND_MIN_SHARE = 0.25
#: Rows of one parallel task of :func:`emit_rows` (its bitmap and value scratch are per task).
ROW_BLOCK = 8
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


def scan_tiles(heading: np.ndarray, ranges: np.ndarray, ok: np.ndarray, n_theta: int):
    """Tiles of :data:`TILE` states of one heading whose ideal scans look alike.

    Per heading, the states are split recursively in two at the median of the beam whose
    range spreads most (max - min) over them, into halves of whole tiles, until a part fits
    one tile: a k-d tree over the range vectors (no return: longer than every range) whose
    leaves have tight per-beam range envelopes. States whose own scans agree see about the
    same walls at the same cell offsets, so their penalties at every offset agree and the tile
    bound of :func:`filter_masks` (the members' minimum penalty per offset) is nearly every
    member's penalty; the states of a row's pairs are those whose scans resemble the row's,
    so they gather in few tiles. (Tiles of nearby states bound nothing: some wall is always
    near one of them; docs/uniqueness.md, "Scale".)

    Returns ``(tile_state (T, TILE) int64, members ascending, -1 for an empty slot;
    tile_head (T,) int64)``; deterministic (stable sorts), at most one part-filled tile per
    heading.
    """
    heading = np.asarray(heading, np.int64)
    ok = np.asarray(ok, bool)
    ranges = np.asarray(ranges, np.float64)
    longest = float(ranges[ok].max()) if ok.any() else 0.0
    feat = np.where(ok, ranges, 2.0 * longest + 1.0).astype(np.float32)
    tiles, heads = [], []
    for j in range(n_theta):
        stack = [np.flatnonzero(heading == j)]
        while stack:
            ids = stack.pop()
            if len(ids) == 0:  # a heading without states
                continue
            if len(ids) <= TILE:
                block = np.full(TILE, -1, np.int64)
                block[:len(ids)] = np.sort(ids)
                tiles.append(block)
                heads.append(j)
                continue
            f = feat[ids]
            beam = int(np.argmax(f.max(axis=0) - f.min(axis=0)))
            part = ids[np.argsort(f[:, beam], kind="stable")]
            n_left = (-(-len(ids) // TILE) // 2) * TILE
            stack.append(part[n_left:])
            stack.append(part[:n_left])  # popped first: the left half's tiles come first
    if not tiles:
        return np.zeros((0, TILE), np.int64), np.zeros(0, np.int64)
    return np.stack(tiles), np.asarray(heads, np.int64)


@numba.njit(cache=True, parallel=True)
def screen_offset_ids(delta, order, nvalid, lut, lo, ids):
    """Per heading of ``x~`` and row: the ids (:func:`distinct_offsets`) of the row's
    non-ambiguous cell offsets in screening order into ``ids`` ``(n_theta, M, K)`` (heading
    first: the filter reads the rows of one heading one after the other; ``uint16`` when the
    ids fit), and their count ``(n_theta, M)`` (as
    :func:`~lmplace.uniqueness._kernels._screen_offsets`)."""
    m, n_theta, k_beams = delta.shape
    count = np.zeros((n_theta, m), np.int64)
    for x in numba.prange(m):
        for j in range(n_theta):
            c = 0
            for q in range(nvalid[x]):
                d = delta[x, j, order[x, j, q]]
                if d != _AMB:
                    ids[j, x, c] = lut[d - lo]
                    c += 1
            count[j, x] = c
    return count


@numba.njit(cache=True, parallel=True)
def filter_masks(r0, r1, ids, count, tile_state, tile_head, base, pen32, offsets, thr,
                 n_slots, bound, min_share=BOUND_MIN_SHARE):
    """``(mask, beams, pruned, bound_terms)``: ``mask[tile, x - r0]`` has bit ``s`` set when
    state ``s`` of the tile passes the ``float32`` filter for row ``x`` (parallel over tiles;
    ``n_slots`` at least the worker threads, each with its own table, so that no table is
    allocated per tile); ``beams[tile]`` is the number of beams the filter added over the
    rows, each to all :data:`TILE` members (its work: ``TILE * beams.sum()`` pair-beam terms).

    Four beams are added to the members' sums in one vector pass (one load and store of the
    sums per four beams); every :data:`BEAMS_PER_CHECK` beams the tile is abandoned for the
    row when no member is above the threshold.

    With ``bound``, each (row, tile) block first gets the *tile bound*: the same ``float32``
    sum in the same order over the tile's minimum penalty at each cell offset. IEEE addition
    is monotone, so every partial bound is at least every member's partial filter sum, and a
    partial sum only decreases: once the bound falls below ``thr`` no member can pass, and
    the block is skipped (``pruned[tile]`` blocks, ``bound_terms[tile]`` minima added) with
    the very mask the vector pass would give. It prunes when the tile's members look alike
    (:func:`scan_tiles`); a tile whose bound rules out too few blocks stops computing it
    until its next probe (:data:`BOUND_PERIOD`)."""
    n_tiles = tile_state.shape[0]
    n_off = offsets.shape[0]
    mask = np.zeros((n_tiles, r1 - r0), np.uint64)
    beams = np.zeros(n_tiles, np.int64)
    pruned = np.zeros(n_tiles, np.int64)
    bound_terms = np.zeros(n_tiles, np.int64)
    tabs = np.empty((n_slots, n_off, TILE), np.float32)
    mins = np.empty((n_slots, n_off + 1), np.float32)
    accs = np.empty((n_slots, TILE), np.float32)
    blos = np.empty((n_slots, BOUND_ROWS), np.float32)
    half = (n_tiles + 1) // 2
    for k in numba.prange(n_tiles):
        # even tiles first, then odd ones: the static halves of two workers hold tiles from
        # every part of the map (neighbouring tiles cost about the same)
        tile = 2 * k if k < half else 2 * (k - half) + 1
        tab = tabs[numba.get_thread_id()]
        acc = accs[numba.get_thread_id()]
        low = mins[numba.get_thread_id()]
        blo = blos[numba.get_thread_id()]
        j = tile_head[tile]
        _tile_table(tab, tile, tile_state, base, pen32, offsets, _NO_STATE, low, bound)
        low[n_off] = 0.0  # the sentinel id past a row's count
        added = 0
        skipped = 0
        bound_added = 0
        active = True  # whether this tile's bound is computed outside its probe windows
        probe_skipped = 0
        for x in range(r0, r1):
            n = count[j, x]
            row = ids[j, x]
            if bound:
                h = (x - r0) % BOUND_ROWS
                if h == 0:  # the bounds of the next BOUND_ROWS rows at once
                    phase = (x - r0) % BOUND_PERIOD
                    if phase == 0:
                        probe_skipped = 0
                    elif phase == BOUND_PROBE:  # keep the bound where it rules out enough
                        active = probe_skipped >= min_share * BOUND_PROBE
                    if phase < BOUND_PROBE or active:
                        bound_added += _tile_bounds(x, min(r1, x + BOUND_ROWS), j, ids,
                                                    count, low, thr, blo)
                    else:
                        blo[:] = 0.0  # no bound: every block is swept
                if blo[h] < thr:
                    skipped += 1
                    if (x - r0) % BOUND_PERIOD < BOUND_PROBE:
                        probe_skipped += 1
                    continue
            for s in range(TILE):
                acc[s] = 0.0
            q0 = 0
            live = 1
            while q0 < n:
                q1 = min(n, q0 + BEAMS_PER_CHECK)
                while q0 + 4 <= q1:
                    l0, l1 = tab[row[q0]], tab[row[q0 + 1]]
                    l2, l3 = tab[row[q0 + 2]], tab[row[q0 + 3]]
                    for s in range(TILE):
                        acc[s] = acc[s] - l0[s] - l1[s] - l2[s] - l3[s]
                    q0 += 4
                for q in range(q0, q1):
                    line = tab[row[q]]
                    for s in range(TILE):
                        acc[s] -= line[s]
                q0 = q1
                live = 0
                for s in range(TILE):
                    live += acc[s] >= thr
                if live == 0:
                    break
            added += q0
            if live:
                bits = np.uint64(0)
                for s in range(TILE):
                    if acc[s] >= thr and tile_state[tile, s] >= 0:  # (no beam: n == 0)
                        bits |= np.uint64(1) << np.uint64(s)
                mask[tile, x - r0] = bits
        beams[tile] = added
        pruned[tile] = skipped
        bound_terms[tile] = bound_added
    return mask, beams, pruned, bound_terms


@numba.njit(cache=True, inline="always")
def _tile_bounds(x0, x1, j, ids, count, low, thr, out):
    """The tile bounds of rows ``x0..x1-1`` (at most :data:`BOUND_ROWS` = 8) into ``out``:
    per row the ``float32`` sum ``-low[id]`` over its offset ids in order. The eight sums run
    together (independent chains hide the add latency) over the longest row's ids: past its
    count a row's ids are the sentinel whose ``low`` is 0, which leaves its sum unchanged.
    Stopped once every row is below ``thr`` (checked every :data:`BEAMS_PER_CHECK` beams; a
    row's sum is then a partial sum). Returns the minima added."""
    nr = x1 - x0
    n_max = 0
    for h in range(nr):
        n_max = max(n_max, count[j, x0 + h])
    i0 = ids[j, x0]
    i1 = ids[j, x0 + 1 if nr > 1 else x0]
    i2 = ids[j, x0 + 2 if nr > 2 else x0]
    i3 = ids[j, x0 + 3 if nr > 3 else x0]
    i4 = ids[j, x0 + 4 if nr > 4 else x0]
    i5 = ids[j, x0 + 5 if nr > 5 else x0]
    i6 = ids[j, x0 + 6 if nr > 6 else x0]
    i7 = ids[j, x0 + 7 if nr > 7 else x0]
    b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = np.float32(0.0)
    q0 = 0
    while q0 < n_max:
        q1 = min(n_max, q0 + BEAMS_PER_CHECK)
        for q in range(q0, q1):
            b0 -= low[i0[q]]
            b1 -= low[i1[q]]
            b2 -= low[i2[q]]
            b3 -= low[i3[q]]
            b4 -= low[i4[q]]
            b5 -= low[i5[q]]
            b6 -= low[i6[q]]
            b7 -= low[i7[q]]
        q0 = q1
        if max(max(max(b0, b1), max(b2, b3)), max(max(b4, b5), max(b6, b7))) < thr:
            break
    out[0], out[1], out[2], out[3] = b0, b1, b2, b3
    out[4], out[5], out[6], out[7] = b4, b5, b6, b7
    added = 0
    for h in range(nr):
        added += min(q0, count[j, x0 + h])
    return added


@numba.njit(cache=True, inline="always")
def _tile_table(tab, tile, tile_state, base, pen, offsets, empty, low, with_min):
    """``tab[o, s] = pen[base[state s of the tile] + offsets[o]]`` (``empty`` for a slot
    without a state) and, with ``with_min``, ``low[o]`` the minimum over the members (in the
    same pass: an empty slot first reads its tile's first member, so it never lowers it).
    The reads are at unsigned indices ``(base + offsets[0]) + (offset - offsets[0])`` (the
    offsets are sorted; no negative-index test in the gather)."""
    cells = np.empty(TILE, np.uint64)
    lo = offsets[0]
    for s in range(TILE):
        t = tile_state[tile, s]
        cells[s] = np.uint64((base[t] if t >= 0 else base[tile_state[tile, 0]]) + lo)
    for o in range(offsets.shape[0]):
        off = np.uint64(offsets[o] - lo)
        if with_min:
            v = pen[cells[0] + off]
            for s in range(TILE):
                a = pen[cells[s] + off]
                tab[o, s] = a
                v = min(v, a)
            low[o] = v
        else:
            for s in range(TILE):
                tab[o, s] = pen[cells[s] + off]
    for s in range(TILE):
        if tile_state[tile, s] < 0:
            for o in range(offsets.shape[0]):
                tab[o, s] = empty


@numba.njit(cache=True, parallel=True)
def row_capacity(r0, mask, state_slot):
    """Per row of ``mask`` (:func:`filter_masks`): the pairs the filter kept in every tile,
    plus one for the self pair when the filter dropped it (an upper bound of the row's pairs;
    ``state_slot[x] = TILE * tile + member``; parallel over rows)."""
    n_tiles, rows = mask.shape
    cap = np.empty(rows, np.int64)
    for i in numba.prange(rows):
        c = 0
        for tile in range(n_tiles):
            bits = mask[tile, i]
            while bits:
                bits &= bits - np.uint64(1)
                c += 1
        slot = state_slot[r0 + i]
        if not (mask[slot // TILE, i] >> np.uint64(slot % TILE)) & np.uint64(1):
            c += 1
        cap[i] = c
    return cap


@numba.njit(cache=True, parallel=True)
def emit_rows(r0, mask, slot, tile_state, tile_head, heading, base, delta, order, nvalid,
              pen_s, log_tau, out_t, out_v, out_e, out_row, lo):
    """The exact screening of the pairs the filter's ``mask`` keeps, row by row (parallel over
    blocks of :data:`ROW_BLOCK` rows), written in place: row ``r0 + i`` goes to
    ``slot[i]:slot[i] + counts[i]`` of ``out_t`` (``x~`` ascending), ``out_v`` (value),
    ``out_e`` (``exp`` of the value) and ``out_row`` (the row). Returns ``counts``.

    Per kept member the ``float64`` sum of the same penalties in the same beam order as
    :func:`~lmplace.uniqueness._kernels._screen_sum` (eight members of one heading at a
    time, from every tile of the heading); a partial sum only decreases, so "the sum
    over every beam is at least ``log tau``" is "never dropped". The self pair is added when
    the screening dropped it, with its partial sum (as
    :func:`~lmplace.uniqueness._kernels.screen_block` keeps it). The row's pairs are ordered
    by a bitmap over the states (a scan of the words between the lowest and the highest kept
    ``x~``), not by a sort.

    ``lo`` is the smallest cell offset (``base[x~] + lo >= 0`` for every state, the padded
    raster's border): the eight sums read ``pen_s`` through views starting at
    ``base[x~] + lo`` at the unsigned indices ``offset - lo``, which needs neither a
    negative-index test nor a register per base address per read (1.3-1.4x the sums of
    the former ``pen_s[base + offset]``; the same reads, the same values).
    """
    n_tiles, rows = mask.shape
    m = heading.shape[0]
    n_words = (m + 63) // 64
    counts = np.zeros(rows, np.int64)
    for blk in numba.prange((rows + ROW_BLOCK - 1) // ROW_BLOCK):
        seen = np.zeros(n_words, np.uint64)
        value = np.empty(m)
        members = np.empty(m, np.int64)
        cs = np.empty(8, np.int64)
        sdu = np.empty((delta.shape[1], delta.shape[2]), np.uint64)
        for i in range(blk * ROW_BLOCK, min(rows, (blk + 1) * ROW_BLOCK)):
            x = r0 + i
            sd, ns = _screen_offsets(x, delta, order, nvalid)
            for j in range(delta.shape[1]):
                for q in range(ns[j]):
                    sdu[j, q] = np.uint64(sd[j, q] - lo)
            w_lo, w_hi = n_words, -1
            n_kept = 0  # the filter's survivors of the row, by heading (tiles are)
            for tile in range(n_tiles):
                bits = mask[tile, i]
                while bits:
                    members[n_kept] = tile_state[tile, trailing_zeros(bits)]
                    bits &= bits - np.uint64(1)
                    n_kept += 1
            g1 = 0
            while g1 < n_kept:
                g0 = g1
                j = heading[members[g0]]
                while g1 < n_kept and heading[members[g1]] == j:
                    g1 += 1
                n = ns[j]
                su = sdu[j]
                # eight members at a time: eight independent sums hide the add latency (the
                # last group repeats the heading's first member)
                for g in range(g0, g1, 8):
                    for h in range(8):
                        cs[h] = base[members[g + h] if g + h < g1 else members[g0]] + lo
                    p0, p1 = pen_s[cs[0]:], pen_s[cs[1]:]
                    p2, p3 = pen_s[cs[2]:], pen_s[cs[3]:]
                    p4, p5 = pen_s[cs[4]:], pen_s[cs[5]:]
                    p6, p7 = pen_s[cs[6]:], pen_s[cs[7]:]
                    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
                    for q in range(n):
                        o = su[q]  # pen_s[base + offset] of each member
                        a0 -= p0[o]
                        a1 -= p1[o]
                        a2 -= p2[o]
                        a3 -= p3[o]
                        a4 -= p4[o]
                        a5 -= p5[o]
                        a6 -= p6[o]
                        a7 -= p7[o]
                    for h, a in ((0, a0), (1, a1), (2, a2), (3, a3), (4, a4), (5, a5), (6, a6),
                                 (7, a7)):
                        if g + h < g1 and a >= log_tau:
                            t = members[g + h]
                            w = t >> 6
                            seen[w] |= np.uint64(1) << np.uint64(t & 63)
                            value[t] = a
                            w_lo = min(w_lo, w)
                            w_hi = max(w_hi, w)
            w = x >> 6
            bit = np.uint64(1) << np.uint64(x & 63)
            if not seen[w] & bit:  # the self pair, dropped by the screening
                jx = heading[x]
                q, a = _screen_sum(pen_s, base[x], sd[jx], ns[jx], log_tau)
                seen[w] |= bit
                value[x] = a
                w_lo = min(w_lo, w)
                w_hi = max(w_hi, w)
            f = slot[i]
            for w in range(w_lo, w_hi + 1):
                bits = seen[w]
                seen[w] = 0
                while bits:
                    t = (w << 6) + trailing_zeros(bits)
                    bits &= bits - np.uint64(1)
                    a = value[t]
                    out_t[f] = t
                    out_v[f] = a
                    out_e[f] = math.exp(a)
                    out_row[f] = x
                    f += 1
            counts[i] = f - slot[i]
    return counts


@numba.njit(cache=True)
def close_gaps(slot, counts, out_t, out_v, out_e, out_row):
    """Move rows written at ``slot[i]`` (``counts[i]`` pairs each) left so that they follow
    each other from ``slot[0]`` on, in place; returns the end."""
    f = slot[0]
    for i in range(slot.shape[0]):
        src = slot[i]
        if src != f:
            for k in range(counts[i]):
                out_t[f + k] = out_t[src + k]
                out_v[f + k] = out_v[src + k]
                out_e[f + k] = out_e[src + k]
                out_row[f + k] = out_row[src + k]
        f += counts[i]
    return f


class SweepScreening:
    """The sweep screening's tables and its output for one engine build (see the module
    docstring).

    Parameters
    ----------
    heading, base, delta, order, nvalid, pen_s
        The engine's arrays (:mod:`lmplace.uniqueness._kernels` notation).
    n_theta, cols_p : int
        Headings and padded raster width.
    log_tau : float
        Screening threshold.
    offsets : tuple, optional
        ``distinct_offsets(delta)`` when already computed
        (:func:`~lmplace.uniqueness._kernels.distinct_offsets`).
    ranges, ok : ndarray, optional
        ``(M, K)`` ideal ranges and which beams have a return: with them (and
        :attr:`tile_order` ``"scan"``) the tiles are :func:`scan_tiles`, else
        :func:`state_tiles`.

    Notes
    -----
    Each :meth:`screen` call writes its rows' pairs straight into the engine's per-pair
    arrays (``x~``, value, ``exp`` of the value, row), grown in place for the call
    (``ndarray.resize``: ``realloc``, which moves the pages of a large block instead of
    copying them), so the pairs are never held twice (no joining of per-call chunks).
    """

    #: Survivor masks held at once (bytes): sets how many rows one call screens.
    mask_budget_bytes = 64 << 20
    #: Below this many states one call screens every row (the tables are gathered once).
    single_call_states = 16384
    #: ``"scan"``: tiles of look-alike scans (:func:`scan_tiles`, when the ranges are given)
    #: with the tile bound; ``"map"``: tiles of nearby states (:func:`state_tiles`) without
    #: it (it rules out almost nothing there); ``"auto"``: whichever of the two costs less on
    #: sample rows (:meth:`choose_tiles`). Same pairs either way.
    tile_order = "auto"
    #: Whether the tile bound may be used at all (:func:`filter_masks`).
    tile_bound = True
    #: Cost of one tile-bound term in filter terms (one scalar read and add against one lane
    #: of the 64-lane vector pass), for :meth:`choose_tiles`.
    bound_term_cost = 16
    #: Sample rows of :meth:`choose_tiles`: two blocks of this many rows.
    sample_rows = 128

    def __init__(self, heading, base, delta, order, nvalid, pen_s, n_theta, cols_p, log_tau,
                 offsets=None, ranges=None, ok=None):
        cpu, wall = time.process_time(), time.perf_counter()
        self.heading, self.base, self.delta = heading, base, delta
        self.order, self.nvalid, self.pen_s = order, nvalid, pen_s
        self.log_tau = float(log_tau)
        self.offsets, lut, lo = distinct_offsets(delta) if offsets is None else offsets
        #: The smallest cell offset (:func:`emit_rows` reads ``pen_s`` from ``base + lo``).
        self.offset_lo = int(self.offsets[0])  # (sorted)
        if len(base) and not (0 <= int(base.min()) + self.offset_lo
                              and int(base.max()) + int(self.offsets[-1]) < len(pen_s)):
            raise ValueError("sweep screening: cell offsets leave the padded raster")
        # past a row's count its ids are the sentinel len(offsets) (_tile_bounds)
        self.ids = np.full((n_theta, len(heading), delta.shape[2]), len(self.offsets),
                           self.id_dtype(len(self.offsets)))
        self.count = screen_offset_ids(delta, order, nvalid, lut, lo, self.ids)
        self.pen32 = pen_s.astype(np.float32)
        self.thr = filter_threshold(log_tau, float(pen_s.max()) if pen_s.size else 0.0,
                                    delta.shape[2])
        by_map = state_tiles(heading, base, n_theta, cols_p)
        tiling = self.tile_order if ranges is not None else "map"
        if tiling != "map":
            by_scan = scan_tiles(heading, ranges, ok, n_theta)
            if tiling == "auto":
                tiling = self.choose_tiles(by_scan, by_map)
        #: The tiling in use, ``"scan"`` or ``"map"``.
        self.order_used = tiling
        self.tile_state, self.tile_head = by_scan if tiling == "scan" else by_map
        self.bound = bool(self.tile_bound) and tiling == "scan"
        self.state_slot = np.empty(len(heading), np.int64)  # tile and member of each state
        filled = self.tile_state.ravel() >= 0
        self.state_slot[self.tile_state.ravel()[filled]] = np.flatnonzero(filled)
        self._out = (np.empty(0, np.int32), np.empty(0), np.empty(0), np.empty(0, np.int32))
        self._end = 0
        #: Work so far (:meth:`work`): rows screened, pair-beam terms the filter added, pairs
        #: the filter kept (each then summed exactly), (row, tile) blocks the tile bound ruled
        #: out and the minima it added.
        self.rows_done = self.filter_terms = self.filter_kept = 0
        self.blocks_pruned = self.slots_pruned = self.bound_terms = 0
        #: (row, tile) blocks in which some member passed the filter: the vector pass sums
        #: every beam of these for all :data:`TILE` members (docs/uniqueness.md, "Scale").
        self.blocks_live = 0
        self._tile_size = (self.tile_state >= 0).sum(axis=1)
        #: CPU (``time.process_time``, all threads) and wall seconds per stage so far:
        #: ``tiling`` (offset ids, tiles and the tiling choice), ``filter``, ``exact`` (the
        #: ``float64`` sums and the rows written, :func:`emit_rows`).
        self.seconds = {"tiling": [time.process_time() - cpu, time.perf_counter() - wall],
                        "filter": [0.0, 0.0], "exact": [0.0, 0.0]}

    def _clock(self, stage: str, cpu: float, wall: float) -> None:
        self.seconds[stage][0] += time.process_time() - cpu
        self.seconds[stage][1] += time.perf_counter() - wall

    def choose_tiles(self, by_scan, by_map) -> str:
        """``"scan"`` or ``"map"``: the tiling whose filter does less work on two blocks of
        :attr:`sample_rows` rows (at a quarter and three quarters of the states), counted as
        the filter's terms plus :attr:`bound_term_cost` per tile-bound term (scan tiles with
        the bound, map tiles without; :meth:`sample_cost`). Deterministic: the counts, not
        timings. Look-alike scans gather a row's pairs in few tiles on 0.5 m floors
        (docs/uniqueness.md, "Scale"); on fine grids a row's pairs are mostly its neighbours
        within a cell or two, which tiles of nearby states gather better."""
        m = len(self.heading)
        n = min(m, self.sample_rows)
        starts = sorted({min(m - n, m // 4), min(m - n, (3 * m) // 4)})
        cost = {name: self.sample_cost(tiles, bool(self.tile_bound) and name == "scan",
                                       starts, n)
                for name, tiles in (("scan", by_scan), ("map", by_map))}
        return "scan" if cost["scan"] < cost["map"] else "map"

    def sample_cost(self, tiles, bound: bool, starts, n: int) -> int:
        """The filter's counted work (pair-beam terms plus :attr:`bound_term_cost` per
        tile-bound term) on the blocks of ``n`` rows from each of ``starts``, for ``tiles``
        ``(tile_state, tile_head)``, in one :func:`filter_masks` call, so that each tile's
        table is gathered once, not once per block (on small maps the tables cost more than
        the sample rows' sums). The blocks' offset ids are copied :data:`BOUND_PERIOD` rows
        apart (a multiple of it for ``n`` larger) with rows without beams between them,
        which add no term: every block starts a probe window of the tile bound as a call of
        its own would, so the counts are those of one call per block. (With ``n`` not a
        multiple of :data:`BOUND_ROWS` a block's last group of bound rows would take rows
        without beams, which change where its sums stop: one call per block then.)"""
        if n % BOUND_ROWS:
            return sum(self.sample_cost(tiles, bound, [r0], n) for r0 in starts) \
                if len(starts) > 1 else self._filter_cost(tiles, bound, starts[0], n,
                                                          self.ids, self.count)
        period = -(-n // BOUND_PERIOD) * BOUND_PERIOD
        rows = period * (len(starts) - 1) + n
        n_theta, _, k_beams = self.ids.shape
        ids = np.full((n_theta, rows, k_beams), len(self.offsets), self.ids.dtype)
        count = np.zeros((n_theta, rows), np.int64)
        for b, r0 in enumerate(starts):
            ids[:, b * period:b * period + n] = self.ids[:, r0:r0 + n]
            count[:, b * period:b * period + n] = self.count[:, r0:r0 + n]
        return self._filter_cost(tiles, bound, 0, rows, ids, count)

    def _filter_cost(self, tiles, bound, r0, n, ids, count) -> int:
        """Counted work of one :func:`filter_masks` call over rows ``r0..r0+n-1``."""
        _, beams, _, bound_terms = filter_masks(
            r0, r0 + n, ids, count, tiles[0], tiles[1], self.base, self.pen32, self.offsets,
            self.thr, numba.config.NUMBA_NUM_THREADS, bound)
        return TILE * int(beams.sum()) + self.bound_term_cost * int(bound_terms.sum())

    @staticmethod
    def id_dtype(n_offsets: int) -> type:
        """Integer type of the offset ids: ``uint16`` when they fit (half the bytes the filter
        reads per row), else ``uint32``; unsigned, so that the filter's reads of a table row
        by id need no negative-index test."""
        return np.uint16 if n_offsets < np.iinfo(np.uint16).max else np.uint32  # (+ sentinel)

    def rows_per_call(self, m: int) -> int:
        """Rows per :meth:`screen` call (:meth:`rows_for`)."""
        return self.rows_for(m, len(self.tile_state))

    @classmethod
    def rows_for(cls, m: int, n_tiles: int) -> int:
        """Rows per call for ``m`` states in ``n_tiles`` tiles: the survivor masks within
        :attr:`mask_budget_bytes`, and from :attr:`single_call_states` states on at least
        four calls for a progress bar (each call gathers the tiles' tables again, which is
        cheap next to the sums)."""
        by_memory = cls.mask_budget_bytes // max(1, 8 * n_tiles)
        by_progress = m if m < cls.single_call_states else -(-m // 4)
        return int(max(256, min(m, by_memory, by_progress)))

    @classmethod
    def mask_bytes(cls, m: int, n_theta: int) -> int:
        """Bytes of the survivor masks and the per-row slots of one call (at most one
        part-filled tile per heading)."""
        n_tiles = -(-m // TILE) + n_theta
        rows = min(m, cls.rows_for(m, n_tiles))
        return 8 * n_tiles * rows + 32 * rows

    @staticmethod
    def table_bytes(n_offsets: float, n_threads: int) -> int:
        """Bytes of the filter's per-thread tables for ``n_offsets`` distinct cell offsets."""
        return int(n_threads * (n_offsets + 1) * TILE * 4)

    def screen(self, r0: int, r1: int) -> np.ndarray:
        """Screen rows ``r0..r1-1``, append their pairs to the output (:meth:`pairs`) and
        return their counts."""
        # static scheduling: dynamic chunks of tiles ran the sums markedly slower (numba 0.6x)
        previous = numba.set_parallel_chunksize(0)
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            mask, beams, pruned, bound_terms = filter_masks(
                r0, r1, self.ids, self.count, self.tile_state, self.tile_head, self.base,
                self.pen32, self.offsets, self.thr, numba.config.NUMBA_NUM_THREADS,
                self.bound)  # (table_bytes)
        finally:
            numba.set_parallel_chunksize(previous)
        self._clock("filter", cpu, wall)
        cpu, wall = time.process_time(), time.perf_counter()
        cap = row_capacity(r0, mask, self.state_slot)
        self.blocks_live += int(np.count_nonzero(mask))
        self.rows_done += r1 - r0
        self.filter_terms += TILE * int(beams.sum())
        self.filter_kept += int(cap.sum())
        self.blocks_pruned += int(pruned.sum())
        self.slots_pruned += int(pruned @ self._tile_size)
        self.bound_terms += int(bound_terms.sum())
        slot = np.empty(r1 - r0, np.int64)
        slot[0] = self._end
        np.cumsum(cap[:-1], out=slot[1:])
        slot[1:] += self._end
        need = int(slot[-1] + cap[-1])
        for a in self._out:
            a.resize(need, refcheck=False)  # no view of them exists yet
        counts = emit_rows(r0, mask, slot, self.tile_state, self.tile_head, self.heading,
                           self.base, self.delta, self.order, self.nvalid, self.pen_s,
                           self.log_tau, *self._out, self.offset_lo)
        del mask
        self._end = int(close_gaps(slot, counts, *self._out)) if np.any(counts != cap) \
            else need
        self._clock("exact", cpu, wall)
        return counts

    def work(self) -> dict:
        """What the screening touched so far: ``pairs_visited`` (pairs the per-beam filter
        summed at least one beam of: the members of every (row, tile) block the tile bound
        did not rule out), ``filter_terms`` (pair-beam terms it added, empty tile slots
        included), ``filter_kept`` (pairs it passed to the exact sums, self pairs it dropped
        included; the kept pairs are a subset), ``beams_per_visited_pair``, ``tile_blocks``
        and ``tile_blocks_pruned`` ((row, tile) blocks, and those the tile bound ruled out)
        and ``bound_terms`` (minima the tile bound added), ``tile_blocks_live`` (blocks in
        which some member passed the filter: the vector pass sums all their beams);
        ``tile_order``, the tiling used; ``STAGE_cpu_s`` and ``STAGE_wall_s`` per stage
        ``tiling``, ``filter`` and ``exact`` (the last with the pair arrays' growth): CPU
        seconds of all threads and wall seconds."""
        blocks = self.rows_done * len(self.tile_state)
        visited = self.rows_done * len(self.heading) - self.slots_pruned
        slots = (blocks - self.blocks_pruned) * TILE
        return {"tile_order": self.order_used,
                "pairs_visited": visited, "filter_terms": self.filter_terms,
                "filter_kept": self.filter_kept,
                "beams_per_visited_pair": self.filter_terms / slots if slots else 0.0,
                "tile_blocks": blocks, "tile_blocks_pruned": self.blocks_pruned,
                "tile_blocks_live": self.blocks_live, "bound_terms": self.bound_terms,
                **{f"{k}_cpu_s": v[0] for k, v in self.seconds.items()},
                **{f"{k}_wall_s": v[1] for k, v in self.seconds.items()}}

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(x~ int32, value, exp(value), row int32)`` of every pair screened so far, row by
        row with ``x~`` ascending (the arrays are handed over, not copied)."""
        for a in self._out:
            a.resize(self._end, refcheck=False)
        out, self._out = self._out, None
        return out
