"""The fast uniqueness engine: pair screening, sparse rows, incremental landmark updates.

Algorithm (docs/design.md, section 4; :mod:`lmplace.uniqueness._kernels` has the kernels):

1. Ideal scans once (the problem). States sit on cell centres and headings are multiples of
   ``2π/n_theta``, so the endpoint of beam ``k`` of ``x`` seen from ``x~`` is
   ``pos(x~) + r[x,k] · u(θ~ + φ_k)``, a fixed offset per ``(x, heading of x~, k)``.
2. Pair screening: for every ``(x, x~)`` accumulate the landmark-free relative log-likelihood
   ``-Σ_k min(d_k, d_max)² / 2σ_s²`` beam by beam, most discriminative beams first (scored on a
   sample of states), and drop the pair once it falls below ``log τ``. Survivors are stored per
   row (CSR). ``σ_s = max(σ_r, σ_l)`` keeps this sound for any landmark set: a landmark beam is
   scored against a subset of the obstacles (``D_lm >= D_obst``), so adding landmarks never
   raises a pair above its screening value.
3. Per pair the current relative log-likelihood, per row the shifted log-sum-exp; ``U_n``
   follows.
4. Candidate ``l`` changes only rows whose beams hit ``l`` (inverted index cell -> (row, beam),
   effect (a): those beams become landmark beams) and rows with landmark beams ending within
   ``d_max`` of ``l`` where ``l`` is nearer than the nearest landmark (an index of
   landmark-beam endpoints by cell, effect (b)); only those beams' terms are recomputed, in
   those rows' surviving pairs, with per-pair and per-row scratch arrays instead of a sort.
5. Committing a pick applies exactly these per-pair deltas to ``rel`` (and ``exp(rel)``),
   lowers the landmark distance field in a disc of radius ``d_max``, recomputes the changed
   rows' sums, and adds the new landmark beams' endpoints to the index as a layer (merged every
   :data:`MERGE_LAYERS` commits into one recent layer, or into the main index once the recent
   layers hold :data:`RECENT_SHARE` of it, :func:`_merge_recent`). The entries of the layer
   whose pair could reach :data:`IMPORTANT_THRESHOLD` through all its beams of this landmark at once
   (``rel[p] + sum_c pen_l[c]`` after the commit, the pair's value if those beams scored
   ``d = 0``; :meth:`FastEngine._important`) also form a layer of the *important index*,
   merged like the endpoint index. It is a sub-multiset of the endpoint index, and that is
   all the bound ``ub2`` below needs.

Greedy step (:meth:`FastSession.best_candidate`): the objective is not submodular, so stale
gains are no bounds and lazy greedy is not used. Instead every step prunes with exact upper
bounds, valid whenever the self pair scores 0 (``exact_self``: every ideal endpoint lies in its
hit cell, so landmark beams of the self pair end on their landmark and never enter the index):

- every effect-(b) entry only raises a non-self pair: its delta ``pen_l[c] - nd²/2σ_l²`` is
  positive (``nd < min(D_lm(c), d_max)``), and the self pair has no entry. Take the
  candidate's evaluation with effect (a) and any sub-multiset ``E'`` of its effect-(b)
  entries. Per pair the new ``rel`` is at most the exact one, so per row the new ``S`` is at
  most the exact one, while the self pair (numerator of ``"self"``) and ``C'`` (``"bound"``)
  depend on (a) only and are the same; a row that ``E'`` misses keeps its current ``U_n``,
  which is at least its exact new value (its ``S`` can only grow). So every row's ``U_n`` is
  at least its exact new value, and so are the mean and the min: an upper bound of the
  candidate's value. ``E' = ∅`` is ``ub1`` (``bmode = B_NONE``); ``E'`` = the entries of the
  important index is ``ub2`` (``B_IMPORTANT``): nearly tight, since the left-out entries of a
  pair from one landmark could not bring it above the threshold together (unless the pair's
  ``rel`` rose since its landmark was placed);
- both bounds visit only the *live* pairs of the rows hitting the candidate
  (:data:`LIVE_THRESHOLD`, :meth:`FastSession._live_pairs`, kept up to date per commit) and
  leave the others' current terms out of those rows' sums (and their effect-(b) entries out
  of ``E'``): each new term is ``>= 0``, so the bounded sum stays below the exact new ``S``.
  Most pairs fall far below their row's maximum once landmarks are placed (on Intel three
  quarters below ``1e-9`` after 75 picks), so this costs a fraction of a pass over every
  pair and prunes the same candidates;
- only rows hitting ``l`` can gain, and at best reach ``U_n = 1`` (``"self"``) or
  ``exp(B - C')`` (``"bound"``): ``ub0``, a pass over the inverted index (``ub0 >= ub1``).

Between steps the session keeps the per-row values of these bounds and of its exact
evaluations (:mod:`lmplace.uniqueness._bound_store`); they stay upper bounds until a commit
hits their row (:func:`~lmplace.uniqueness._kernels.candidate_bounds` says why), so ``ub0`` is
tightened with them, ``ub1`` is computed only where a row has no valid value, and for the mean
``ub2`` is their bound of the rows hitting the candidate plus ``ub2``'s part of the other rows
(``B_OUTSIDE``).

Candidates are ranked by that bound; the top chunk and the candidates with the best exact gains
of the previous step (a heuristic for a good first best value: which candidates are evaluated
first changes how many are evaluated, never the result) are evaluated exactly; the bounds of
:attr:`FastSession.bound_modes` (default: ``ub1`` then ``ub2``) are computed in turn for the
candidates whose previous bound can reach the best value, and the exact value only for those
whose last bound can, in decreasing order of that bound. A candidate is skipped only when a bound is
below the best exact value minus the tie tolerance (:data:`~lmplace.uniqueness.result.TIE_TOL`),
so it can neither win nor tie: the pick is the argmax of :meth:`FastSession.candidate_values`,
ties to the lowest id, exactly as in literal Algorithm 1. (The bounds and the exact values are
computed by the same kernel with the same per-entry deltas; their summation orders differ, by
a few ulps, far below the tie tolerance.)

Exactness: pruned pairs have ``p(z^x|x~) < τ · p(z^x|x)``, so each row's sum misses at most
``(M - 1) τ`` of its value: ``|log U_fast - log U_exact| <= log(1 + (M - 1) τ)`` (also for
``log U_n``). Everything else is exact up to rounding (the commit's incremental ``rel`` differs
from a fresh evaluation by a few ulps).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numba
import numpy as np

from lmplace.errors import InputError, ResourceError
from lmplace.interfaces import Engine, Objective, objective_value
from lmplace.sensing._kernels import beam_constant, beam_penalty, penalty_scale
from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness._bound_store import BoundStore
from lmplace.uniqueness._screening import SweepScreening
from lmplace.uniqueness.problem import UniquenessProblem, check_memory, format_bytes
from lmplace.uniqueness.result import (
    MIN_COUNT_RTOL,
    TIE_TOL,
    Session,
    UniquenessResult,
    argmax_lowest_id,
    argmax_min_ties,
    check_weights,
)

__all__ = ["FastEngine", "FastSession", "base_state", "beam_offsets", "build_raster",
           "inverted_index", "pruning_bound", "screen_pairs"]

#: Peak bytes per surviving pair of building the engine and one evaluation, per screening:
#: tilde (4), rel (8), pair_row (4), erel (8) and the evaluated state's rel + erel (16); the
#: pair screening also holds its per-call chunks while they are joined (12), the sweep writes
#: into the pair arrays in place. Checked against the measured peak in
#: ``benchmarks/bench_scale.py``.
PAIR_BYTES = {"sweep": 40, "pairs": 52}
#: More bytes per pair while a session runs: its state's rel + erel (16), its live pairs (4)
#: and, per scratch slot (parallel worker), the candidate kernels' two floats and a flag (17).
SESSION_PAIR_BYTES = 20
SLOT_PAIR_BYTES = 17
#: Commits whose new endpoint-index entries stay in separate layers before a merge.
MERGE_LAYERS = 8
#: The recent layers are merged into the main endpoint index once they hold at least this
#: share of its entries; before that, into one recent layer (:func:`_merge_recent`).
RECENT_SHARE = 0.25
#: Candidate-kernel calls of a greedy step with at most this many candidates (bounds), or a
#: single one (values), run in the calling thread alone: a parallel region's start and end
#: cost more than the work (on a busy 2-core machine 0.6-8 ms of CPU per region, spent
#: waiting for the other thread, against 0.01 ms in one thread; docs/uniqueness.md).
SERIAL_CANDIDATES = 16
#: Pair screening schemes of :class:`FastEngine` (both keep exactly the same pairs).
SCREENINGS = ("sweep", "pairs")
#: Endpoint-index entries whose pair could reach at least this relative likelihood (the row
#: maximum is 1) through their landmark beam form the *important* index of the bound ``ub2``.
IMPORTANT_THRESHOLD = 1e-3
#: Pairs with ``exp(rel)`` at least this (and the self pair) are the *live* pairs the upper
#: bounds visit (:func:`~lmplace.uniqueness._kernels.live_rows`); the others' terms are left
#: out of the bounded row sums, a lower bound of the new sum whatever their deltas.
LIVE_THRESHOLD = 1e-6


def pruning_bound(n_states: int, tau: float) -> float:
    """Largest ``|log U_fast - log U_exact|`` the pruning can cause: ``log(1 + (M-1) τ)``."""
    return math.log1p(max(n_states - 1, 0) * tau)


class _State:
    """Mutable per-landmark-set arrays (:class:`~lmplace.uniqueness._kernels.LandmarkState`)."""

    __slots__ = ("landmarks", *K.LandmarkState._fields)

    def copy(self) -> _State:
        new = _State()
        for name in self.__slots__:
            value = getattr(self, name, None)
            setattr(new, name, value.copy() if hasattr(value, "copy") else value)
        new.landmarks = list(self.landmarks)
        return new

    def dyn(self) -> K.LandmarkState:
        """The arrays as the kernels' record (no copies)."""
        return K.LandmarkState(*(getattr(self, name) for name in K.LandmarkState._fields))


