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
   rows' sums, and adds the new landmark beams' endpoints to the index as a layer (merged into
   the main index every :data:`MERGE_LAYERS` commits). The entries of the layer whose pair
   could reach :data:`IMPORTANT_THRESHOLD` through all its beams of this landmark at once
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

import math
import time
from collections.abc import Callable, Iterable

import numba
import numpy as np

from lmplace.errors import InputError, ResourceError
from lmplace.interfaces import Objective, objective_value
from lmplace.sensing._kernels import beam_constant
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

__all__ = ["FastEngine", "FastSession", "pruning_bound"]

#: Peak bytes per surviving pair of building the engine and one evaluation, per screening:
#: tilde (4), rel (8), pair_row (4), erel (8) and the evaluated state's rel + erel (16); the
#: pair and 2x2-block screenings also hold their per-call chunks while they are joined (12),
#: the sweep writes into the pair arrays in place. Checked against the measured peak in
#: ``benchmarks/bench_scale.py``.
PAIR_BYTES = {"sweep": 40, "tiles": 52, "pairs": 52}
#: More bytes per pair while a session runs: its state's rel + erel (16), its live pairs (4)
#: and, per scratch slot (parallel worker), the candidate kernels' two floats and a flag (17).
SESSION_PAIR_BYTES = 20
SLOT_PAIR_BYTES = 17
#: Commits whose new endpoint-index entries stay in separate layers before a merge.
MERGE_LAYERS = 8
#: Pair screening schemes of :class:`FastEngine` (all keep exactly the same pairs).
SCREENINGS = ("sweep", "tiles", "pairs")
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
    """Mutable per-landmark-set arrays (see :mod:`lmplace.uniqueness._kernels`, ``dyn``)."""

    __slots__ = ("landmarks", "is_lm", "dlm", "pen_l", "rel", "S", "C", "log_un", "ent_ptr",
                 "ent_pair", "rec_ptr", "rec_pair", "erel", "imp_ptr", "imp_pair", "irec_ptr",
                 "irec_pair")

    def copy(self) -> _State:
        new = _State()
        for name in self.__slots__:
            value = getattr(self, name, None)
            setattr(new, name, value.copy() if hasattr(value, "copy") else value)
        new.landmarks = list(self.landmarks)
        return new

    def dyn(self):
        return (self.is_lm, self.dlm, self.pen_l, self.rel, self.S, self.C, self.log_un,
                self.ent_ptr, self.ent_pair, self.rec_ptr, self.rec_pair, self.erel,
                self.imp_ptr, self.imp_pair, self.irec_ptr, self.irec_pair)


