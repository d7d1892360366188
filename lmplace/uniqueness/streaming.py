"""The streaming uniqueness engine: the fast engine's exact sums without storing the pairs.

The fast engine keeps every surviving pair (``x~``, its relative log-likelihood and its
``exp``: 40 bytes per pair while it builds) because its greedy sessions update them
incrementally. A uniqueness *map* needs only each state's sum of eq. 5 over its surviving
pairs, so this engine screens a block of rows at a time with the fast engine's sweep
(:class:`~lmplace.uniqueness._screening.SweepScreening`: the scan-space tiles, the tile
bound, the ``float32`` filter and the exact ``float64`` re-screening of
:func:`~lmplace.uniqueness._screening.filter_masks` and ``emit_rows``), reduces the block's
pairs to per-row sums exactly as :func:`lmplace.uniqueness.fast.base_state` and
:meth:`~lmplace.uniqueness.fast.FastEngine.evaluate` do (the same kernels on the same values in
the same order), and drops them (docs/uniqueness.md, "Scale").

- Memory: the dense arrays of the fast engine (``O(M·K·n_theta)``) plus one block of pairs
  (:attr:`StreamingEngine.block_bytes`), instead of ``O(pairs)``.
- Exactness: the same pairs are kept (a row's screening does not depend on which rows share
  its block), and each row's value is computed by the same operations, so ``U`` and ``U_n``
  equal the fast engine's bit for bit (the tests check it, and against the reference engine).
- Both cores: every kernel of a block is parallel (over tiles, then rows); each row's sums run
  in one thread in a fixed order, so the result does not depend on the thread count.
- Long runs: the finished rows' sums are written to a checkpoint file (``checkpoint``
  option; ``lmplace uniqueness --engine streaming`` keeps it in the output folder) at most
  every :attr:`StreamingEngine.checkpoint_seconds` and when interrupted; a rerun with the same
  inputs continues from there (:class:`RowCheckpoint`).

There is no incremental session: ``lmplace place`` needs the fast engine.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numba
import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Engine
from lmplace.sensing._kernels import beam_constant, beam_penalty, penalty_scale
from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness._screening import SweepScreening
from lmplace.uniqueness.fast import (
    beam_offsets,
    build_raster,
    dense_bytes,
    landmark_disc,
    padded_cells,
    pruning_bound,
    recompute_rows,
)
from lmplace.uniqueness.problem import UniquenessProblem, check_memory, format_bytes
from lmplace.uniqueness.result import UniquenessResult

__all__ = ["BLOCK_PAIR_BYTES", "RowCheckpoint", "StreamingEngine"]

#: Bytes per pair of one block while it is reduced: the sweep's output (``x~`` 4, value 8,
#: ``exp`` 8, row 4) and the growth of those arrays (``realloc``) while they are written.
BLOCK_PAIR_BYTES = 32
#: Per-row arrays the engine keeps (landmark-free and with landmarks: ``S``, ``C``, the self
#: pair's value; pairs kept; done), bytes per state.
ROW_BYTES = 6 * 8 + 8 + 1
CHECKPOINT_FORMAT = "lmplace-streaming-checkpoint-1"


class RowCheckpoint:
    """The per-row sums finished so far, in one ``.npz`` file, tied to its inputs.

    The file holds a key (SHA-256 of everything the sums depend on: the states, ideal scans,
    penalty rasters, model numbers, ``tau`` and the landmark cells, :meth:`StreamingEngine.
    _key`), a ``done`` flag per row and the per-row arrays. It is written whole and
    atomically (:func:`lmplace._io.write_bytes_atomic`), so a kill leaves the previous file
    or the new one; a file with another key or a damaged one is ignored (and overwritten).
    """

    names = ("done", "count", "s0", "c0", "self0", "s", "c", "selfv")

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def load(self, key: str, m: int) -> dict[str, np.ndarray] | None:
        """The arrays of a checkpoint for ``key`` with ``m`` rows, or None."""
        if not self.path.is_file():
            return None
        import zipfile

        try:
            with np.load(self.path, allow_pickle=False) as data:
                if str(data["format"]) != CHECKPOINT_FORMAT or str(data["key"]) != key:
                    return None
                arrays = {n: np.array(data[n]) for n in self.names}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # start over
            return None
        if any(a.shape != (m,) for a in arrays.values()):
            return None
        return arrays

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None:
        """Write ``arrays`` (:attr:`names`) under ``key``, atomically."""
        import io

        from lmplace._io import write_bytes_atomic

        buf = io.BytesIO()
        np.savez(buf, format=np.array(CHECKPOINT_FORMAT), key=np.array(key),
                 **{n: arrays[n] for n in self.names})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(self.path, buf.getvalue())


class StreamingEngine(Engine):
    """Uniqueness maps of the fast engine (same pairs, same values) in ``O(M)`` memory.

    Parameters
    ----------
    problem : UniquenessProblem
        Needs a sensor declaring ``gaussian_field()`` (eq. 7-8) and a map with distance
        rasters, as the fast engine.
    tau : float
        Pairs with ``p(z^x | x~) < tau · p(z^x | x)`` are dropped (default 1e-12; the fast
        engine's rule and bound :func:`~lmplace.uniqueness.fast.pruning_bound`).
    progress : callable, optional
        ``progress(rows_done, rows_total)`` after every block of rows of :meth:`evaluate`.
    n_sample : int
        States sampled per row to order beams for screening (as the fast engine).
    checkpoint : str, optional
        File for the finished rows (:class:`RowCheckpoint`); an evaluation with the same
        inputs continues from it. None: no checkpoint.
    block_rows : int
        Most rows screened per block (0: the sweep's own choice,
        :meth:`~lmplace.uniqueness._screening.SweepScreening.rows_per_call`); blocks are also
        cut so that their pairs fit :attr:`block_bytes`. The result does not depend on it.

    Attributes
    ----------
    n_pairs : int
        Pairs kept by the last :meth:`evaluate` (the fast engine's ``n_pairs``).
    info : dict
        What the last evaluation did: pairs, blocks, rows computed and resumed, screening work
        of the rows computed in this process (:meth:`~lmplace.uniqueness._screening.
        SweepScreening.work`), seconds.
    """

    name = "streaming"
    #: Most bytes of one block's pairs (also at most a quarter of the memory limit left after
    #: the dense arrays).
    block_bytes = 1 << 30
    #: Rows of the first block (its pairs per row size the next ones).
    first_block_rows = 256
    #: Least seconds between two checkpoint writes (the last write is at the end or on an
    #: interruption).
    checkpoint_seconds = 30.0

    def __init__(self, problem: UniquenessProblem, *, tau: float = 1e-12,
                 progress: Callable[[int, int], None] | None = None, n_sample: int = 16,
                 checkpoint: str | None = None, block_rows: int = 0):
        start = time.perf_counter()
        tau = float(tau)
        if not (0.0 < tau < 1.0):
            raise InputError(f"expected a number in (0, 1), got {tau}", field="tau")
        if int(block_rows) < 0:
            raise InputError(f"expected a number of rows >= 0, got {block_rows}",
                             field="block_rows")
        field = problem.sensor.gaussian_field()
        if field is None:
            raise InputError(f"the streaming engine needs a Gaussian likelihood-field sensor, "
                             f"not {problem.sensor.label!r}; use --engine reference",
                             field="engine")
        grid = problem.map.distance_grid(working=True)
        if grid is None:
            raise InputError("the streaming engine needs a map with distance rasters; use the "
                             "reference engine", field="engine")
        self.problem, self.tau, self.field = problem, tau, field
        self.progress = progress
        self.block_rows = int(block_rows)
        self.checkpoint = None if checkpoint is None else RowCheckpoint(checkpoint)
        m, k = problem.scans.ranges.shape
        n_theta = problem.states.n_theta
        self._dense_bytes = dense_bytes(m, k, n_theta, problem.sensor.max_range_m,
                                        problem.map.distance_grid(working=True).raster,
                                        "sweep") + m * ROW_BYTES
        limit = problem.memory_limit_bytes
        self._block_budget = int(min(self.block_bytes,
                                     max(0, limit - self._dense_bytes) // 4))
        # at least one row of M pairs must fit a block
        check_memory(self._dense_bytes + max(self._block_budget, m * BLOCK_PAIR_BYTES), limit,
                     f"the streaming engine's arrays ({m:,} states x {k} beams)")
        sr, sl, dmax = field.sigma_range_m, field.sigma_landmark_m, field.max_dist_m
        self.sigma_screen = max(sr, sl)
        ras = build_raster(problem, grid, field, self.sigma_screen)
        self.grid = ras.geo
        directions = tuple(np.ascontiguousarray(a) for a in problem.directions)
        off = beam_offsets(ras, directions, n_sample)
        self.n_ambiguous = off.n_ambiguous
        self._ras, self._off, self._directions = ras, off, directions
        self.sweep = SweepScreening(ras.heading, ras.base, off.delta, off.order, off.nvalid,
                                    ras.pen_s, n_theta, ras.geo.cols_padded, math.log(tau),
                                    off.offsets, ras.ranges, ras.ok)
        self._recompute = np.zeros(m, np.bool_)
        self._recompute[recompute_rows(off.delta, ras.ok, sr, sl)] = True
        self.params = K.ModelParams(
            float(beam_penalty(dmax, sr, dmax)), float(beam_penalty(dmax, sl, dmax)),
            beam_constant(sr), beam_constant(sl), penalty_scale(sl), dmax,
            problem.normalization == "self", 0.0)
        self._disc = landmark_disc(dmax, ras.geo.resolution_m)
        self._bound_const = None
        self.n_pairs = 0
        self.setup_seconds = time.perf_counter() - start
        self.info = {"tau": tau, "setup_seconds": self.setup_seconds,
                     "pruning_bound": pruning_bound(m, tau),
                     "memory_estimate_bytes": self.memory_estimate_bytes(),
                     "threads": numba.get_num_threads()}

    # -- the Engine surface -----------------------------------------------------------------
    def memory_estimate_bytes(self) -> int:
        """Peak bytes of an evaluation: the dense arrays, the per-row sums and one block of
        pairs (:attr:`block_bytes`, :data:`BLOCK_PAIR_BYTES` per pair)."""
        return int(self._dense_bytes + self._block_budget)

    @property
    def bound_constant(self) -> float:
        """``min_x log p(z^{x*} | x, ∅)`` (known after the first :meth:`evaluate`)."""
        if self._bound_const is None:
            self.evaluate(())
        return self._bound_const

    def session(self, landmark_ids: Iterable[int] = ()):
        """No incremental sessions: one clear line (greedy placement needs the fast engine)."""
        raise InputError("the streaming engine computes uniqueness maps only (lmplace "
                         "uniqueness); placement needs incremental sessions: use --engine fast "
                         "(with a coarser working resolution or fewer headings if it runs out "
                         "of memory)", field="engine")

    def pair_states(self, row: int) -> np.ndarray:
        """The surviving pairs' states ``x~`` of ``row`` (ascending, the self pair included):
        the row screened again alone."""
        row = int(row)
        tilde = self._screen(row, row + 1)[0]
        return tilde.astype(np.int64)

    def evaluate(self, landmark_ids: Iterable[int] = ()) -> UniquenessResult:
        """Uniqueness of every state with landmarks at ``landmark_ids``, block by block."""
        start = time.perf_counter()
        landmarks = self.problem.check_landmarks(landmark_ids)
        m = self.n_states
        is_lm, pen_l = self._landmark_field(landmarks)
        # the rows with a landmark beam (invalid beams "hit" border cell 0, never a landmark)
        lm_rows = is_lm[self._ras.hit].any(axis=1) if landmarks else np.zeros(m, np.bool_)
        key = self._key(landmarks)
        rows = None if self.checkpoint is None else self.checkpoint.load(key, m)
        resumed = 0 if rows is None else int(rows["done"].sum())
        if rows is None:
            rows = {n: (np.zeros(m, np.bool_) if n == "done" else
                        np.zeros(m, np.int64) if n == "count" else np.zeros(m))
                    for n in RowCheckpoint.names}
        work0 = self.sweep.work()
        # where the time goes: the sweep (filter + exact re-screening) and the reduction
        self._times = dict.fromkeys(("screen_seconds", "screen_cpu_seconds", "reduce_seconds",
                                     "reduce_cpu_seconds"), 0.0)
        blocks = 0
        last_save = time.perf_counter()
        pairs_per_row = None
        try:
            for r0, r1 in self._pending_runs(rows["done"]):
                a = r0
                while a < r1:
                    b = min(r1, a + self._next_rows(pairs_per_row, m))
                    kept = self._block(a, b, rows, is_lm, pen_l, lm_rows)
                    pairs_per_row = max(kept / (b - a), 1.0)
                    blocks += 1
                    a = b
                    if self.checkpoint is not None and (
                            time.perf_counter() - last_save >= self.checkpoint_seconds):
                        self.checkpoint.save(key, rows)
                        last_save = time.perf_counter()
                    if self.progress is not None:
                        self.progress(int(rows["done"].sum()), m)
        except BaseException:
            if self.checkpoint is not None and blocks:
                self.checkpoint.save(key, rows)  # keep the finished rows (Ctrl-C, errors)
            raise
        if self.checkpoint is not None and blocks:
            self.checkpoint.save(key, rows)
        if self.progress is not None and not blocks:
            self.progress(m, m)
        return self._result(landmarks, rows, time.perf_counter() - start, blocks, resumed,
                            work0)

    # -- steps ------------------------------------------------------------------------------
    def _landmark_field(self, landmarks) -> tuple[np.ndarray, np.ndarray]:
        """``(is_lm, pen_l)`` per padded cell with ``landmarks`` (as the fast engine's
        ``_state_with``: the landmark distance field lowered in a disc of ``d_max`` around
        each landmark, its penalty)."""
        ras, geo, par = self._ras, self.grid, self.params
        n_cells = len(ras.real)
        is_lm = np.zeros(n_cells, np.bool_)
        dlm = np.full(n_cells, np.inf)
        pen_l = np.full(n_cells, par.pen_l_off)
        if not landmarks:
            return is_lm, pen_l
        ids = np.asarray(landmarks, dtype=np.int64)
        cells = padded_cells(geo, self.problem.map.site_cells(ids)).reshape(ids.shape)
        dr, dc, dist = self._disc
        for cell in cells:
            lr, lc = divmod(int(cell), geo.cols_padded)
            disc = (lr + dr) * geo.cols_padded + lc + dc
            ok = ras.real[disc]
            disc, nd = disc[ok], dist[ok]
            lower = nd < dlm[disc]
            disc, nd = disc[lower], nd[lower]
            dlm[disc] = nd
            pen_l[disc] = beam_penalty(nd, self.field.sigma_landmark_m, par.max_dist)
        is_lm[cells] = True
        return is_lm, pen_l

    def _key(self, landmarks) -> str:
        """SHA-256 of everything the per-row sums depend on (:class:`RowCheckpoint`)."""
        ras, off = self._ras, self._off
        digest = hashlib.sha256(CHECKPOINT_FORMAT.encode())
        for a in (ras.heading, ras.base, ras.xy, ras.ranges, ras.hit, ras.pen_s, ras.pen_r,
                  off.delta, off.order, *self._directions):
            digest.update(np.ascontiguousarray(a).tobytes())
        digest.update(repr((self.tau, tuple(self.params), tuple(self.grid),
                            self.field.sigma_landmark_m, tuple(int(s) for s in landmarks),
                            self.problem.normalization)).encode())
        return digest.hexdigest()

    @staticmethod
    def _pending_runs(done: np.ndarray) -> list[tuple[int, int]]:
        """``[(r0, r1), ...]``: the runs of rows not done yet."""
        edges = np.flatnonzero(np.diff(np.concatenate(([1], done.view(np.int8), [1]))))
        return [(int(edges[i]), int(edges[i + 1])) for i in range(0, len(edges), 2)]

    def _next_rows(self, pairs_per_row: float | None, m: int) -> int:
        """Rows of the next block: the sweep's rows per call (or :attr:`block_rows`), the
        first block :attr:`first_block_rows`, then as many as the last block's pairs per row
        let fit :attr:`block_bytes`."""
        cap = self.block_rows or self.sweep.rows_per_call(m)
        if pairs_per_row is None:
            return max(1, min(cap, self.first_block_rows))
        fit = int(self._block_budget // (BLOCK_PAIR_BYTES * pairs_per_row))
        return max(1, min(cap, fit))

    def _screen(self, r0: int, r1: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(x~, value, exp(value), counts)``: the surviving pairs of rows ``r0..r1-1`` (row
        by row, ``x~`` ascending) and their number per row, by the sweep; the sweep is then
        emptied for the next block (its output is handed over, :meth:`SweepScreening.pairs`)."""
        # rows differ in cost: dynamic chunks balance the threads of the exact re-screening
        # (as the fast engine's screen_pairs; the filter sets its own static schedule)
        previous = numba.set_parallel_chunksize(8)
        try:
            counts = self.sweep.screen(r0, r1)
        finally:
            numba.set_parallel_chunksize(previous)
        tilde, rel, erel, _ = self.sweep.pairs()
        self.sweep._out = (np.empty(0, np.int32), np.empty(0), np.empty(0),  # a fresh output
                           np.empty(0, np.int32))
        self.sweep._end = 0
        return tilde, rel, erel, counts

    def _block(self, r0: int, r1: int, rows: dict, is_lm, pen_l, lm_rows) -> int:
        """Screen rows ``r0..r1-1`` and reduce their pairs into ``rows`` (the sums of
        :func:`lmplace.uniqueness.fast.base_state`, then the landmark rows as
        :meth:`FastEngine._state_with <lmplace.uniqueness.fast.FastEngine>`); returns the
        pairs kept."""
        t0, c0_cpu = time.perf_counter(), time.process_time()
        tilde, rel, erel, counts = self._screen(r0, r1)
        t1, c1_cpu = time.perf_counter(), time.process_time()
        self._times["screen_seconds"] += t1 - t0
        self._times["screen_cpu_seconds"] += c1_cpu - c0_cpu
        m = self.n_states
        ras, off, par, geo = self._ras, self._off, self.params, self.grid
        # a CSR over all M rows with only this block's rows filled: the kernels index by row
        row_ptr = np.zeros(m + 1, np.int64)
        np.cumsum(counts, out=row_ptr[r0 + 1:r1 + 1])
        row_ptr[r1 + 1:] = row_ptr[r1]
        selfp = K.self_pairs(row_ptr, tilde)
        st = K.PairArrays(
            ras.heading, ras.base, off.delta, ras.xy, ras.ranges, *self._directions,
            off.validk, off.nvalid, ras.hit, row_ptr, tilde,
            np.zeros(0, np.int32), selfp, np.zeros(1, np.int64), np.zeros(0, np.int64),
            np.zeros(0, np.int64), *self._disc, ras.pen_r, ras.real)
        s0 = np.zeros(m)
        c0 = np.zeros(m)
        c0[r0:r1] = off.nvalid[r0:r1] * par.c_r
        s0[r0:r1] = np.add.reduceat(erel, row_ptr[r0:r1])  # every row holds its self pair
        del erel
        redo = np.flatnonzero(self._recompute[r0:r1]).astype(np.int64) + r0
        no_lm = np.zeros(len(ras.real), np.bool_)
        base_pen_l = np.full(len(ras.real), par.pen_l_off)
        K.row_values(redo, st, par, geo, no_lm, base_pen_l, rel, s0, c0)
        rows["s0"][r0:r1] = s0[r0:r1]
        rows["c0"][r0:r1] = c0[r0:r1]
        rows["self0"][r0:r1] = rel[selfp[r0:r1]]
        hit = np.flatnonzero(lm_rows[r0:r1]).astype(np.int64) + r0
        if len(hit):
            K.row_values(hit, st, par, geo, is_lm, pen_l, rel, s0, c0)
        rows["s"][r0:r1] = s0[r0:r1]
        rows["c"][r0:r1] = c0[r0:r1]
        rows["selfv"][r0:r1] = rel[selfp[r0:r1]]
        rows["count"][r0:r1] = counts
        rows["done"][r0:r1] = True
        self._times["reduce_seconds"] += time.perf_counter() - t1
        self._times["reduce_cpu_seconds"] += time.process_time() - c1_cpu
        return int(row_ptr[r1])

    def _result(self, landmarks, rows: dict, seconds: float, blocks: int, resumed: int,
                work0: dict) -> UniquenessResult:
        """``U`` and ``U_n`` from the per-row sums (the fast engine's formulas)."""
        s, c, selfv = rows["s"], rows["c"], rows["selfv"]
        self._bound_const = float(np.min(rows["c0"] + rows["self0"]))
        self.params = self.params._replace(bound_const=self._bound_const)
        if self.problem.normalization == "self":
            log_un = selfv - np.log(s)
        else:
            log_un = self._bound_const - c - np.log(s)
        log_u = -c - np.log(s)
        self.n_pairs = int(rows["count"].sum())
        m = self.n_states
        work = self.sweep.work()
        done_here = {k: work[k] - work0.get(k, 0) for k in work
                     if isinstance(work[k], int) and not isinstance(work[k], bool)}
        self.info.update({
            "pairs": self.n_pairs, "pairs_per_state": self.n_pairs / m, "blocks": blocks,
            "rows_computed": m - resumed, "rows_resumed": resumed,
            "evaluate_seconds": seconds, **self._times, "tile_order": work["tile_order"],
            **{f"screening_{k}": v for k, v in done_here.items()},
            "memory_estimate": format_bytes(self.memory_estimate_bytes()),
            "threads": numba.get_num_threads()})
        return UniquenessResult(log_u, log_un, tuple(landmarks), self.name, seconds,
                                self.problem.normalization, dict(self.info))