# -- building the engine, step by step (FastEngine.__init__) ---------------------------------


class BeamRaster(NamedTuple):
    """Step 1, the raster: the padded grid, the states' and beams' cells, the penalties."""

    geo: K.PaddedGrid
    #: ``(M, 2)`` positions, ``(M,)`` heading indices and padded cells of the states.
    xy: np.ndarray
    heading: np.ndarray
    base: np.ndarray
    #: True when every state sits on its cell centre (integer cell offsets are exact).
    on_centre: bool
    #: ``(M, K)`` ideal ranges (``inf``: no return), which beams have one, their hit cells.
    ranges: np.ndarray
    ok: np.ndarray
    hit: np.ndarray
    #: Per padded cell: on the real raster, plain-beam and screening penalties.
    real: np.ndarray
    pen_r: np.ndarray
    pen_s: np.ndarray


def padded_grid(raster, longest_m: float, max_dist_m: float) -> K.PaddedGrid:
    """The working raster with a border beyond the longest beam and ``d_max`` (``B`` cells,
    docs/design.md, section 4): every endpoint of every pair falls inside it."""
    res = float(raster.resolution_m)
    border = int(math.ceil(max(longest_m, max_dist_m) / res)) + 2
    return K.PaddedGrid(float(raster.origin_x_m), float(raster.origin_y_m),
                        math.cos(raster.yaw_rad), math.sin(raster.yaw_rad),
                        bool(raster.yaw_rad == 0.0), res, int(raster.rows), int(raster.cols),
                        border, int(raster.cols) + 2 * border)


def padded_cells(geo: K.PaddedGrid, real_cells) -> np.ndarray:
    """Padded cells of flat cell ids of the working raster."""
    rr, cc = np.divmod(np.asarray(real_cells, dtype=np.int64), geo.cols)
    return (rr + geo.border) * geo.cols_padded + cc + geo.border


def build_raster(problem: UniquenessProblem, grid, field, sigma_screen_m: float) -> BeamRaster:
    """Step 1: the padded raster, the states' cells (which must lie on the working raster),
    the beams' hit cells and the penalty rasters (:func:`~lmplace.sensing._kernels.
    beam_penalty`, off the raster ``d = d_max``)."""
    st, sc, r = problem.states, problem.scans, grid.raster
    xy = np.ascontiguousarray(st.xy, dtype=np.float64)
    heading = np.ascontiguousarray(st.heading_index, dtype=np.int64)
    ranges = np.asarray(sc.ranges, dtype=np.float64)
    hit_sites = np.asarray(sc.hit_ids, dtype=np.int64)
    ok = (hit_sites >= 0) & np.isfinite(ranges)
    ranges = np.ascontiguousarray(np.where(ok, ranges, np.inf))
    longest = float(ranges[ok].max()) if ok.any() else 0.0
    dmax = field.max_dist_m
    geo = padded_grid(r, longest, dmax)
    border, cols_p = geo.border, geo.cols_padded
    hit = np.zeros(hit_sites.shape, dtype=np.int64)  # padded cell 0 is border: never a lm
    hit[ok] = padded_cells(geo, problem.map.site_cells(hit_sites[ok]))
    # state cells; the integer offsets need states on cell centres
    srow, scol, inside = r.cell_of(xy)
    if not inside.all():
        raise InputError("states must lie on the working raster", field="states")
    base = (srow + border) * cols_p + scol + border
    centre = r.centres(srow * r.cols + scol)
    on_centre = bool(np.all(np.abs(centre - xy) <= 1e-9 * max(1.0, geo.resolution_m)))
    rows_p = r.rows + 2 * border
    real = np.zeros((rows_p, cols_p), dtype=np.bool_)
    real[border:border + r.rows, border:border + r.cols] = True
    d_obst = np.full((rows_p, cols_p), dmax)
    d_obst[border:border + r.rows, border:border + r.cols] = np.minimum(
        np.asarray(grid.obstacle_m, dtype=np.float64), dmax)
    d_obst = d_obst.ravel()
    pen_r = beam_penalty(d_obst, field.sigma_range_m, dmax)
    # the screening factor as the engine has always rounded it (pow, not a product): the
    # kept pairs and their values stay bit for bit those of earlier versions
    pen_s = d_obst * d_obst * (1.0 / (2 * sigma_screen_m ** 2))
    return BeamRaster(geo, xy, heading, base, on_centre, ranges, ok, hit, real.ravel(), pen_r,
                      pen_s)


class BeamOffsets(NamedTuple):
    """The cell offsets of every endpoint and the screening order of each row's beams."""

    delta: np.ndarray
    validk: np.ndarray
    nvalid: np.ndarray
    order: np.ndarray
    #: :func:`~lmplace.uniqueness._kernels.distinct_offsets` of ``delta``.
    offsets: tuple
    n_ambiguous: int
    #: ``np.nonzero(ok)``: (row, beam) of every valid beam, in order (the inverted index
    #: reuses it).
    valid: tuple


def beam_offsets(ras: BeamRaster, directions, n_sample: int) -> BeamOffsets:
    """Step 2a: cell offsets (:func:`~lmplace.uniqueness._kernels.cell_offsets`; all
    ambiguous when states are off their cell centres), the valid beams of each row and their
    screening order (:func:`~lmplace.uniqueness._kernels.beam_order`)."""
    geo, ok = ras.geo, ras.ok
    m, k = ras.ranges.shape
    ucos, usin = directions
    delta = K.cell_offsets(ras.ranges, ucos, usin, geo.cos_yaw, geo.sin_yaw, geo.resolution_m,
                           geo.cols_padded)
    if not ras.on_centre:
        delta[:] = K.AMBIGUOUS
    n_ambiguous = int(np.sum(delta[np.broadcast_to(ok[:, None, :], delta.shape)]
                             == K.AMBIGUOUS))
    nvalid = ok.sum(axis=1).astype(np.int64)
    validk = np.zeros((m, k), dtype=np.int16)
    vr, vk = np.nonzero(ok)
    validk[vr, np.arange(len(vr)) - np.repeat(np.cumsum(nvalid) - nvalid, nvalid)] = vk
    offsets = K.distinct_offsets(delta)
    order = K.beam_order(ras.heading, ras.base, delta, validk, nvalid, ras.pen_s, int(n_sample),
                         *offsets)
    return BeamOffsets(delta, validk, nvalid, order, offsets, n_ambiguous, (vr, vk))


class ScreenedPairs(NamedTuple):
    """Step 2b: the surviving pairs, row by row (CSR), with their landmark-free values."""

    row_ptr: np.ndarray
    tilde: np.ndarray
    rel: np.ndarray
    erel: np.ndarray
    pair_row: np.ndarray
    seconds: float
    #: What the screening touched (:meth:`~lmplace.uniqueness._screening.SweepScreening.work`;
    #: the pair-by-pair screening visits every pair and keeps what it returns).
    work: dict


class MemoryBudget(NamedTuple):
    """What screening may hold: the dense arrays' bytes, bytes per pair, the limit."""

    dense: int
    pair_bytes: int
    limit: int

    def check(self, total: int, rows_done: int, m: int) -> None:
        """Refuse (:class:`~lmplace.errors.ResourceError`) once ``total`` pairs after
        ``rows_done`` of ``m`` rows exceed the limit."""
        if self.dense + total * self.pair_bytes > self.limit:
            projected = total / rows_done * m
            raise ResourceError(
                f"the fast engine's surviving pairs need about "
                f"{format_bytes(self.dense + projected * self.pair_bytes)} (projected from "
                f"{rows_done:,} of {m:,} rows), more than the memory limit "
                f"{format_bytes(self.limit)}; for a uniqueness map use --engine streaming "
                "(the same values without storing the pairs), else a coarser working "
                "resolution, fewer headings, fewer beams, a smaller max range or a larger tau")