class FastEngine:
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
    screening : {"sweep", "tiles", "pairs"}
        ``sweep`` (default) screens tiles of 64 nearby states of one heading at once with
        vector arithmetic in ``float32`` (a conservative filter) and screens the pairs it
        keeps again exactly (:mod:`lmplace.uniqueness._screening`). ``tiles`` first bounds
        whole 2x2-cell blocks of states with one heading by the block minimum of the penalty
        and drops the block when even that bound is below ``log tau``; survivors are then
        screened pair by pair (the engine before the sweep, kept for the ratio in
        ``benchmarks/bench_scale.py``). ``pairs`` screens every pair (the check). All keep
        exactly the same pairs with bit-identical values.

    Attributes
    ----------
    n_pairs : int
        Surviving pairs.
    build_seconds : float
        Time of the ordering + screening + first evaluation.
    screening_seconds : float
        Time of the pair screening alone.
    """

    name = "fast"

    def __init__(self, problem: UniquenessProblem, *, tau: float = 1e-12,
                 progress: Callable[[int, int], None] | None = None, n_sample: int = 16,
                 screening: str = "sweep"):
        start = time.perf_counter()
        tau = float(tau)
        if not (0.0 < tau < 1.0):
            raise InputError(f"expected a number in (0, 1), got {tau}", field="tau")
        self.problem = problem
        self.tau = tau
        sensor = problem.sensor
        field = sensor.gaussian_field()  # the declared eq. 7-8 parameters, or None
        if field is None:
            raise InputError(f"the fast engine needs a Gaussian likelihood-field sensor, not "
                             f"{sensor.label!r}; use --engine reference", field="engine")
        grid = problem.map.distance_grid(working=True)
        if grid is None:
            raise InputError("the fast engine needs a map with distance rasters; use the "
                             "reference engine", field="engine")
        st, sc = problem.states, problem.scans
        m, k = len(st), sc.ranges.shape[1]
        r = grid.raster
        n_theta = st.n_theta
        pad_cells = (r.rows + 2 * (sensor.max_range_m / r.resolution_m + 4)) * (
            r.cols + 2 * (sensor.max_range_m / r.resolution_m + 4))
        limit = problem.memory_limit_bytes
        if screening not in SCREENINGS:
            raise InputError(f"expected one of {', '.join(map(repr, SCREENINGS))}, got "
                             f"{screening!r}", field="screening")
        pair_bytes = self._pair_bytes = PAIR_BYTES[screening]
        block = int(max(64, min(m, (8 << 20) // max(1, 4 * m))))
        # ranges, hits, valid beams, inverted index; offsets + screening order + the sweep's
        # offset ids; per row; per padded cell (8 arrays); the screening buffer (the 2x2 and
        # pair screenings) or the sweep's survivor masks and per-thread tables (a row per
        # cell offset within the maximum range)
        offsets_bound = math.pi * (sensor.max_range_m / r.resolution_m + 2) ** 2
        dense = (m * k * (8 + 8 + 2 + 16) + m * n_theta * k * (4 + 2 + 4) + m * 64
                 + pad_cells * 8 * 9
                 + (SweepScreening.mask_bytes(m, n_theta)
                    + SweepScreening.table_bytes(offsets_bound, numba.config.NUMBA_NUM_THREADS)
                    if screening == "sweep" else block * m * 12))
        check_memory(dense + m * pair_bytes, limit,
                     f"the fast engine's arrays ({m:,} states x {k} beams)")
        self.raster = r
        sr, sl, dmax = field.sigma_range_m, field.sigma_landmark_m, field.max_dist_m
        res = float(r.resolution_m)
        xy = np.ascontiguousarray(st.xy, dtype=np.float64)
        heading = np.ascontiguousarray(st.heading_index, dtype=np.int64)
        ranges = np.asarray(sc.ranges, dtype=np.float64)
        hit_sites = np.asarray(sc.hit_ids, dtype=np.int64)
        ok = (hit_sites >= 0) & np.isfinite(ranges)
        ranges = np.ascontiguousarray(np.where(ok, ranges, np.inf))
        longest = float(ranges[ok].max()) if ok.any() else 0.0
        border = int(math.ceil(max(longest, dmax) / res)) + 2
        rows_p, cols_p = r.rows + 2 * border, r.cols + 2 * border
        n_cells = rows_p * cols_p
        self._border, self._cols_p = border, cols_p
        geo = (float(r.origin_x_m), float(r.origin_y_m), math.cos(r.yaw_rad),
               math.sin(r.yaw_rad), bool(r.yaw_rad == 0.0), res, int(r.rows), int(r.cols),
               border, cols_p)
        self._geo = geo

        def padded(real_cells):
            rr, cc = np.divmod(np.asarray(real_cells, dtype=np.int64), r.cols)
            return (rr + border) * cols_p + cc + border

        self._padded = padded
        hit = np.zeros(hit_sites.shape, dtype=np.int64)  # padded cell 0 is border: never a lm
        hit[ok] = padded(problem.map.site_cells(hit_sites[ok]))
        # state cells; the integer offsets need states on cell centres
        srow, scol, sin_ = r.cell_of(xy)
        if not sin_.all():
            raise InputError("states must lie on the working raster", field="states")
        base = (srow + border) * cols_p + scol + border
        centre = r.centres(srow * r.cols + scol)
        on_centre = bool(np.all(np.abs(centre - xy) <= 1e-9 * max(1.0, res)))

        inv_r, inv_l = 1.0 / (2 * sr * sr), 1.0 / (2 * sl * sl)
        self.sigma_screen = max(sr, sl)
        inv_s = 1.0 / (2 * self.sigma_screen ** 2)
        real = np.zeros((rows_p, cols_p), dtype=np.bool_)
        real[border:border + r.rows, border:border + r.cols] = True
        real = real.ravel()
        d_obst = np.full((rows_p, cols_p), dmax)
        d_obst[border:border + r.rows, border:border + r.cols] = np.minimum(
            np.asarray(grid.obstacle_m, dtype=np.float64), dmax)
        d_obst = d_obst.ravel()
        pen_r = d_obst * d_obst * inv_r
        pen_s = d_obst * d_obst * inv_s
        # the model's own per-beam constants (the one eq. 7-8 lives in lmplace.sensing)
        c_r, c_l = beam_constant(sr), beam_constant(sl)
        self._inv_l = inv_l
        self._dmax = dmax
        ucos, usin = (np.ascontiguousarray(a) for a in problem.directions)

        # 1. cell offsets and beam order
        delta = K.cell_offsets(ranges, ucos, usin, math.cos(r.yaw_rad), math.sin(r.yaw_rad),
                               res, cols_p)
        if not on_centre:
            delta[:] = K.AMBIGUOUS
        self.n_ambiguous = int(np.sum(delta[np.broadcast_to(ok[:, None, :], delta.shape)]
                                      == K.AMBIGUOUS))
        nvalid = ok.sum(axis=1).astype(np.int64)
        validk = np.zeros((m, k), dtype=np.int16)
        vr, vk = np.nonzero(ok)
        validk[vr, np.arange(len(vr)) - np.repeat(np.cumsum(nvalid) - nvalid, nvalid)] = vk
        offsets = K.distinct_offsets(delta)
        order = K.beam_order(heading, base, delta, validk, nvalid, pen_s, int(n_sample),
                             *offsets)

        # 2. pair screening (see the class docstring)
        log_tau = math.log(tau)
        screen_start = time.perf_counter()
        if screening == "sweep":
            sweep = SweepScreening(heading, base, delta, order, nvalid, pen_s, n_theta, cols_p,
                                   log_tau, offsets)
            block = sweep.rows_per_call(m)
        elif screening == "tiles":
            tiles = K.state_blocks(heading, base, n_theta, cols_p)
            pen_min = K.block_min_penalty(pen_s, cols_p)
        if screening != "sweep":
            buf = np.empty((block, m), dtype=np.int32)
            buf_val = np.empty((block, m), dtype=np.float64)
        chunks, val_chunks, counts_all = [], [], np.zeros(m, dtype=np.int64)
        total = 0
        previous_chunk = numba.set_parallel_chunksize(8)  # rows differ in cost: balance
        try:
            for r0 in range(0, m, block):
                r1 = min(m, r0 + block)
                if screening == "sweep":
                    counts = sweep.screen(r0, r1)
                elif screening == "pairs":
                    counts = K.screen_block(r0, r1, heading, base, delta, order, nvalid,
                                            pen_s, log_tau, buf, buf_val)
                else:
                    counts = K.screen_tiles(r0, r1, base, delta, order, nvalid, pen_s,
                                            pen_min, log_tau, *tiles, buf, buf_val)
                counts_all[r0:r1] = counts
                total += int(counts.sum())
                projected = total / r1 * m
                if dense + total * pair_bytes > limit:
                    raise ResourceError(
                        f"the fast engine's surviving pairs need about "
                        f"{format_bytes(dense + projected * pair_bytes)} (projected from "
                        f"{r1:,} of {m:,} rows), more than the memory limit "
                        f"{format_bytes(limit)}; use a coarser working resolution, fewer "
                        "headings, fewer beams, a smaller max range or a larger tau")
                if screening != "sweep":  # the sweep writes into its output in place
                    kept_t, kept_v = K.compact_rows(buf, buf_val, counts)
                    chunks.append(kept_t)
                    val_chunks.append(kept_v)
                if progress is not None:
                    progress(r1, m)
        finally:
            numba.set_parallel_chunksize(previous_chunk)
        self.screening_seconds = time.perf_counter() - screen_start
        buf = buf_val = None
        row_ptr = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(counts_all, out=row_ptr[1:])
        if screening == "sweep":
            tilde, rel0, erel0, pair_row = sweep.pairs()
            del sweep
        else:
            tilde = np.concatenate(chunks) if chunks else np.zeros(0, np.int32)
            rel0 = np.concatenate(val_chunks) if val_chunks else np.zeros(0)
            del chunks, val_chunks
            pair_row = np.repeat(np.arange(m, dtype=np.int32), counts_all)
            erel0 = K.exp_of(rel0)
        # rows whose screening value is not their exact landmark-free rel
        if sl > sr:
            recompute = np.arange(m, dtype=np.int64)
        else:
            amb = (delta == K.AMBIGUOUS) & ok[:, None, :]
            recompute = np.flatnonzero(amb.any(axis=(1, 2))).astype(np.int64)
            del amb
        # position of the self pair x~ = x in each row (rows are sorted by x~)
        selfp = K.self_pairs(row_ptr, tilde)

        # inverted index: padded cell -> (row, beam) of ideal beams hitting it
        # (np.nonzero lists (row, beam) in order: a stable sort by cell keeps it in each cell)
        inv_ptr, srt = K.counting_sort(hit[vr, vk], n_cells)
        inv_row = vr[srt].astype(np.int64)
        inv_beam = vk[srt].astype(np.int64)

        # disc of radius d_max (cell offsets and centre distances, EDT arithmetic)
        rad = int(math.ceil(dmax / res))
        dr, dc = np.mgrid[-rad:rad + 1, -rad:rad + 1]
        dr, dc = dr.ravel(), dc.ravel()
        dist = np.sqrt((dr * res) ** 2 + (dc * res) ** 2)
        inside = dist < dmax
        self._disc = (dr[inside].astype(np.int64), dc[inside].astype(np.int64), dist[inside])

        self._st = (heading, base, delta, xy, ranges, ucos, usin, validk, nvalid, hit, row_ptr,
                    tilde, pair_row, selfp, inv_ptr, inv_row, inv_beam, *self._disc, pen_r,
                    real)
        self._real = real
        self._pen_r_off, self._pen_l_off = dmax * dmax * inv_r, dmax * dmax * inv_l
        self._c = (c_r, c_l)
        self.n_pairs = int(row_ptr[-1])
        self.n_states = m
        self._row_ptr = row_ptr
        self._pair_row = pair_row
        self._tilde = tilde
        self._inv = (inv_ptr, inv_row)
        self._selfp = selfp
        self._lookup = None  # states by (cell, heading), built at the first removal

        # 3. landmark-free state
        base = _State()
        base.landmarks = []
        base.is_lm = np.zeros(n_cells, dtype=np.bool_)
        base.dlm = np.full(n_cells, np.inf)
        base.pen_l = np.full(n_cells, self._pen_l_off)
        base.rel = rel0
        base.S = np.empty(m)
        base.C = np.empty(m)
        base.log_un = np.empty(m)
        base.ent_ptr = np.zeros(n_cells + 1, dtype=np.int64)
        base.ent_pair = np.zeros(0, dtype=np.int32)
        base.rec_ptr = np.zeros((0, n_cells + 1), dtype=np.int64)
        base.rec_pair = np.zeros(0, dtype=np.int32)
        base.imp_ptr = base.ent_ptr.copy()
        base.imp_pair = base.ent_pair.copy()
        base.irec_ptr = base.rec_ptr.copy()
        base.irec_pair = base.rec_pair.copy()
        self._bound_const = 0.0
        self._par = self._make_par()
        all_rows = np.arange(m, dtype=np.int64)
        base.C[:] = nvalid * c_r
        base.erel = erel0
        base.S[:] = np.add.reduceat(base.erel, row_ptr[:-1])  # every row holds its self pair
        K.row_values(recompute, self._st, self._par, geo, base.is_lm, base.pen_l, base.rel,
                     base.S, base.C)
        self.exact_self = bool(np.all(base.rel[selfp] == 0.0))
        self._bound_const = float(np.min(base.C + base.rel[selfp]))
        self._par = self._make_par()
        self._update_log_un(base, all_rows)
        K.exp_rows(recompute, row_ptr, base.rel, base.erel)  # the rows row_values changed
        self._base = base
        self._dense_bytes = dense
        self.build_seconds = time.perf_counter() - start
        self.info = {"pairs": self.n_pairs, "pairs_per_state": self.n_pairs / m, "tau": tau,
                     "build_seconds": self.build_seconds,
                     "screening_seconds": self.screening_seconds, "screening": screening,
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
            extra = BoundStore.estimate_bytes(len(self._inv[1]), len(self.problem.candidates),
                                              self.n_states, slots)
        return int(self._dense_bytes + self.n_pairs * per_pair + extra)

    # -- helpers --------------------------------------------------------------------------
    def _make_par(self):
        c_r, c_l = self._c
        return (self._pen_r_off, self._pen_l_off, c_r, c_l, self._inv_l, self._dmax,
                self.problem.normalization == "self", self._bound_const)

    @property
    def bound_constant(self) -> float:
        """``min_x log p(z^{x*} | x, ∅)``: the paper's normalizer (``"bound"``)."""
        return self._bound_const

    def _update_log_un(self, state: _State, rows: np.ndarray) -> None:
        selfp = self._selfp
        if self.problem.normalization == "self":
            state.log_un[rows] = state.rel[selfp[rows]] - np.log(state.S[rows])
        else:
            state.log_un[rows] = self._bound_const - state.C[rows] - np.log(state.S[rows])

    def _cells(self, site_ids) -> np.ndarray:
        """Padded cells of sites."""
        ids = np.asarray(site_ids, dtype=np.int64)
        real = np.asarray(self.problem.map.site_cells(ids.ravel()), dtype=np.int64)
        return self._padded(real).reshape(ids.shape)

    def _disc_update(self, state: _State, cell: int) -> tuple[np.ndarray, np.ndarray]:
        """Lower the landmark field around ``cell``; returns the cells that changed and their
        previous landmark distances."""
        cols = self._cols_p
        dr, dc, dist = self._disc
        lr, lc = divmod(int(cell), cols)
        cells = (lr + dr) * cols + lc + dc
        ok = self._real[cells]
        cells, nd = cells[ok], dist[ok]
        lower = nd < state.dlm[cells]
        cells, nd = cells[lower], nd[lower]
        old = state.dlm[cells]
        state.dlm[cells] = nd
        dd = np.minimum(nd, self._dmax)
        state.pen_l[cells] = dd * dd * self._inv_l
        return cells, old

    def _rows_hitting(self, cell: int) -> np.ndarray:
        inv_ptr, inv_row = self._inv
        return np.unique(inv_row[inv_ptr[cell]:inv_ptr[cell + 1]])

    def _state_with(self, landmarks: tuple[int, ...]) -> _State:
        """A fresh state with ``landmarks`` (no endpoint index; for :meth:`evaluate`)."""
        state = self._base.copy()
        if not landmarks:
            return state
        cells = self._cells(landmarks)
        for c in cells:
            self._disc_update(state, int(c))
        state.is_lm[cells] = True
        state.landmarks = list(landmarks)
        hit = self._st[9]
        rows = np.flatnonzero(state.is_lm[hit].any(axis=1)).astype(np.int64)
        K.row_values(rows, self._st, self._par, self._geo, state.is_lm, state.pen_l, state.rel,
                     state.S, state.C)
        self._update_log_un(state, rows)
        K.exp_rows(rows, self._row_ptr, state.rel, state.erel)  # the other rows keep base's
        return state

    def _rebuilt(self, landmarks: list[int]) -> _State:
        """A session state with ``landmarks`` (in this order) built at once (the slow, obvious
        counterpart of :meth:`_uncommit`, which the tests compare with it): the fresh state of
        :meth:`_state_with` plus the endpoint index of all their landmark beams (one CSR by
        cell, as after a merge) and its important subset."""
        state = self._state_with(tuple(landmarks))
        state.landmarks = list(landmarks)
        n_cells = len(state.dlm)
        parts = [K.landmark_entries(int(c), self._st, self._geo, state.dlm)
                 for c in self._cells(landmarks)] if landmarks else []
        pairs = np.concatenate([p for p, _ in parts]) if parts else np.zeros(0, np.int32)
        cells = np.concatenate([c for _, c in parts]) if parts else np.zeros(0, np.int64)
        state.ent_ptr, state.ent_pair = self._by_cell(pairs, cells, n_cells)
        state.rec_ptr = np.zeros((0, n_cells + 1), dtype=np.int64)
        state.rec_pair = np.zeros(0, dtype=np.int32)
        important = np.concatenate([self._important(state, p, c) for p, c in parts] or
                                   [np.zeros(0, np.bool_)])
        state.imp_ptr, state.imp_pair = self._by_cell(pairs[important], cells[important],
                                                      n_cells)
        state.irec_ptr = state.rec_ptr.copy()
        state.irec_pair = state.rec_pair.copy()
        return state

    @staticmethod
    def _by_cell(pairs: np.ndarray, cells: np.ndarray, n_cells: int):
        """``(ptr, pairs)``: entries as one CSR by cell (stable within a cell)."""
        srt = np.argsort(cells, kind="stable")
        ptr = np.zeros(n_cells + 1, dtype=np.int64)
        np.cumsum(np.bincount(cells, minlength=n_cells), out=ptr[1:])
        return ptr, pairs[srt].astype(np.int32)

    def _important(self, state: _State, pairs: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Which entries of one landmark's beams (``landmark_entries``) are *important*: those
        of the pairs that could reach :data:`IMPORTANT_THRESHOLD` if all their beams of this
        landmark scored ``d = 0`` at once, ``rel[p] + sum pen_l[c] >= log(threshold)``.

        Per pair and landmark, not per entry: the beams of one landmark that a row sees end
        next to each other when replayed, so one candidate near them raises them together,
        and a pair far below the threshold through each beam alone can come near the row's
        maximum through all of them (on Intel, a per-entry rule left ``ub2`` loose for about
        150 candidates per step after 75 picks, this rule for 1 or 2).
        """
        # per pair of these entries (not a bincount over every pair: a large map has tens
        # of millions of pairs and a commit a few thousand entries)
        uniq, which = np.unique(pairs, return_inverse=True)
        reach = np.bincount(which, weights=state.pen_l[cells], minlength=len(uniq))
        return state.rel[pairs] + reach[which] >= math.log(IMPORTANT_THRESHOLD)

    def _scratch(self, slots: int) -> tuple:
        """Scratch arrays of the candidate kernels: per slot two floats and a flag per pair,
        a float and a flag per row, all zero between calls."""
        return (np.zeros((slots, self.n_pairs)), np.zeros((slots, self.n_pairs), np.int8),
                np.zeros((slots, self.n_pairs)), np.zeros((slots, self.n_states)),
                np.zeros((slots, self.n_states), np.bool_))

    def _commit(self, state: _State, site: int, scratch: tuple) -> np.ndarray:
        """Add a landmark to a session state: pair values, field, row sums, endpoint index;
        returns the rows whose pairs or sums changed (ascending).

        The pairs' ``rel`` are updated by the same deltas a candidate evaluation computes
        (:func:`~lmplace.uniqueness._kernels.commit_deltas`), then the changed rows' sums are
        recomputed from them; the new landmark beams' endpoints form a new layer of the index,
        and those of them that are important (:meth:`_important`, with the values after the
        commit) a new layer of the important index; both are merged into their main CSR every
        :data:`MERGE_LAYERS` commits.
        """
        cell = int(self._cells([site])[0])
        acc, mark, fac, _, rmark = scratch
        rows = K.commit_deltas(cell, self._st, self._par, self._geo, state.dyn(), acc[0],
                               mark[0], fac[0], rmark[0])
        self._disc_update(state, cell)
        state.is_lm[cell] = True
        state.landmarks.append(int(site))
        rows = np.union1d(rows, self._rows_hitting(cell)).astype(np.int64)
        K.row_sums(rows, self._st, self._par, state.is_lm, state.erel, state.S, state.C)
        self._update_log_un(state, rows)
        # endpoint index: the new landmark beams form a layer (CSR by cell)
        new_pairs, new_cells = K.landmark_entries(cell, self._st, self._geo, state.dlm)
        n_cells = len(state.dlm)
        important = self._important(state, new_pairs, new_cells)
        for pairs, cells, ptr_name, pair_name in (
                (new_pairs, new_cells, "rec_ptr", "rec_pair"),
                (new_pairs[important], new_cells[important], "irec_ptr", "irec_pair")):
            layer, sorted_pairs = self._by_cell(pairs, cells, n_cells)
            old_pairs = getattr(state, pair_name)
            setattr(state, ptr_name,
                    np.vstack([getattr(state, ptr_name), layer + len(old_pairs)]))
            setattr(state, pair_name, np.concatenate([old_pairs, sorted_pairs]))
        if len(state.rec_ptr) >= MERGE_LAYERS:
            state.ent_ptr, state.ent_pair = K.merge_layers(state.ent_ptr, state.ent_pair,
                                                           state.rec_ptr, state.rec_pair,
                                                           state.dlm)
            state.rec_ptr = state.rec_ptr[:0].copy()
            state.rec_pair = state.rec_pair[:0].copy()
            state.imp_ptr, state.imp_pair = K.merge_layers(state.imp_ptr, state.imp_pair,
                                                           state.irec_ptr, state.irec_pair,
                                                           state.dlm)
            state.irec_ptr = state.irec_ptr[:0].copy()
            state.irec_pair = state.irec_pair[:0].copy()
        return rows

    def _state_lookup(self) -> tuple[np.ndarray, np.ndarray]:
        """``(keys, states)``: ``base * n_theta + heading`` of every state, sorted, and the
        states in that order, for :func:`~lmplace.uniqueness._kernels.pairs_ending_at`
        (empty when two states share a cell and heading: the kernel then scans pairs)."""
        if self._lookup is None:
            heading, base = self._st[0], self._st[1]
            keys = base * self._st[2].shape[1] + heading
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            if np.any(keys[1:] == keys[:-1]):
                keys, order = keys[:0], order[:0]
            self._lookup = (np.ascontiguousarray(keys), order.astype(np.int64))
        return self._lookup

    def _uncommit(self, state: _State, site: int, scratch: tuple) -> None:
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
        :meth:`_commit` (its first per-pair flags mark the pairs of the rows hitting ``c_l``).
        """
        remaining = [s for s in state.landmarks if s != site]
        cell = int(self._cells([site])[0])
        others = np.ascontiguousarray(self._cells(remaining), dtype=np.int64).reshape(-1)
        st, base = self._st, self._base
        # the landmark field without l: raised where l was the nearest
        cols, (dr, dc, dist) = self._cols_p, self._disc
        lr, lc = divmod(cell, cols)
        disc = (lr + dr) * cols + lc + dc
        ok = self._real[disc]
        disc, nd = disc[ok], dist[ok]
        raised = disc[state.dlm[disc] == nd]
        pen_old = state.pen_l.copy()
        state.is_lm[cell] = False
        state.dlm[raised] = np.inf
        state.pen_l[raised] = self._pen_l_off
        reach = 2 * int(math.ceil(self._dmax / self.raster.resolution_m))
        orow, ocol = np.divmod(others, cols)
        for c in others[(np.abs(orow - lr) <= reach) & (np.abs(ocol - lc) <= reach)]:
            self._disc_update(state, int(c))
        state.landmarks = remaining
        # the rows hitting l, then the pairs with landmark-beam endpoints in raised cells
        rows = self._rows_hitting(cell).astype(np.int64)
        hitting = np.zeros(self.n_states, dtype=np.bool_)
        hitting[rows] = True
        add_pairs, add_cells, free = K.removal_rows(cell, rows, st, self._geo, state.is_lm,
                                                    pen_old, state.pen_l, state.dlm,
                                                    base.rel, base.erel, state.rel,
                                                    state.erel)
        keys, key_states = self._state_lookup()
        at_cell = K.pairs_ending_at(cell, others, st, self._geo, keys, key_states, hitting)
        skip_pair = scratch[1][0]  # per-pair flags, all zero between calls
        ranges = [slice(self._row_ptr[x], self._row_ptr[x + 1]) for x in rows]
        try:
            for r in ranges:
                skip_pair[r] = 1
            others_raised = raised[raised != cell]
            touched = K.raise_field(
                others_raised, pen_old[others_raised] - state.pen_l[others_raised],
                state.ent_ptr, state.ent_pair, state.rec_ptr, state.rec_pair, self._pair_row,
                skip_pair, at_cell, float(pen_old[cell] - state.pen_l[cell]), state.rel,
                state.erel)
            # the endpoint index (and its important subset) in one CSR without the rows
            # hitting l, with the entries of their remaining landmark beams and of c_l
            new_pairs = np.concatenate([add_pairs, at_cell.astype(np.int32)])
            new_cells = np.concatenate([add_cells, np.full(len(at_cell), cell, np.int64)])
            # (the per-pair rule of _important over these entries: any subset is a valid bound)
            important = self._important(state, new_pairs, new_cells)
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
        finally:
            for r in ranges:
                skip_pair[r] = 0
        # row sums: the freed rows get the landmark-free ones back, the others are summed
        back = rows[free]
        state.S[back], state.C[back] = base.S[back], base.C[back]
        state.log_un[back] = base.log_un[back]
        changed = np.union1d(rows[~free], touched).astype(np.int64)
        K.row_sums_serial(changed, st, self._par, state.is_lm, state.erel, state.S, state.C)
        self._update_log_un(state, changed)

    def _result(self, state: _State, seconds: float) -> UniquenessResult:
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
        return self._result(state, time.perf_counter() - start)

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
        self._state = engine._base.copy()
        cand_cells = engine._cells(self._cand_ids)
        self._cand_cells = np.ascontiguousarray(cand_cells, dtype=np.int64)
        self._scratch = None
        self.last_evaluated = 0
        self.last_bounded: tuple[int, ...] = ()
        self._hint = None  # gains of the candidates the last step evaluated exactly
        self._live = None  # live pairs of the bounds (_live_pairs), built on first use
        self._bounds = None  # per-row bound values kept between steps (_bound_store)
        self._commits = 0  # commits since the session started (the bound store's clock)
        for s in engine.problem.check_landmarks(landmark_ids):
            engine._commit(self._state, s, self._slots())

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
        return self.engine._result(self._state, 0.0)

    def row_pairs(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """Surviving pairs of state ``row`` (read-only copies, the self pair included): the
        states ``x~`` and their current relative log-likelihoods ``rel``, so that
        ``exp(rel) / sum(exp(rel))`` is the posterior ``p(x~ | z^{x*}, m)`` (the explorer's
        "confused with" view)."""
        ptr = self.engine._row_ptr
        lo, hi = int(ptr[row]), int(ptr[row + 1])
        return self.engine._tilde[lo:hi].astype(np.int64), self._state.rel[lo:hi].copy()

    # -- candidate evaluation ---------------------------------------------------------------
    def _remaining(self) -> np.ndarray:
        placed = np.isin(self._cand_ids, np.asarray(self._state.landmarks, dtype=np.int64))
        return np.flatnonzero(~placed)

    def _order_rows(self, w: np.ndarray) -> np.ndarray:
        """Rows with ``w > 0`` by current ``U_n`` ascending (for the min objective)."""
        rows = np.flatnonzero(w > 0)
        return rows[np.argsort(self._state.log_un[rows], kind="stable")].astype(np.int64)

    def _slots(self) -> tuple:
        """Scratch arrays of the candidate kernels (:meth:`FastEngine._scratch`), one slot per
        parallel worker."""
        if self._scratch is None:
            k = max(1, min(self.max_slots, numba.get_num_threads()))
            self._scratch = self.engine._scratch(k)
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
            out = K.candidate_values(sites, e._st, e._par, e._geo, dyn, weights, mode_min,
                                     order, K.B_FULL, K.NO_LIVE, K.NO_STORE, *self._slots())
            if mode_min:
                return out
            return objective(self.u_n, w) + out / weights.sum()
        out = np.empty(len(idx))
        u0 = self.u_n
        for i, c in enumerate(sites):
            rows, vals = K.candidate_effect(int(c), e._st, e._par, e._geo, dyn)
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
        keys = K.candidate_min_keys(self._cand_cells[idx], e._st, e._par, e._geo,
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
        neither win nor tie: the result is the argmax of :meth:`candidate_values`.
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
        e = self.engine
        weights_arr = np.ones(e.n_states) if w is None else w
        mode_min = reduction == "min"
        order = self._order_rows(weights_arr) if mode_min else np.zeros(0, np.int64)
        dyn = self._state.dyn()
        base = 0.0 if mode_min else objective(self.u_n, w)
        wsum = weights_arr.sum()

        def value(raw):  # as in _values
            return raw if mode_min else base + raw / wsum

        kept = self._bound_store() if e.exact_self and self.reuse_bounds else None

        def kept_bounds(take):  # ub0, tightened by the kept per-row values still valid
            cache = K.NO_CACHE if kept is None else kept.cache(take)
            ub, fresh, inside = K.candidate_bounds(self._cand_cells[take], e._st, e._par,
                                                   e._geo, dyn, weights_arr, mode_min, order,
                                                   e.exact_self, cache)
            return value(ub), fresh, value(inside)

        def evaluate(take, mode, live):  # candidate_values, keeping what the store keeps
            if kept is None or mode_min and mode != K.B_NONE:
                return value(K.candidate_values(self._cand_cells[take], e._st, e._par, e._geo,
                                                dyn, weights_arr, mode_min, order, mode, live,
                                                K.NO_STORE, *scratch))
            if mode == K.B_NONE:
                raw = K.candidate_values(self._cand_cells[take], e._st, e._par, e._geo, dyn,
                                         weights_arr, mode_min, order, mode, live,
                                         kept.level_one(), *scratch)
                kept.computed_level_one(take, self._commits)
                return value(raw)
            raw = np.empty(len(take))
            step = kept.chunk()
            for a in range(0, len(take), step):
                part = take[a:a + step]
                store = kept.recording(len(part))
                raw[a:a + step] = K.candidate_values(
                    self._cand_cells[part], e._st, e._par, e._geo, dyn, weights_arr, mode_min,
                    order, mode, live, store, *scratch)
                kept.keep(part, store, self._commits)
            return value(raw)

        ub0, fresh, _ = kept_bounds(idx)
        srt = np.lexsort((self._cand_ids[idx], -ub0))
        idx, ub0, fresh = idx[srt], ub0[srt], fresh[srt]
        scratch = self._slots()
        # the first exact evaluations: one per slot where the kept bounds are tight
        chunk = len(scratch[0]) * (1 if kept is not None else 4)
        ev_ids, ev_vals, ev_keys = [], [], []
        best = -np.inf

        def below(bound):
            return bound < best - TIE_TOL * max(1.0, abs(best))

        def exact(take):
            nonlocal best
            if mode_min:  # the tie keys of the min-u rule come with the exact value
                keys = self._min_keys(take, w)
                ev_keys.append(keys)
                vals = keys[:, 0]
            else:
                vals = evaluate(take, K.B_FULL, K.NO_LIVE)
            ev_ids.append(take)
            ev_vals.append(vals)
            best = max(best, float(np.max(vals)))

        # 1. the most promising candidates exactly, for a first best value: the top of ub0
        #    and the best gains of the previous step (a heuristic: the order of the exact
        #    evaluations only affects how many there are, never the result)
        first = idx[:chunk]
        if self._hint is not None and len(self._hint) == len(self._cand_ids):
            hint = self._hint[idx]
            top = idx[np.argsort(-hint, kind="stable")[:chunk]]
            first = np.union1d(first, top[np.isfinite(self._hint[top])])
        exact(first)
        keep = ~np.isin(idx, first) & ~below(ub0)
        # 2. the tighter bounds (bound_modes) for the candidates the previous ones do not
        #    rule out, then exact values in decreasing order of the last bound while it can
        #    reach the best value
        rest, ub, fresh = idx[keep], ub0[keep], fresh[keep]
        counts = []
        live = self._live_pairs() if self.live_bounds else K.NO_LIVE
        if e.exact_self:
            for mode in self.bound_modes:
                if not len(rest):
                    break
                # a bound whose kept values are all valid is the kept bound already; for the
                # mean with kept values, ub2 is the kept bound of the rows hitting the
                # candidate plus its outside part (B_OUTSIDE, recorded)
                need = np.flatnonzero(~fresh[:, 0 if mode == K.B_NONE else 1])
                counts.append(len(need))
                computed = np.full(len(rest), np.inf)
                if len(need):
                    if mode == K.B_IMPORTANT and kept is not None and not mode_min:
                        inside = kept_bounds(rest[need])[2]  # before the record is replaced
                        computed[need] = inside + evaluate(rest[need], K.B_OUTSIDE, live) - base
                    else:
                        computed[need] = evaluate(rest[need], mode, live)
                if kept is not None:
                    ub, fresh, _ = kept_bounds(rest)
                ub = np.minimum(ub, computed)
                keep = ~below(ub)
                rest, ub, fresh = rest[keep], ub[keep], fresh[keep]
            srt = np.lexsort((self._cand_ids[rest], -ub))
            rest, ub = rest[srt], ub[srt]
        pos = 0
        while pos < len(rest) and not below(ub[pos]):
            # every candidate whose bound reaches the best value, in chunks that double while
            # the bounds keep reaching it (near-ties: one parallel call, not hundreds)
            n_take = max(1, int(np.sum(~below(ub[pos:pos + chunk]))))  # ub is descending
            take = rest[pos:pos + n_take]
            pos += len(take)
            exact(take)
            chunk *= 2
        ev = np.concatenate(ev_ids)
        vals = np.concatenate(ev_vals)
        self.last_evaluated = len(ev)
        self.last_bounded = tuple(counts)
        self._hint = np.full(len(self._cand_ids), -np.inf)
        self._hint[ev] = vals - base
        if mode_min:
            return argmax_min_ties(np.concatenate(ev_keys), self._cand_ids[ev])
        return argmax_lowest_id(vals, self._cand_ids[ev])

    def add(self, site_id: int) -> None:
        s = self._check_new(site_id)
        rows = self.engine._commit(self._state, s, self._slots())
        if self._live is not None:
            self._live_update(rows)
        self._commits += 1
        if self._bounds is not None:
            cell = int(self.engine._cells([s])[0])
            self._bounds.committed(self.engine._rows_hitting(cell), self._near(cell),
                                   self._commits)

    def _near(self, cell: int) -> np.ndarray:
        """Candidates within ``2 d_max`` (plus a cell) of padded cell ``cell``: those whose
        effect (b) reads landmark-field cells a landmark at ``cell`` changes."""
        e = self.engine
        cols = e._cols_p
        dr = self._cand_cells // cols - cell // cols
        dc = self._cand_cells % cols - cell % cols
        reach = 2.0 * e._dmax / e.raster.resolution_m + 1.0
        return np.flatnonzero(dr * dr + dc * dc <= reach * reach)

    def _bound_store(self) -> BoundStore:
        """The per-row bound values kept between steps (:mod:`lmplace.uniqueness._bound_store`),
        made on first use."""
        if self._bounds is None:
            e = self.engine
            self._bounds = BoundStore(len(e._inv[1]), len(self._cand_ids), e.n_states,
                                      len(self._slots()[0]))
        return self._bounds

    def _live_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(live_pair, n_live, dead)`` of every row (:func:`~lmplace.uniqueness._kernels.
        live_rows`, :data:`LIVE_THRESHOLD`), kept up to date by :meth:`add`."""
        if self._live is None:
            e = self.engine
            self._live = (np.empty(e.n_pairs, np.int32), np.empty(e.n_states, np.int64),
                          np.empty(e.n_states))
            self._live_update(np.arange(e.n_states, dtype=np.int64))
        return self._live

    def _live_update(self, rows: np.ndarray) -> None:
        K.live_rows(rows, self.engine._row_ptr, self.engine._selfp, self._state.erel,
                    LIVE_THRESHOLD, *self._live)

    def _invalidate_candidate_cache(self) -> None:
        """Forget what the greedy step keeps between steps (the live pairs, the stored
        bounds): call after any change of the state that is not :meth:`add` (e.g.
        :meth:`remove`)."""
        self._live = None
        self._bounds = None

    def remove(self, site_id: int) -> None:
        """Take away a landmark, undoing only what it changed (:meth:`FastEngine._uncommit`:
        the rows hitting it, the pairs whose landmark beams end where it was the nearest
        landmark, the endpoint index), equal to a fresh session of the remaining landmarks up
        to rounding."""
        s = self._check_placed(site_id)
        self.engine._uncommit(self._state, s, self._slots())
        self._invalidate_candidate_cache()