def screening_rows(m: int) -> int:
    """Rows per call of the pair-by-pair screening (its ``(rows, M)`` buffers ~ 8 MB)."""
    return int(max(64, min(m, (8 << 20) // max(1, 4 * m))))


def screen_pairs(ras: BeamRaster, off: BeamOffsets, n_theta: int, log_tau: float,
                 screening: str, budget: MemoryBudget,
                 progress: Callable[[int, int], None] | None = None) -> ScreenedPairs:
    """Step 2b: pair screening (the class docstring of :class:`FastEngine`), in calls of a
    block of rows, checking the memory budget after each."""
    start = time.perf_counter()
    m = len(ras.heading)
    if screening == "sweep":
        sweep = SweepScreening(ras.heading, ras.base, off.delta, off.order, off.nvalid,
                               ras.pen_s, n_theta, ras.geo.cols_padded, log_tau, off.offsets,
                               ras.ranges, ras.ok)
        block = sweep.rows_per_call(m)
    else:
        block = screening_rows(m)
        buf = np.empty((block, m), dtype=np.int32)
        buf_val = np.empty((block, m), dtype=np.float64)
    chunks, val_chunks, counts_all = [], [], np.zeros(m, dtype=np.int64)
    total = 0
    previous_chunk = numba.set_parallel_chunksize(8)  # rows differ in cost: balance
    try:
        for r0 in range(0, m, block):
            r1 = min(m, r0 + block)
            if screening == "sweep":
                counts = sweep.screen(r0, r1)  # writes into its output in place
            else:
                counts = K.screen_block(r0, r1, ras.heading, ras.base, off.delta, off.order,
                                        off.nvalid, ras.pen_s, log_tau, buf, buf_val)
                kept_t, kept_v = K.compact_rows(buf, buf_val, counts)
                chunks.append(kept_t)
                val_chunks.append(kept_v)
            counts_all[r0:r1] = counts
            total += int(counts.sum())
            budget.check(total, r1, m)
            if progress is not None:
                progress(r1, m)
    finally:
        numba.set_parallel_chunksize(previous_chunk)
    seconds = time.perf_counter() - start
    row_ptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(counts_all, out=row_ptr[1:])
    if screening == "sweep":
        work = sweep.work()
        tilde, rel0, erel0, pair_row = sweep.pairs()
    else:
        work = {"pairs_visited": m * m, "filter_kept": int(counts_all.sum())}
        tilde = np.concatenate(chunks) if chunks else np.zeros(0, np.int32)
        rel0 = np.concatenate(val_chunks) if val_chunks else np.zeros(0)
        pair_row = np.repeat(np.arange(m, dtype=np.int32), counts_all)
        erel0 = K.exp_of(rel0)
    return ScreenedPairs(row_ptr, tilde, rel0, erel0, pair_row, seconds, work)


def inverted_index(hit: np.ndarray, ok: np.ndarray, n_cells: int, valid: tuple | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 3: ``(inv_ptr, inv_row, inv_beam)``, padded cell -> (row, beam) of the ideal
    beams hitting it (CSR; ``np.nonzero`` lists (row, beam) in order and a stable sort by cell
    keeps that order within a cell). ``valid``: ``np.nonzero(ok)`` when already at hand
    (:attr:`BeamOffsets.valid`)."""
    vr, vk = np.nonzero(ok) if valid is None else valid
    inv_ptr, srt = K.counting_sort(hit[vr, vk], n_cells)
    return inv_ptr, vr[srt].astype(np.int64), vk[srt].astype(np.int64)


def landmark_disc(max_dist_m: float, resolution_m: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(dr, dc, dist)``: the cell offsets within ``d_max`` of a cell and their centre
    distances, metres (the cells a landmark's distance field can lower; EDT arithmetic)."""
    rad = int(math.ceil(max_dist_m / resolution_m))
    dr, dc = np.mgrid[-rad:rad + 1, -rad:rad + 1]
    dr, dc = dr.ravel(), dc.ravel()
    dist = np.sqrt((dr * resolution_m) ** 2 + (dc * resolution_m) ** 2)
    inside = dist < max_dist_m
    return dr[inside].astype(np.int64), dc[inside].astype(np.int64), dist[inside]


def recompute_rows(delta: np.ndarray, ok: np.ndarray, sigma_range_m: float,
                   sigma_landmark_m: float) -> np.ndarray:
    """Rows whose screening value is not their exact landmark-free ``rel``: every row when
    the screening sigma is ``sigma_landmark`` (``> sigma_range``), else those with an
    ambiguous offset (screening leaves those beams out)."""
    if sigma_landmark_m > sigma_range_m:
        return np.arange(len(delta), dtype=np.int64)
    amb = (delta == K.AMBIGUOUS) & ok[:, None, :]
    return np.flatnonzero(amb.any(axis=(1, 2))).astype(np.int64)


def empty_index(n_cells: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(ent_ptr, ent_pair, rec_ptr, rec_pair)`` of an endpoint index without entries."""
    return (np.zeros(n_cells + 1, dtype=np.int64), np.zeros(0, dtype=np.int32),
            np.zeros((0, n_cells + 1), dtype=np.int64), np.zeros(0, dtype=np.int32))


def base_state(st: K.PairArrays, par: K.ModelParams, geo: K.PaddedGrid,
               pairs: ScreenedPairs, recompute: np.ndarray) -> _State:
    """Step 4: the landmark-free state (``log_un`` is left to the engine, which needs the
    state's self pairs for the normalizer first): ``rel`` from the screening, recomputed
    exactly in ``recompute`` (:func:`recompute_rows`), the row sums and constants."""
    n_cells, m = len(st.real), len(st.heading)
    base = _State()
    base.landmarks = []
    base.is_lm = np.zeros(n_cells, dtype=np.bool_)
    base.dlm = np.full(n_cells, np.inf)
    base.pen_l = np.full(n_cells, par.pen_l_off)
    base.rel = pairs.rel
    base.S = np.empty(m)
    base.C = np.empty(m)
    base.log_un = np.empty(m)
    base.ent_ptr, base.ent_pair, base.rec_ptr, base.rec_pair = empty_index(n_cells)
    base.imp_ptr, base.imp_pair, base.irec_ptr, base.irec_pair = empty_index(n_cells)
    base.C[:] = st.nvalid * par.c_r
    base.erel = pairs.erel
    base.S[:] = np.add.reduceat(base.erel, st.row_ptr[:-1])  # every row holds its self pair
    K.row_values(recompute, st, par, geo, base.is_lm, base.pen_l, base.rel, base.S, base.C)
    K.exp_rows(recompute, st.row_ptr, base.rel, base.erel)  # the rows row_values changed
    return base


def dense_bytes(m: int, k: int, n_theta: int, max_range_m: float, raster, screening: str
                ) -> int:
    """Bytes of the engine's dense arrays (without the pairs): ranges, hits, valid beams,
    inverted index; offsets + screening order + the sweep's offset ids; per row; per padded
    cell (8 arrays); the pair screening's buffer or the sweep's survivor masks and per-thread
    tables (a row per cell offset within the maximum range)."""
    r = raster
    pad_cells = (r.rows + 2 * (max_range_m / r.resolution_m + 4)) * (
        r.cols + 2 * (max_range_m / r.resolution_m + 4))
    offsets_bound = math.pi * (max_range_m / r.resolution_m + 2) ** 2
    return (m * k * (8 + 8 + 2 + 16) + m * n_theta * k * (4 + 2 + 4) + m * 64
            + pad_cells * 8 * 9
            + (SweepScreening.mask_bytes(m, n_theta)
               + SweepScreening.table_bytes(offsets_bound, numba.config.NUMBA_NUM_THREADS)
               if screening == "sweep" else screening_rows(m) * m * 12))


def _model(problem: UniquenessProblem, tau: float, screening: str):
    """The checked inputs: ``(field, grid)`` (:class:`~lmplace.interfaces.GaussianField`, the
    working distance grid)."""
    if not (0.0 < tau < 1.0):
        raise InputError(f"expected a number in (0, 1), got {tau}", field="tau")
    sensor = problem.sensor
    field = sensor.gaussian_field()  # the declared eq. 7-8 parameters, or None
    if field is None:
        raise InputError(f"the fast engine needs a Gaussian likelihood-field sensor, not "
                         f"{sensor.label!r}; use --engine reference", field="engine")
    grid = problem.map.distance_grid(working=True)
    if grid is None:
        raise InputError("the fast engine needs a map with distance rasters; use the "
                         "reference engine", field="engine")
    if screening not in SCREENINGS:
        raise InputError(f"expected one of {', '.join(map(repr, SCREENINGS))}, got "
                         f"{screening!r}", field="screening")
    return field, grid


@contextlib.contextmanager
def _one_thread(alone: bool):
    """Run the numba kernels called inside in the calling thread only when ``alone`` (the
    results are the same: every parallel kernel of the greedy step works per candidate)."""
    if not alone:
        yield
        return
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def _appended(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """``old`` followed by ``new``, written in place after ``old`` when ``old`` is the start
    of a buffer with room (a layer's entries are appended at every commit: copying all the
    recent layers each time would cost more than the commit), else in a new buffer with room
    for as many again."""
    n, k = len(old), len(new)
    buf = old.base
    if not (n and isinstance(buf, np.ndarray) and buf.ndim == 1 and buf.dtype == old.dtype
            and len(buf) >= n + k and buf.ctypes.data == old.ctypes.data):
        buf = np.empty(max(2 * (n + k), 1 << 12), old.dtype)
        buf[:n] = old
    buf[n:n + k] = new
    return buf[:n + k]


def _merge_recent(state: _State, ptr_name: str, pair_name: str, rec_ptr_name: str,
                  rec_pair_name: str) -> None:
    """Merge the recent layers of one endpoint index (:data:`MERGE_LAYERS` of them): into
    the main CSR once they hold at least :data:`RECENT_SHARE` of its entries, else into one
    recent layer (entries keep their order within a cell either way: main, then the layers
    oldest first). The main index is then rewritten only when it has grown by that share,
    not every :data:`MERGE_LAYERS` commits (on a 20k-state floor it holds tens of millions
    of entries after 200 picks)."""
    main, rec_ptr, rec_pair = (getattr(state, ptr_name), getattr(state, pair_name)), \
        getattr(state, rec_ptr_name), getattr(state, rec_pair_name)
    if len(rec_pair) >= RECENT_SHARE * len(main[1]):
        ptr, pairs = K.merge_layers(*main, rec_ptr, rec_pair, state.dlm)
        setattr(state, ptr_name, ptr)
        setattr(state, pair_name, pairs)
        setattr(state, rec_ptr_name, rec_ptr[:0].copy())
        setattr(state, rec_pair_name, rec_pair[:0].copy())
        return
    ptr, pairs = K.merge_layers(np.ascontiguousarray(rec_ptr[0]), rec_pair,
                                np.ascontiguousarray(rec_ptr[1:]), rec_pair, state.dlm)
    setattr(state, rec_ptr_name, ptr[None, :].copy())
    setattr(state, rec_pair_name, pairs)


class FastEngine(Engine):
    """Exact-up-to-τ uniqueness with sparse pairs and incremental landmark updates.

    Parameters
    ----------
    problem : UniquenessProblem
        Needs a sensor declaring ``gaussian_field()`` (eq. 7-8) and a map with distance
        rasters (``distance_grid(working=True)``).
    tau : float
        Pairs with ``p(z^x | x~) < tau · p(z^x | x)`` are dropped (default 1e-12).
    progress : callable, optional
        ``progress(rows_done, rows_total)`` during screening (the CLI draws a bar with it).
    n_sample : int
        States sampled per row to order beams for screening.
    screening : {"sweep", "pairs"}
        ``sweep`` (default) screens tiles of 64 nearby states of one heading at once with
        vector arithmetic in ``float32`` (a conservative filter) and screens the pairs it
        keeps again exactly (:mod:`lmplace.uniqueness._screening`); ``pairs`` screens every
        pair (the check). Both keep exactly the same pairs with bit-identical values.

    Attributes
    ----------
    n_pairs : int
        Surviving pairs.
    build_seconds : float
        Time of the ordering + screening + first evaluation.
    screening_seconds : float
        Time of the pair screening alone.
    screening_work : dict
        What the screening touched: ``pairs_visited`` (pairs the per-beam filter summed:
        ``M^2`` less the members of the (row, tile) blocks the tile bound ruled out,
        docs/uniqueness.md, "Scale"), ``filter_kept`` (pairs passed to the exact sums) and
        with ``sweep`` the tiling used, the blocks and those ruled out, the filter's
        pair-beam terms and ``beams_per_visited_pair``
        (:meth:`~lmplace.uniqueness._screening.SweepScreening.work`).
    arrays : PairArrays
        The kernels' static arrays (:class:`~lmplace.uniqueness._kernels.PairArrays`).
    params : ModelParams
        The observation model's numbers and the normalization
        (:class:`~lmplace.uniqueness._kernels.ModelParams`).
    grid : PaddedGrid
        The padded working raster (:class:`~lmplace.uniqueness._kernels.PaddedGrid`).

    Notes
    -----
    Built in four named steps (docs/design.md, section 4): :func:`build_raster`,
    :func:`beam_offsets` + :func:`screen_pairs`, :func:`inverted_index` and
    :func:`base_state`.
    """

    name = "fast"

    def __init__(self, problem: UniquenessProblem, *, tau: float = 1e-12,
                 progress: Callable[[int, int], None] | None = None, n_sample: int = 16,
                 screening: str = "sweep"):
        start = time.perf_counter()
        tau = float(tau)
        field, grid = _model(problem, tau, screening)
        self.problem, self.tau, self.field = problem, tau, field
        m, k = problem.scans.ranges.shape
        n_theta = problem.states.n_theta
        pair_bytes = self._pair_bytes = PAIR_BYTES[screening]
        dense = self._dense_bytes = dense_bytes(m, k, n_theta, problem.sensor.max_range_m,
                                                grid.raster, screening)
        limit = problem.memory_limit_bytes
        check_memory(dense + m * pair_bytes, limit,
                     f"the fast engine's arrays ({m:,} states x {k} beams)")
        self.raster = grid.raster
        sr, sl, dmax = field.sigma_range_m, field.sigma_landmark_m, field.max_dist_m
        self.sigma_screen = max(sr, sl)
        # 1. the raster; 2. cell offsets, beam order and pair screening
        ras = build_raster(problem, grid, field, self.sigma_screen)
        self.grid = geo = ras.geo
        directions = tuple(np.ascontiguousarray(a) for a in problem.directions)
        off = beam_offsets(ras, directions, n_sample)
        self.n_ambiguous = off.n_ambiguous
        pairs = screen_pairs(ras, off, n_theta, math.log(tau), screening,
                             MemoryBudget(dense, pair_bytes, limit), progress)
        self.screening_seconds = pairs.seconds
        self.screening_work = pairs.work
        # 3. the inverted index (and the self pairs, the landmark disc)
        selfp = K.self_pairs(pairs.row_ptr, pairs.tilde)  # rows are sorted by x~
        n_cells = len(ras.real)
        self.arrays = K.PairArrays(
            ras.heading, ras.base, off.delta, ras.xy, ras.ranges, *directions, off.validk,
            off.nvalid, ras.hit, pairs.row_ptr, pairs.tilde, pairs.pair_row, selfp,
            *inverted_index(ras.hit, ras.ok, n_cells, off.valid),
            *landmark_disc(dmax, geo.resolution_m), ras.pen_r, ras.real)
        self.n_pairs = int(pairs.row_ptr[-1])
        self._lookup = None  # states by (cell, heading), built at the first removal
        # 4. the landmark-free state; the normalizer B needs its self pairs
        self.params = K.ModelParams(
            float(beam_penalty(dmax, sr, dmax)), float(beam_penalty(dmax, sl, dmax)),
            beam_constant(sr), beam_constant(sl), penalty_scale(sl), dmax,
            problem.normalization == "self", 0.0)
        base = base_state(self.arrays, self.params, geo, pairs,
                          recompute_rows(off.delta, ras.ok, sr, sl))
        self.exact_self = bool(np.all(base.rel[selfp] == 0.0))
        self.params = self.params._replace(bound_const=float(np.min(base.C + base.rel[selfp])))
        self._update_log_un(base, np.arange(m, dtype=np.int64))
        self._base = base
        self.build_seconds = time.perf_counter() - start
        self.info = {"pairs": self.n_pairs, "pairs_per_state": self.n_pairs / m, "tau": tau,
                     "build_seconds": self.build_seconds,
                     "screening_seconds": self.screening_seconds, "screening": screening,
                     **{f"screening_{k}": v for k, v in pairs.work.items()},
                     "pruning_bound": pruning_bound(m, tau),
                     "memory_estimate_bytes": self.memory_estimate_bytes(),
                     "threads": numba.get_num_threads()}

    def memory_estimate_bytes(self, session: bool = False) -> int:
        """Estimated peak memory of this engine (its arrays, and per surviving pair the
        :data:`PAIR_BYTES` of its screening), with ``session`` also of one incremental
        session (:data:`SESSION_PAIR_BYTES` and :data:`SLOT_PAIR_BYTES` per scratch slot, per
        pair, and its kept bound values, :class:`~lmplace.uniqueness._bound_store.
        BoundStore`). The constructor checks the same figure, projected from the rows screened
        so far, against the memory limit."""
        per_pair = self._pair_bytes
        extra = 0
        if session:
            slots = max(1, min(FastSession.max_slots, numba.get_num_threads()))
            per_pair += SESSION_PAIR_BYTES + slots * SLOT_PAIR_BYTES
            extra = BoundStore.estimate_bytes(len(self.arrays.inv_row),
                                              len(self.problem.candidates), self.n_states,
                                              slots)
        return int(self._dense_bytes + self.n_pairs * per_pair + extra)

    # -- helpers --------------------------------------------------------------------------
    @property
    def bound_constant(self) -> float:
        """``min_x log p(z^{x*} | x, ∅)``: the paper's normalizer (``"bound"``)."""
        return self.params.bound_const

    def pair_states(self, row: int) -> np.ndarray:
        """The surviving pairs' states ``x~`` of ``row`` (ascending, the self pair included)."""
        ptr = self.arrays.row_ptr
        return self.arrays.tilde[int(ptr[row]):int(ptr[row + 1])].astype(np.int64)

    def _update_log_un(self, state: _State, rows: np.ndarray) -> None:
        selfp = self.arrays.selfp
        if self.problem.normalization == "self":
            state.log_un[rows] = state.rel[selfp[rows]] - np.log(state.S[rows])
        else:
            state.log_un[rows] = self.params.bound_const - state.C[rows] - np.log(state.S[rows])

    def cells(self, site_ids) -> np.ndarray:
        """Padded cells of sites (same shape as ``site_ids``)."""
        ids = np.asarray(site_ids, dtype=np.int64)
        real = np.asarray(self.problem.map.site_cells(ids.ravel()), dtype=np.int64)
        return padded_cells(self.grid, real).reshape(ids.shape)

    def landmark_free(self) -> _State:
        """A copy of the landmark-free state (a session's start)."""
        return self._base.copy()

    def _disc_update(self, state: _State, cell: int) -> tuple[np.ndarray, np.ndarray]:
        """Lower the landmark field around ``cell``; returns the cells that changed and their
        previous landmark distances."""
        cells, nd = self._disc_cells(cell)
        lower = nd < state.dlm[cells]
        cells, nd = cells[lower], nd[lower]
        old = state.dlm[cells]
        state.dlm[cells] = nd
        state.pen_l[cells] = beam_penalty(nd, self.field.sigma_landmark_m, self.params.max_dist)
        return cells, old

    def _disc_cells(self, cell: int) -> tuple[np.ndarray, np.ndarray]:
        """The real cells within ``d_max`` of padded cell ``cell`` and their distances."""
        st, cols = self.arrays, self.grid.cols_padded
        lr, lc = divmod(int(cell), cols)
        cells = (lr + st.disc_dr) * cols + lc + st.disc_dc
        ok = st.real[cells]
        return cells[ok], st.disc_dist[ok]

    def rows_hitting(self, cell: int) -> np.ndarray:
        """Rows with an ideal beam hitting padded cell ``cell`` (ascending)."""
        st = self.arrays
        return np.unique(st.inv_row[st.inv_ptr[cell]:st.inv_ptr[cell + 1]])

    def _state_with(self, landmarks: tuple[int, ...]) -> _State:
        """A fresh state with ``landmarks`` (no endpoint index; for :meth:`evaluate`)."""
        state = self._base.copy()
        if not landmarks:
            return state
        cells = self.cells(landmarks)
        for c in cells:
            self._disc_update(state, int(c))
        state.is_lm[cells] = True
        state.landmarks = list(landmarks)
        rows = np.flatnonzero(state.is_lm[self.arrays.hit].any(axis=1)).astype(np.int64)
        K.row_values(rows, self.arrays, self.params, self.grid, state.is_lm, state.pen_l,
                     state.rel, state.S, state.C)
        self._update_log_un(state, rows)
        K.exp_rows(rows, self.arrays.row_ptr, state.rel, state.erel)  # others keep base's
        return state

    def _rebuilt(self, landmarks: list[int]) -> _State:
        """A session state with ``landmarks`` (in this order) built at once (the slow, obvious
        counterpart of :meth:`uncommit`, which the tests compare with it): the fresh state of
        :meth:`_state_with` plus the endpoint index of all their landmark beams (one CSR by
        cell, as after a merge) and its important subset."""
        state = self._state_with(tuple(landmarks))
        state.landmarks = list(landmarks)
        n_cells = len(state.dlm)
        parts = [K.landmark_entries(int(c), self.arrays, self.grid, state.dlm)
                 for c in self.cells(landmarks)] if landmarks else []
        pairs = np.concatenate([p for p, _ in parts]) if parts else np.zeros(0, np.int32)
        cells = np.concatenate([c for _, c in parts]) if parts else np.zeros(0, np.int64)
        state.ent_ptr, state.ent_pair = self._by_cell(pairs, cells, n_cells)
        state.rec_ptr, state.rec_pair = empty_index(n_cells)[2:]
        reach = np.zeros(self.n_pairs)  # one scratch row for every landmark
        important = np.concatenate([self._important(state, p, c, reach) for p, c in parts] or
                                   [np.zeros(0, np.bool_)])
        state.imp_ptr, state.imp_pair = self._by_cell(pairs[important], cells[important],
                                                      n_cells)
        state.irec_ptr = state.rec_ptr.copy()
        state.irec_pair = state.rec_pair.copy()
        return state

    @staticmethod
    def _by_cell(pairs: np.ndarray, cells: np.ndarray, n_cells: int):
        """``(ptr, pairs)``: entries as one CSR by cell (stable within a cell)."""
        ptr, srt = K.counting_sort(np.ascontiguousarray(cells, dtype=np.int64), n_cells)
        return ptr, pairs[srt].astype(np.int32)

    def _important(self, state: _State, pairs: np.ndarray, cells: np.ndarray,
                   reach: np.ndarray | None = None) -> np.ndarray:
        """Which entries of one landmark's beams (``landmark_entries``) are *important*: those
        of the pairs that could reach :data:`IMPORTANT_THRESHOLD` if all their beams of this
        landmark scored ``d = 0`` at once, ``rel[p] + sum pen_l[c] >= log(threshold)``.

        Per pair and landmark, not per entry: the beams of one landmark that a row sees end
        next to each other when replayed, so one candidate near them raises them together,
        and a pair far below the threshold through each beam alone can come near the row's
        maximum through all of them (on Intel, a per-entry rule left ``ub2`` loose for about
        150 candidates per step after 75 picks, this rule for 1 or 2). ``reach``: a float
        per pair, zero on entry and on return (a scratch row; default: a new one).
        """
        # per pair of these entries, summed in a scratch row that is zero between calls (not
        # a bincount over every pair, nor a sort of the entries: a large map has tens of
        # millions of pairs and a commit hundreds of thousands of entries)
        return K.important_entries(np.ascontiguousarray(pairs, dtype=np.int32),
                                   np.ascontiguousarray(cells, dtype=np.int64), state.rel,
                                   state.pen_l, math.log(IMPORTANT_THRESHOLD),
                                   np.zeros(self.n_pairs) if reach is None else reach)

    def scratch(self, slots: int) -> K.Scratch:
        """Scratch arrays of the candidate kernels: per slot two floats and a flag per pair,
        a float and two flags per row, all zero between calls."""
        return K.Scratch(np.zeros((slots, self.n_pairs)),
                         np.zeros((slots, self.n_pairs), np.int8),
                         np.zeros((slots, self.n_pairs)), np.zeros((slots, self.n_states)),
                         np.zeros((slots, self.n_states), np.bool_),
                         np.zeros((slots, self.n_states), np.bool_))

    def commit(self, state: _State, site: int, scratch: K.Scratch,
               live: K.LivePairs | None = None) -> np.ndarray:
        """Add a landmark to a session state: pair values, field, row sums, endpoint index;
        returns the rows whose pairs or sums changed (ascending).

        The pairs' ``rel`` are updated by the same deltas a candidate evaluation computes
        (:func:`~lmplace.uniqueness._kernels.commit_deltas`), then the changed rows' sums are
        recomputed from them; the new landmark beams' endpoints form a new layer of the index,
        and those of them that are important (:meth:`_important`, with the values after the
        commit) a new layer of the important index; both are merged every
        :data:`MERGE_LAYERS` commits (:func:`_merge_recent`). ``live`` (a session's live
        pairs, :data:`LIVE_THRESHOLD`) is brought up to date for the changed rows in the same
        pass as their sums.
        """
        cell = int(self.cells(site))
        slot = 0  # the commit runs in the calling thread: the first slot's scratch
        rows = K.commit_deltas(cell, self.arrays, self.params, self.grid, state.dyn(),
                               scratch.acc[slot], scratch.mark[slot], scratch.fac[slot],
                               scratch.rmark[slot])
        self._disc_update(state, cell)
        state.is_lm[cell] = True
        state.landmarks.append(int(site))
        rows = np.union1d(rows, self.rows_hitting(cell)).astype(np.int64)
        if live is None:
            K.row_sums(rows, self.arrays, self.params, state.is_lm, state.erel, state.S,
                       state.C)
        else:
            K.row_sums_live(rows, self.arrays, self.params, state.is_lm, state.erel, state.S,
                            state.C, LIVE_THRESHOLD, *live)
        self._update_log_un(state, rows)
        # endpoint index: the new landmark beams form a layer (CSR by cell)
        new_pairs, new_cells = K.landmark_entries(cell, self.arrays, self.grid, state.dlm)
        n_cells = len(state.dlm)
        important = self._important(state, new_pairs, new_cells, scratch.acc[slot])
        for pairs, cells, ptr_name, pair_name in (
                (new_pairs, new_cells, "rec_ptr", "rec_pair"),
                (new_pairs[important], new_cells[important], "irec_ptr", "irec_pair")):
            layer, sorted_pairs = self._by_cell(pairs, cells, n_cells)
            old_pairs = getattr(state, pair_name)
            setattr(state, ptr_name,
                    np.vstack([getattr(state, ptr_name), layer + len(old_pairs)]))
            setattr(state, pair_name, _appended(old_pairs, sorted_pairs))
        if len(state.rec_ptr) >= MERGE_LAYERS:
            for names in (("ent_ptr", "ent_pair", "rec_ptr", "rec_pair"),
                          ("imp_ptr", "imp_pair", "irec_ptr", "irec_pair")):
                _merge_recent(state, *names)
        return rows

    def _state_lookup(self) -> tuple[np.ndarray, np.ndarray]:
        """``(keys, states)``: ``base * n_theta + heading`` of every state, sorted, and the
        states in that order, for :func:`~lmplace.uniqueness._kernels.pairs_ending_at`
        (empty when two states share a cell and heading: the kernel then scans pairs)."""
        if self._lookup is None:
            st = self.arrays
            keys = st.base * st.delta.shape[1] + st.heading
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            if np.any(keys[1:] == keys[:-1]):
                keys, order = keys[:0], order[:0]
            self._lookup = (np.ascontiguousarray(keys), order.astype(np.int64))
        return self._lookup

    def uncommit(self, state: _State, site: int, scratch: K.Scratch) -> None:
        """Take a landmark out of a session state, undoing only what it changed.

        With ``l`` at cell ``c_l`` (docs/design.md, section 4): the rows hitting ``c_l`` lose
        its landmark beams (scored against the obstacles again; a row left without landmark
        beams gets its landmark-free values back exactly), the landmark field is raised in the
        disc of radius ``d_max`` around ``c_l`` where ``l`` was the nearest (to the nearest
        remaining landmark), the pairs whose landmark beams end in those cells are re-scored by
        the change of ``pen_l`` (the endpoint index; for ``c_l`` itself, which the index leaves
        out while it holds a landmark,
        :func:`~lmplace.uniqueness._kernels.pairs_ending_at`), and the changed rows' sums and
        ``log U_n`` are recomputed. The endpoint index is merged into one CSR without the
        entries of the rows hitting ``c_l`` and with those of their remaining landmark beams
        and of ``c_l``; the important index likewise. Equal to :meth:`_rebuilt` of the
        remaining landmarks up to rounding (the tests check it). Sites are their own cells
        (``site_cells`` of every map), so no other landmark shares ``c_l``. ``scratch`` as in
        :meth:`commit` (its first per-pair flags mark the pairs of the rows hitting ``c_l``).
        """
        remaining = [s for s in state.landmarks if s != site]
        cell = int(self.cells(site))
        others = np.ascontiguousarray(self.cells(remaining), dtype=np.int64).reshape(-1)
        st, base = self.arrays, self._base
        pen_old, raised = self._raise_field(state, cell, others)
        state.landmarks = remaining
        # the rows hitting l, then the pairs with landmark-beam endpoints in raised cells
        rows = self.rows_hitting(cell).astype(np.int64)
        hitting = np.zeros(self.n_states, dtype=np.bool_)
        hitting[rows] = True
        add_pairs, add_cells, free = K.removal_rows(cell, rows, st, self.grid, state.is_lm,
                                                    pen_old, state.pen_l, state.dlm,
                                                    base.rel, base.erel, state.rel,
                                                    state.erel)
        keys, key_states = self._state_lookup()
        at_cell = K.pairs_ending_at(cell, others, st, self.grid, keys, key_states, hitting)
        skip_pair = scratch.mark[0]  # per-pair flags, all zero between calls
        ranges = [slice(st.row_ptr[x], st.row_ptr[x + 1]) for x in rows]
        try:
            for r in ranges:
                skip_pair[r] = 1
            others_raised = raised[raised != cell]
            touched = K.raise_field(
                others_raised, pen_old[others_raised] - state.pen_l[others_raised],
                state.ent_ptr, state.ent_pair, state.rec_ptr, state.rec_pair, st.pair_row,
                skip_pair, at_cell, float(pen_old[cell] - state.pen_l[cell]), state.rel,
                state.erel)
            # the endpoint index (and its important subset) in one CSR without the rows
            # hitting l, with the entries of their remaining landmark beams and of c_l
            new_pairs = np.concatenate([add_pairs, at_cell.astype(np.int32)])
            new_cells = np.concatenate([add_cells, np.full(len(at_cell), cell, np.int64)])
            self._reindex_removal(state, cell, new_pairs, new_cells, skip_pair,
                                  scratch.acc[0])
        finally:
            for r in ranges:
                skip_pair[r] = 0
        # row sums: the freed rows get the landmark-free ones back, the others are summed
        back = rows[free]
        state.S[back], state.C[back] = base.S[back], base.C[back]
        state.log_un[back] = base.log_un[back]
        changed = np.union1d(rows[~free], touched).astype(np.int64)
        K.row_sums_serial(changed, st, self.params, state.is_lm, state.erel, state.S, state.C)
        self._update_log_un(state, changed)

    def _raise_field(self, state: _State, cell: int, others: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The landmark field without the landmark at ``cell``: raised where it was the
        nearest (to the nearest of the ``others`` within reach). Returns ``(pen_l before,
        the raised cells)``."""
        cols = self.grid.cols_padded
        lr, lc = divmod(cell, cols)
        disc, nd = self._disc_cells(cell)
        raised = disc[state.dlm[disc] == nd]
        pen_old = state.pen_l.copy()
        state.is_lm[cell] = False
        state.dlm[raised] = np.inf
        state.pen_l[raised] = self.params.pen_l_off
        reach = 2 * int(math.ceil(self.params.max_dist / self.grid.resolution_m))
        orow, ocol = np.divmod(others, cols)
        for c in others[(np.abs(orow - lr) <= reach) & (np.abs(ocol - lc) <= reach)]:
            self._disc_update(state, int(c))
        return pen_old, raised

    def _reindex_removal(self, state: _State, cell: int, new_pairs: np.ndarray,
                         new_cells: np.ndarray, skip_pair: np.ndarray,
                         reach: np.ndarray | None = None) -> None:
        """The endpoint index and its important subset, each merged into one CSR without the
        entries of the pairs flagged in ``skip_pair`` (the rows hitting the removed landmark)
        and of ``cell``, with the entries ``new_pairs``/``new_cells`` (the per-pair rule of
        :meth:`_important` over these entries: any subset is a valid bound; ``reach`` its
        scratch)."""
        important = self._important(state, new_pairs, new_cells, reach)
        n_cells = len(state.dlm)
        empty_ptr = np.zeros((0, n_cells + 1), dtype=np.int64)
        for sel, ptr_name, pair_name, rec_ptr_name, rec_pair_name in (
                (slice(None), "ent_ptr", "ent_pair", "rec_ptr", "rec_pair"),
                (important, "imp_ptr", "imp_pair", "irec_ptr", "irec_pair")):
            add_ptr, add_sorted = self._by_cell(new_pairs[sel], new_cells[sel], n_cells)
            ptr, merged = K.merge_removal(
                getattr(state, ptr_name), getattr(state, pair_name),
                getattr(state, rec_ptr_name), getattr(state, rec_pair_name), state.dlm,
                skip_pair, cell, add_ptr, add_sorted)
            setattr(state, ptr_name, ptr)
            setattr(state, pair_name, merged)
            setattr(state, rec_ptr_name, empty_ptr)
            setattr(state, rec_pair_name, np.zeros(0, dtype=np.int32))

    def result_of(self, state: _State, seconds: float = 0.0) -> UniquenessResult:
        log_u = -state.C - np.log(state.S)
        return UniquenessResult(log_u, state.log_un.copy(), tuple(state.landmarks), self.name,
                                seconds, self.problem.normalization, dict(self.info))

    # -- public ---------------------------------------------------------------------------
    def evaluate(self, landmark_ids: Iterable[int] = ()) -> UniquenessResult:
        """Uniqueness of every state with landmarks at ``landmark_ids``."""
        start = time.perf_counter()
        landmarks = self.problem.check_landmarks(landmark_ids)
        # no landmarks: the landmark-free state itself (it is never changed; copying its
        # per-pair arrays would cost more than the evaluation on a large map)
        state = self._state_with(landmarks) if landmarks else self._base
        return self.result_of(state, time.perf_counter() - start)

    def session(self, landmark_ids: Iterable[int] = ()) -> FastSession:
        """An incremental session starting from ``landmark_ids``."""
        return FastSession(self, landmark_ids)


class FastSession(Session):
    """Incremental uniqueness for greedy placement on a :class:`FastEngine`.

    Attributes
    ----------
    last_evaluated : int
        Candidates evaluated by the last :meth:`best_candidate` (the others were skipped by
        their upper bound).
    last_bounded : tuple of int
        Candidates for which the last :meth:`best_candidate` computed each bound of
        :attr:`bound_modes` (the others were ruled out before, or had every per-row value of
        that bound stored and still valid, :attr:`reuse_bounds`).
    """

    #: Most scratch slots (= parallel workers) of the candidate kernels.
    max_slots = 16
    #: Upper bounds applied after ``ub0``, in order (effect-(b) modes of
    #: :func:`~lmplace.uniqueness._kernels.candidate_values`): ``ub2``, the value with only
    #: the important entries of effect (b).
    bound_modes: tuple[int, ...] = (K.B_NONE, K.B_IMPORTANT)
    #: The bounds visit only the live pairs of the rows hitting a candidate
    #: (:data:`LIVE_THRESHOLD`); False visits every pair (the tests compare both).
    live_bounds = True
    #: Keep the per-row values of the bounds between steps and reuse those a commit cannot
    #: have changed (:func:`~lmplace.uniqueness._kernels.candidate_bounds`); False computes
    #: every bound afresh (the tests compare both).
    reuse_bounds = True

    def __init__(self, engine: FastEngine, landmark_ids: Iterable[int] = ()):
        super().__init__(engine.problem)
        self.engine = engine
        self._state = engine.landmark_free()
        cand_cells = engine.cells(self._cand_ids)
        self._cand_cells = np.ascontiguousarray(cand_cells, dtype=np.int64)
        self._scratch = None
        self.last_evaluated = 0
        self.last_bounded: tuple[int, ...] = ()
        self._hint = None  # gains of the candidates the last step evaluated exactly
        self._live = None  # live pairs of the bounds (_live_pairs), built on first use
        self._bounds = None  # per-row bound values kept between steps (_bound_store)
        self._commits = 0  # commits since the session started (the bound store's clock)
        for s in engine.problem.check_landmarks(landmark_ids):
            engine.commit(self._state, s, self._slots())

    @property
    def u_n(self) -> np.ndarray:
        return np.exp(self._state.log_un)

    @property
    def log_un(self) -> np.ndarray:
        return self._state.log_un.copy()

    @property
    def landmark_ids(self) -> tuple[int, ...]:
        return tuple(self._state.landmarks)

    def result(self) -> UniquenessResult:
        """The current state as a :class:`UniquenessResult`."""
        return self.engine.result_of(self._state)

    def row_pairs(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """Surviving pairs of state ``row`` (read-only copies, the self pair included): the
        states ``x~`` and their current relative log-likelihoods ``rel``, so that
        ``exp(rel) / sum(exp(rel))`` is the posterior ``p(x~ | z^{x*}, m)`` (the explorer's
        "confused with" view)."""
        ptr = self.engine.arrays.row_ptr
        lo, hi = int(ptr[row]), int(ptr[row + 1])
        return self.engine.pair_states(row), self._state.rel[lo:hi].copy()

    # -- candidate evaluation ---------------------------------------------------------------
    def _remaining(self) -> np.ndarray:
        placed = np.isin(self._cand_ids, np.asarray(self._state.landmarks, dtype=np.int64))
        return np.flatnonzero(~placed)

    def _order_rows(self, w: np.ndarray) -> np.ndarray:
        """Rows with ``w > 0`` by current ``U_n`` ascending (for the min objective)."""
        rows = np.flatnonzero(w > 0)
        return rows[np.argsort(self._state.log_un[rows], kind="stable")].astype(np.int64)

    def _slots(self) -> K.Scratch:
        """Scratch arrays of the candidate kernels (:meth:`FastEngine.scratch`), one slot per
        parallel worker."""
        if self._scratch is None:
            k = max(1, min(self.max_slots, numba.get_num_threads()))
            self._scratch = self.engine.scratch(k)
        return self._scratch

    def _values(self, idx: np.ndarray, objective: Objective, w: np.ndarray | None,
                reduction: str | None) -> np.ndarray:
        e = self.engine
        sites = self._cand_cells[idx]
        dyn = self._state.dyn()
        weights = np.ones(e.n_states) if w is None else w
        if reduction in ("mean", "min"):
            mode_min = reduction == "min"
            order = self._order_rows(weights) if mode_min else np.zeros(0, np.int64)
            out = K.candidate_values(sites, e.arrays, e.params, e.grid, dyn, weights, mode_min,
                                     order, K.B_FULL, K.NO_LIVE, K.NO_STORE, *self._slots())
            if mode_min:
                return out
            return objective(self.u_n, w) + out / weights.sum()
        out = np.empty(len(idx))
        u0 = self.u_n
        for i, c in enumerate(sites):
            rows, vals = K.candidate_effect(int(c), e.arrays, e.params, e.grid, dyn)
            u = u0.copy()
            u[rows] = np.exp(vals)
            # no reduction: the objective gets a context (docs/design.md, section 5)
            out[i] = objective_value(objective, u, w, engine=e, landmark_ids=(
                *self._state.landmarks, int(self._cand_ids[idx[i]])))
        return out

    def _min_keys(self, idx: np.ndarray, w: np.ndarray | None) -> np.ndarray:
        """:func:`~lmplace.uniqueness.result.min_tie_keys` ``(len(idx), 3)`` of candidates."""
        e = self.engine
        weights = np.ones(e.n_states) if w is None else w
        keys = K.candidate_min_keys(self._cand_cells[idx], e.arrays, e.params, e.grid,
                                    self._state.dyn(), weights, self._order_rows(weights),
                                    MIN_COUNT_RTOL, *self._slots())
        keys[:, 2] = np.dot(weights, self.u_n) / weights.sum() + keys[:, 2] / weights.sum()
        return keys

    def candidate_min_keys(self, weights=None) -> np.ndarray:
        w = check_weights(weights, self.engine.n_states)
        out = np.full((len(self._cand_ids), 3), np.nan)
        idx = self._remaining()
        if len(idx):
            out[idx] = self._min_keys(idx, w)
        return out

    def candidate_values(self, objective: Objective, weights=None) -> np.ndarray:
        """Objective after adding each candidate (NaN for placed ones), every one evaluated."""
        w = check_weights(weights, self.engine.n_states)
        out = np.full(len(self._cand_ids), np.nan)
        idx = self._remaining()
        if len(idx):
            out[idx] = self._values(idx, objective, w, getattr(objective, "reduction", None))
        return out

    def values_of(self, site_ids, objective: Objective, weights=None) -> np.ndarray:
        """Objective after adding each of ``site_ids`` (candidates; NaN for placed ones or
        non-candidates): :meth:`candidate_values` of those candidates only (what a tie-break
        among a few candidates needs)."""
        w = check_weights(weights, self.engine.n_states)
        site_ids = np.asarray(site_ids, dtype=np.int64).reshape(-1)
        pos = np.searchsorted(self._cand_ids, site_ids)
        pos = np.minimum(pos, max(len(self._cand_ids) - 1, 0))
        ok = (len(self._cand_ids) > 0) & (self._cand_ids[pos] == site_ids) if len(site_ids) \
            else np.zeros(0, bool)
        ok &= ~np.isin(site_ids, np.asarray(self._state.landmarks, dtype=np.int64))
        out = np.full(len(site_ids), np.nan)
        if ok.any():
            out[ok] = self._values(pos[ok], objective, w, getattr(objective, "reduction", None))
        return out

    def best_candidate(self, objective: Objective, weights=None) -> tuple[int | None, float]:
        """Argmax over candidates (ties: lowest id), skipping candidates by exact bounds.

        The top of ``ub0`` and the best candidates of the previous step are evaluated exactly
        first, for a good first best value. Upper bounds prune the other exact evaluations:
        ``ub0``
        (:func:`~lmplace.uniqueness._kernels.candidate_bounds`, a pass over the inverted index)
        for every candidate, then the bounds of :attr:`bound_modes` (default ``ub2``: the
        candidate's value with effect (a) and only the important entries of effect (b)) where
        the previous bound can reach the best value, and the exact value, in decreasing order
        of the last bound, only while it can still reach the best value found. A candidate is
        skipped only when a bound is below the best value minus the tie tolerance, so it can
        neither win nor tie: the result is the argmax of :meth:`candidate_values`
        (:class:`_GreedyStep`).
        """
        reduction = getattr(objective, "reduction", None)
        w = check_weights(weights, self.engine.n_states)
        idx = self._remaining()
        self.last_evaluated = 0
        if len(idx) == 0:
            return None, float("nan")
        if reduction not in ("mean", "min"):
            self.last_evaluated = len(idx)
            return argmax_lowest_id(self.candidate_values(objective, weights), self._cand_ids)
        return _GreedyStep(self, objective, w, reduction == "min").run(idx)

    def add(self, site_id: int) -> None:
        s = self._check_new(site_id)
        changed = self.engine.commit(self._state, s, self._slots(), self._live)  # live too
        self._commits += 1
        if self._bounds is not None:
            cell = int(self.engine.cells(s))
            self._bounds.committed(self.engine.rows_hitting(cell), self._near(cell),
                                   self._commits, changed)

    def _near(self, cell: int) -> np.ndarray:
        """Candidates within ``2 d_max`` (plus a cell) of padded cell ``cell``: those whose
        effect (b) reads landmark-field cells a landmark at ``cell`` changes."""
        e = self.engine
        cols = e.grid.cols_padded
        dr = self._cand_cells // cols - cell // cols
        dc = self._cand_cells % cols - cell % cols
        reach = 2.0 * e.params.max_dist / e.raster.resolution_m + 1.0
        return np.flatnonzero(dr * dr + dc * dc <= reach * reach)

    def _bound_store(self) -> BoundStore:
        """The per-row bound values kept between steps (:mod:`lmplace.uniqueness._bound_store`),
        made on first use."""
        if self._bounds is None:
            e = self.engine
            self._bounds = BoundStore(len(e.arrays.inv_row), len(self._cand_ids), e.n_states,
                                      len(self._slots().acc))
        return self._bounds

    def _live_pairs(self) -> K.LivePairs:
        """``(live_pair, n_live, dead)`` of every row (:func:`~lmplace.uniqueness._kernels.
        live_rows`, :data:`LIVE_THRESHOLD`), kept up to date by :meth:`add`."""
        if self._live is None:
            e = self.engine
            self._live = K.LivePairs(np.empty(e.n_pairs, np.int32),
                                     np.empty(e.n_states, np.int64), np.empty(e.n_states))
            self._live_update(np.arange(e.n_states, dtype=np.int64))
        return self._live

    def _live_update(self, rows: np.ndarray) -> None:
        K.live_rows(rows, self.engine.arrays.row_ptr, self.engine.arrays.selfp, self._state.erel,
                    LIVE_THRESHOLD, *self._live)

    def _invalidate_candidate_cache(self) -> None:
        """Forget what the greedy step keeps between steps (the live pairs, the stored
        bounds): call after any change of the state that is not :meth:`add` (e.g.
        :meth:`remove`)."""
        self._live = None
        self._bounds = None

    def remove(self, site_id: int) -> None:
        """Take away a landmark, undoing only what it changed (:meth:`FastEngine.uncommit`:
        the rows hitting it, the pairs whose landmark beams end where it was the nearest
        landmark, the endpoint index), equal to a fresh session of the remaining landmarks up
        to rounding."""
        s = self._check_placed(site_id)
        self.engine.uncommit(self._state, s, self._slots())
        self._invalidate_candidate_cache()


class _GreedyStep:
    """One :meth:`FastSession.best_candidate` for a ``mean`` or ``min`` objective.

    The step keeps the best exact value found so far (:attr:`best`) and every exact
    evaluation; :meth:`run` evaluates the most promising candidates first (:meth:`first`),
    prunes the others by upper bounds (:meth:`tighter_bounds`), evaluates exactly those whose
    bound can still reach the best value (:meth:`remaining_exact`) and picks the argmax.
    """

    def __init__(self, session: FastSession, objective: Objective, w: np.ndarray | None,
                 mode_min: bool):
        e = session.engine
        self.session, self.engine, self.w, self.mode_min = session, e, w, mode_min
        self.weights = np.ones(e.n_states) if w is None else w
        self.order = session._order_rows(self.weights) if mode_min else np.zeros(0, np.int64)
        self.dyn = session._state.dyn()
        self.base = 0.0 if mode_min else objective(session.u_n, w)
        self.wsum = self.weights.sum()
        self.kept = session._bound_store() if e.exact_self and session.reuse_bounds else None
        self.scratch = session._slots()
        self.best = -np.inf
        self.ev_ids: list[np.ndarray] = []
        self.ev_vals: list[np.ndarray] = []
        self.ev_keys: list[np.ndarray] = []

    def value(self, raw: np.ndarray) -> np.ndarray:
        """The objective from a kernel's raw output (as :meth:`FastSession._values`)."""
        return raw if self.mode_min else self.base + raw / self.wsum

    def below(self, bound):
        """Bounds that can neither win nor tie with the best value."""
        return bound < self.best - TIE_TOL * max(1.0, abs(self.best))

    def _values(self, take: np.ndarray, mode: int, live: K.LivePairs,
                store: K.RowRecords) -> np.ndarray:
        """Raw :func:`~lmplace.uniqueness._kernels.candidate_values` of candidates ``take``."""
        e = self.engine
        with _one_thread(len(take) == 1):
            return K.candidate_values(self.session._cand_cells[take], e.arrays, e.params,
                                      e.grid, self.dyn, self.weights, self.mode_min, self.order,
                                      mode, live, store, *self.scratch)

    def kept_bounds(self, take: np.ndarray):
        """``(ub0, fresh, inside)``: ``ub0`` tightened by the kept per-row values still valid
        (:func:`~lmplace.uniqueness._kernels.candidate_bounds`)."""
        e, kept = self.engine, self.kept
        cache = K.NO_CACHE if kept is None else kept.cache(take)
        with _one_thread(len(take) <= SERIAL_CANDIDATES):
            ub, fresh, inside = K.candidate_bounds(self.session._cand_cells[take], e.arrays,
                                                   e.params, e.grid, self.dyn, self.weights,
                                                   self.mode_min, self.order, e.exact_self,
                                                   cache)
        return self.value(ub), fresh, self.value(inside)

    def evaluate(self, take: np.ndarray, mode: int, live: K.LivePairs) -> np.ndarray:
        """The candidates' values (or bounds, ``mode``), keeping what the store keeps."""
        kept, commits = self.kept, self.session._commits
        if kept is None or self.mode_min and mode != K.B_NONE:
            return self.value(self._values(take, mode, live, K.NO_STORE))
        if mode == K.B_NONE:
            raw = self._values(take, mode, live, kept.level_one())
            kept.computed_level_one(take, commits)
            return self.value(raw)
        raw = np.empty(len(take))
        step = kept.chunk()
        for a in range(0, len(take), step):
            part = take[a:a + step]
            store = kept.recording(len(part))
            raw[a:a + step] = self._values(part, mode, live, store)
            kept.keep(part, store, commits)
        return self.value(raw)

    def exact(self, take: np.ndarray) -> None:
        """Evaluate ``take`` exactly (with the tie keys of the min-u rule for ``min``)."""
        if self.mode_min:
            keys = self.session._min_keys(take, self.w)
            self.ev_keys.append(keys)
            vals = keys[:, 0]
        else:
            vals = self.evaluate(take, K.B_FULL, K.NO_LIVE)
        self.ev_ids.append(take)
        self.ev_vals.append(vals)
        self.best = max(self.best, float(np.max(vals)))

    def first(self, idx: np.ndarray, chunk: int) -> np.ndarray:
        """1. The most promising candidates exactly, for a first best value: the top of
        ``ub0`` and the best gains of the previous step (a heuristic: the order of the exact
        evaluations only affects how many there are, never the result)."""
        session = self.session
        first = idx[:chunk]
        hint_all = session._hint
        if hint_all is not None and len(hint_all) == len(session._cand_ids):
            top = idx[np.argsort(-hint_all[idx], kind="stable")[:chunk]]
            first = np.union1d(first, top[np.isfinite(hint_all[top])])
        self.exact(first)
        return first

    def tighter_bounds(self, rest, ub, fresh) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """2. The bounds of :attr:`FastSession.bound_modes` for the candidates the previous
        ones do not rule out; returns the survivors by decreasing bound and the counts."""
        counts = []
        session, kept = self.session, self.kept
        live = session._live_pairs() if session.live_bounds else K.NO_LIVE
        kb = ub  # the kept bounds (the caller's are those of ``rest``)
        for mode in session.bound_modes:
            if not len(rest):
                break
            # a bound whose kept values are all valid is the kept bound already; for the
            # mean with kept values, ub2 is the kept bound of the rows hitting the
            # candidate plus its outside part (B_OUTSIDE, recorded)
            need = np.flatnonzero(~fresh[:, 0 if mode == K.B_NONE else 1])
            counts.append(len(need))
            computed = np.full(len(rest), np.inf)
            if len(need):
                if mode == K.B_IMPORTANT and kept is not None and not self.mode_min:
                    _, _, inside = self.kept_bounds(rest[need])  # before the record changes
                    computed[need] = (inside + self.evaluate(rest[need], K.B_OUTSIDE, live)
                                      - self.base)
                else:
                    computed[need] = self.evaluate(rest[need], mode, live)
            if kept is not None:
                # only the candidates just evaluated have new kept values: the others'
                # kept bounds are those of the last call (the state is the step's)
                if len(need):
                    kb, fresh = kb.copy(), fresh.copy()
                    kb[need], fresh[need], _ = self.kept_bounds(rest[need])
                ub = kb
            ub = np.minimum(ub, computed)
            keep = ~self.below(ub)
            rest, ub, fresh, kb = rest[keep], ub[keep], fresh[keep], kb[keep]
        srt = np.lexsort((session._cand_ids[rest], -ub))
        return rest[srt], ub[srt], counts

    def remaining_exact(self, rest: np.ndarray, ub: np.ndarray, chunk: int) -> None:
        """3. Every candidate whose bound reaches the best value, in chunks that double
        while the bounds keep reaching it (near-ties: one parallel call, not hundreds)."""
        pos = 0
        while pos < len(rest) and not self.below(ub[pos]):
            n_take = max(1, int(np.sum(~self.below(ub[pos:pos + chunk]))))  # ub descending
            take = rest[pos:pos + n_take]
            pos += len(take)
            self.exact(take)
            chunk *= 2

    def run(self, idx: np.ndarray) -> tuple[int | None, float]:
        """The step over the remaining candidate indices ``idx``: ``(site_id, value)``."""
        session = self.session
        ids = session._cand_ids
        ub0, fresh, _ = self.kept_bounds(idx)
        srt = np.lexsort((ids[idx], -ub0))
        idx, ub0, fresh = idx[srt], ub0[srt], fresh[srt]
        # the first exact evaluations: one per slot where the kept bounds are tight (one
        # per list and then one at a time was tried: fewer exact evaluations, but a weaker
        # first best value left up to 700 candidates to the bounds, docs/uniqueness.md)
        chunk = len(self.scratch.acc) * (1 if self.kept is not None else 4)
        first = self.first(idx, chunk)
        keep = ~np.isin(idx, first) & ~self.below(ub0)
        rest, ub, counts = idx[keep], ub0[keep], []
        if self.engine.exact_self:
            rest, ub, counts = self.tighter_bounds(rest, ub, fresh[keep])
        self.remaining_exact(rest, ub, chunk)
        ev = np.concatenate(self.ev_ids)
        vals = np.concatenate(self.ev_vals)
        session.last_evaluated = len(ev)
        session.last_bounded = tuple(counts)
        session._hint = np.full(len(ids), -np.inf)
        session._hint[ev] = vals - self.base
        if self.mode_min:
            return argmax_min_ties(np.concatenate(self.ev_keys), ids[ev])
        return argmax_lowest_id(vals, ids[ev])
