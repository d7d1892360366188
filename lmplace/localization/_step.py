"""The filter step's fused compiled path: motion sample, raster frame, beam sum, correction.

:meth:`lmplace.localization.mcl.MonteCarloLocalizer.step` with odometry and a scan, a
differential motion model (Thrun's, nav2's or ROS 1's) and the likelihood-field sensor on
distance rasters runs :func:`predict_and_weigh` (systematic resampler, no KLD sampling, no
recovery: the step up to the resampling decision in one compiled call below the helper's
threshold) then :func:`systematic_take_seeded`, or otherwise :func:`predict_and_score` then
the Python correction, instead of ``predict`` then ``correct``:

- the scan's selected beams are prepared in one call (:func:`scan_beams`);
- the ``(3, P)`` normals come from a block of the Generator's raw words
  (:func:`lmplace.localization._normals.bulk_standard_normal`: numpy's values and state);
- one compiled loop moves each particle (:func:`lmplace.localization.motion._move_one`, the
  motion model's own arithmetic) and puts it in the raster's frame (the operations of
  :func:`lmplace.sensing._kernels._local_poses`);
- the beam sums read the table through ``uint16`` codes of its distinct values
  (:class:`CodedTable`, ``lut[codes[i]] == values[i]`` bit for bit, a quarter of the bytes)
  in two passes per pose (:func:`_gather_cells`: the endpoint cells, vectorized, then their
  values summed in beam order) with the arithmetic of
  :func:`lmplace.sensing._kernels._pose_sum`, and the unnormalized log-weights
  ``prior + ll`` follow in the same pass (:func:`_predict_score_range`);
- from :data:`PARALLEL_MIN_PARTICLES` particles (from :data:`SHARED_MIN_PARTICLES` while the
  helper has been getting a core) that pass is shared with one helper thread in blocks of
  :data:`BLOCK_PARTICLES` claimed through an atomic counter (:func:`_predict_score_blocks`):
  the calling thread never waits for a helper that the machine does not run (it takes over a
  block the helper claimed and did not finish), the helper is woken before the normals are
  drawn, and it sleeps between steps at nice 19 (no spinning, and it does not take the
  caller's core when it wakes);
- the correction and the resampling are compiled: ``logsumexp`` by scipy's algorithm, the sums
  in numpy's pairwise order (:func:`pairwise_sum`), the resampler's draw and ``cumsum``; the
  mean pose too (:func:`mean_pose`).

The work arrays (normals, raster-frame poses, sums, scratch; the moved particles and weights
of a step that resamples) live in a :class:`StepBuffers` kept by the filter; the particles
and weights the filter exposes are fresh arrays (callers may keep the old ones). Each part
performs the unfused code's operations in its order, so the fused step gives the unfused
step's particles, log-weights, weights and ``N_eff`` bit for bit
(``tests/localization/test_compiled_step.py``), and that one the plain numpy reference's
(docs/localization.md, "Speed").
"""

from __future__ import annotations

import math
import os
import queue
import threading
import weakref
from typing import NamedTuple

import numba as nb
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from lmplace.localization._normals import bulk_standard_normal
from lmplace.localization.motion import MIN_TRANS_M, _move_one
from lmplace.localization.resample import _legacy_uniforms
from lmplace.sensing._kernels import BeamBatch, TermTable

__all__ = ["PARALLEL_MIN_PARTICLES", "CodedTable", "StepBuffers", "coded_table",
           "pairwise_sum", "predict_and_score", "predict_and_weigh", "scan_beams",
           "mean_pose", "systematic_take", "systematic_take_seeded", "thrun_parts", "use_threads",
           "weigh"]

_TWO_PI = 2.0 * math.pi


def thrun_parts(odometry, alphas: np.ndarray) -> tuple[float, ...]:
    """``(rot1, trans, rot2, s_rot1, s_trans, s_rot2)`` of Thrun's model (table 5.6) for one
    increment, on Python floats: :func:`lmplace.localization.motion._increment_parts`' values
    bit for bit (the same libm ``hypot``/``atan2``, the floored modulo of ``wrap_angle``, the
    same products in the same order; tested equal on random increments) at a tenth of its cost
    (it converts each scalar to a numpy array and back). ``alphas`` already validated.

    Raises
    ------
    ValueError
        If ``odometry`` is not three finite numbers.
    """
    if np.shape(odometry) != (3,):
        raise ValueError(f"odometry must be three finite numbers, got {odometry!r}")
    dx, dy, dth = (float(v) for v in odometry)
    if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dth)):
        raise ValueError(f"odometry must be three finite numbers, got {odometry!r}")
    trans = float(np.hypot(dx, dy))  # numpy's hypot is the C library's (math.hypot is not)
    rot1 = 0.0 if trans < MIN_TRANS_M else math.atan2(dy, dx)
    rot2 = (dth - rot1 + math.pi) % _TWO_PI - math.pi
    a1, a2, a3, a4 = (float(a) for a in alphas)
    return (rot1, trans, rot2, math.sqrt(a1 * rot1 * rot1 + a2 * trans * trans),
            math.sqrt(a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2)),
            math.sqrt(a1 * rot2 * rot2 + a2 * trans * trans))


class StepBuffers:
    """Work arrays of the fused step, kept between steps and resized when the particle count
    changes (KLD sampling): normals ``(3, P)``, raster-frame poses ``(P, 3)``, beam sums
    ``(P,)``."""

    def __init__(self) -> None:
        self.resize(0)

    def resize(self, n: int) -> None:
        self.noise = np.empty((3, n))
        self.local = np.empty((n, 3))
        self.sums = np.empty(n)
        self.scratch = np.empty(n)
        # the moved particles, log-weights and weights of a step that resamples (they do not
        # outlive the step: :func:`predict_and_weigh`'s ``reuse``)
        self.moved = np.empty((n, 3))
        self.log_w = np.empty(n)
        self.w = np.empty(n)

    def ensure(self, n: int) -> None:
        if len(self.sums) != n:
            self.resize(n)


class CodedTable(NamedTuple):
    """A :class:`~lmplace.sensing._kernels.TermTable`'s values as small integer codes into
    their distinct values: ``values[i] == lut[codes[i]]`` bit for bit.

    A distance raster holds few distinct distances (an exact distance transform gives
    ``resolution·sqrt(integer)``, clipped at ``max_dist``: 544 values on the Intel map), so
    the codes fit in ``uint16`` -- a quarter of the float64 table's bytes (Intel: 1.3 MB
    against 5.4 MB), which keeps a global particle cloud's random gathers in the caches of a
    shared machine. Tables with more distinct values keep their own values (``codes`` the
    identity, ``uint32``).

    Two cells follow the table's: ``codes[n]`` and ``codes[n + 1]`` (``n = len(values)``)
    code the off-raster values ``off_range`` and ``off_landmark``, so that the beam sums read
    an off-raster endpoint as one more cell, without a branch (:func:`_gather_cells`).
    """

    codes: np.ndarray
    lut: np.ndarray


_CODED: dict[int, CodedTable] = {}


def coded_table(table: TermTable) -> CodedTable:
    """The :class:`CodedTable` of ``table``, built once per values array (about 40 ms on the
    Intel map) and dropped with it. Distinct values are distinct bit patterns (so ``-0.0``
    and each NaN keep their own bits)."""
    key = id(table.values)
    coded = _CODED.get(key)
    n = table.values.shape[0]
    if coded is None or coded.codes.shape != (n + 2,):
        bits = np.ascontiguousarray(table.values, dtype=np.float64).view(np.int64)
        uniq, inverse = np.unique(bits, return_inverse=True)
        off = np.array([table.off_range, table.off_landmark], dtype=np.float64)
        if len(uniq) <= 2**16 - 2:
            codes = np.empty(n + 2, np.uint16)
            codes[:n] = inverse.reshape(-1)
            codes[n:] = (len(uniq), len(uniq) + 1)
            coded = CodedTable(codes, np.concatenate([uniq.view(np.float64), off]))
        else:
            coded = CodedTable(np.arange(n + 2, dtype=np.uint32),
                               np.concatenate([table.values, off]))
        _CODED[key] = coded
        weakref.finalize(table.values, _CODED.pop, key, None)
    return coded


@nb.njit(fastmath=True, cache=True, nogil=True, boundscheck=False, inline="always")
def _pose_sum_coded(x, y, theta, beams, codes, lut, rows, cols):
    """:func:`lmplace.sensing._kernels._pose_sum` reading ``lut[codes[cell]]`` for
    ``values[cell]``: the same arithmetic, so the same sums bit for bit."""
    c = math.cos(theta)
    s = math.sin(theta)
    acc = 0.0
    for k in range(beams.r_cells.shape[0]):
        r = beams.r_cells[k]
        ex = x + r * (c * beams.cos_b[k] - s * beams.sin_b[k])
        ey = y + r * (s * beams.cos_b[k] + c * beams.sin_b[k])
        v = beams.off_value[k]
        if ex >= 0.0 and ey >= 0.0:
            col = int(ex)
            row = int(ey)
            if col < cols and row < rows:
                # an unsigned index: numba's wraparound of negative indices is three
                # instructions of the loop's thirty (the index is >= 0 here)
                v = lut[codes[np.uint64(beams.offset[k] + row * cols + col)]]
        acc += v
    return acc


@nb.njit(fastmath=True, cache=True, nogil=True, boundscheck=False)
def _gather_coded_serial(local, beams, codes, lut, rows, cols, out):
    for p in range(local.shape[0]):
        out[p] = _pose_sum_coded(local[p, 0], local[p, 1], local[p, 2], beams, codes, lut,
                                 rows, cols)


@nb.njit(fastmath=True, cache=True, nogil=True, boundscheck=False)
def _beam_cells(x, y, c, s, beams, cols, rows, n_cells, cells):
    """The table cell of each beam's endpoint from the local pose ``(x, y)`` with heading
    cosine ``c`` and sine ``s`` (int32), the off-raster cell ``n_cells`` (range beams) or
    ``n_cells + 1`` (landmark beams) when the endpoint is off the raster. The endpoint is
    :func:`_pose_sum_coded`'s arithmetic (the same bits); the bounds ``0 <= e < cols`` as
    float comparisons equal its ``e >= 0 and int(e) < cols`` (truncation of a non-negative
    number, ``cols`` an integer). No branch and no load from the table: LLVM vectorizes this
    loop (4 beams per AVX2 instruction, int32 truncations)."""
    cols_f = float(cols)
    rows_f = float(rows)
    for k in range(beams.r_cells.shape[0]):
        r = beams.r_cells[k]
        ex = x + r * (c * beams.cos_b[k] - s * beams.sin_b[k])
        ey = y + r * (s * beams.cos_b[k] + c * beams.sin_b[k])
        inside = (ex >= 0.0) & (ey >= 0.0) & (ex < cols_f) & (ey < rows_f)
        cell = np.int32(beams.offset[k]) + np.int32(ey) * np.int32(cols) + np.int32(ex)
        off = np.int32(n_cells) + np.int32(beams.offset[k] != 0)
        cells[k] = cell if inside else off


@nb.njit(cache=True, nogil=True, boundscheck=False)
def _sum_cells2(cells_a, cells_b, codes, lut):
    """The tabulated values of two poses' beam cells summed beam by beam, in beam order (no
    fastmath: the sums must not be reassociated), two independent chains of additions."""
    a = 0.0
    b = 0.0
    for k in range(cells_a.shape[0]):
        a += lut[codes[np.uint64(cells_a[k])]]
        b += lut[codes[np.uint64(cells_b[k])]]
    return a, b


@nb.njit(cache=True, nogil=True, boundscheck=False)
def _gather_cells(local, lo, hi, beams, codes, lut, rows, cols, out):
    """``out[lo:hi]``: :func:`_gather_coded_serial`'s sums (the same bits, tested) in two
    passes per pose -- the beam cells (:func:`_beam_cells`, vectorized), then their values
    summed -- two poses at a time (about 1.3-1.6x faster than the one-pass loop, whose
    branches and dependent loads keep LLVM from vectorizing anything). ``codes`` and
    ``lut`` are a :class:`CodedTable`'s (the two off-raster cells after the table's);
    tables of 2**31 cells or more take the one-pass loop (int32 cells)."""
    n_cells = codes.shape[0] - 2
    if n_cells + 2 >= 2**31:
        _gather_coded_serial(local[lo:hi], beams, codes, lut, rows, cols, out[lo:hi])
        return
    k = beams.r_cells.shape[0]
    cells_a = np.empty(k, np.int32)
    cells_b = np.empty(k, np.int32)
    i = lo
    while i < hi:
        th = local[i, 2]
        _beam_cells(local[i, 0], local[i, 1], math.cos(th), math.sin(th), beams, cols, rows,
                    n_cells, cells_a)
        j = i + 1 if i + 1 < hi else i  # an odd count: the last pose twice
        th = local[j, 2]
        _beam_cells(local[j, 0], local[j, 1], math.cos(th), math.sin(th), beams, cols, rows,
                    n_cells, cells_b)
        a, b = _sum_cells2(cells_a, cells_b, codes, lut)
        out[i] = a
        out[j] = b
        i += 2


@nb.njit(cache=True, nogil=True, inline="always")
def _move_local_one(i, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s, rotate,
                    resolution, new, local):
    """Particle ``i``: :func:`~lmplace.localization.motion._move`'s then
    :func:`~lmplace.sensing._kernels._local_poses`' operations (no fastmath here: the
    reference's rounding; the beam sums, compiled with fastmath as the unfused scorer's, are
    a loop of their own)."""
    x, y, th = _move_one(poses[i, 0], poses[i, 1], poses[i, 2], noise[0, i], noise[1, i],
                         noise[2, i], rot1, trans, rot2, s1, st, s2)
    new[i, 0] = x
    new[i, 1] = y
    new[i, 2] = th
    dx = x - ox
    dy = y - oy
    if rotate:  # Raster.to_local: (c dx + s dy, -s dx + c dy)
        local[i, 0] = (c * dx + s * dy) / resolution
        local[i, 1] = (-s * dx + c * dy) / resolution
    else:
        local[i, 0] = dx / resolution
        local[i, 1] = dy / resolution
    local[i, 2] = th - yaw


@nb.njit(cache=True, nogil=True, inline="always")
def _log_weight_terms(lo, hi, prior, sums, amcl, temperature, log_w):
    """``log_w[lo:hi] = prior + ll``: the scan log-likelihoods of the beam sums (``log1p``
    for the AMCL combination, divided by a temperature other than 1) added to the prior
    log-weights, as :meth:`MonteCarloLocalizer._weigh` does (no fastmath here)."""
    for i in range(lo, hi):
        ll = math.log1p(sums[i]) if amcl else sums[i]
        if temperature != 1.0:
            ll = ll / temperature
        log_w[i] = prior[i] + ll


@nb.njit(cache=True, nogil=True)
def _predict_score_range(lo, hi, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c,
                         s, rotate, resolution, beams, codes, lut, rows, cols, new, local, sums,
                         prior, amcl, temperature, log_w):
    """Particles ``lo:hi``: moved, put in the raster's frame, their beams summed and, given a
    ``prior`` (not empty), their unnormalized log-weights -- one thread's whole share of a
    step (each particle's arithmetic does not depend on the range, so any split gives the
    same bits)."""
    for i in range(lo, hi):
        _move_local_one(i, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                        rotate, resolution, new, local)
    _gather_cells(local, lo, hi, beams, codes, lut, rows, cols, sums)
    if prior.shape[0] > 0:
        _log_weight_terms(lo, hi, prior, sums, amcl, temperature, log_w)


@nb.njit(cache=True, nogil=True)
def _move_local(poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s, rotate,
                resolution, new, local):
    for i in range(poses.shape[0]):
        _move_local_one(i, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                        rotate, resolution, new, local)


@intrinsic
def _fetch_add(typingctx, state, index, value):
    """``state[index] += value`` as one atomic read-modify-write; returns the old value."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])
        return builder.atomic_rmw("add", ptr, args[2], "seq_cst")

    return types.int64(state, index, value), codegen


@intrinsic
def _load(typingctx, state, index):
    """``state[index]`` read atomically (a spin loop re-reads it from memory)."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])
        return builder.load_atomic(ptr, "seq_cst", 8)

    return types.int64(state, index), codegen


@intrinsic
def _compare_swap(typingctx, state, index, expected, value):
    """``state[index] = value`` if it holds ``expected``, atomically; returns the old value."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])
        pair = builder.cmpxchg(ptr, args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 0)

    return types.int64(state, index, expected, value), codegen


@intrinsic
def _store(typingctx, state, index, value):
    """``state[index] = value`` written atomically (seen by the other thread's loads)."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])
        builder.store_atomic(args[2], ptr, "seq_cst", 8)
        return context.get_dummy_value()

    return types.none(state, index, value), codegen


#: Particles per block of the two-thread step (about 10 µs of work at 61 beams).
BLOCK_PARTICLES = 64
#: Atomic reads the calling thread waits for a block the helper is computing before it
#: computes that block itself (a few block times; the helper may have lost its core).
_PATIENCE = 20_000

# a block's status: the helper is computing it (0), copying it in (1), done (2); the caller
# took it over (3) or computed it (4). state[0]: next block to claim; state[1]: helper failed
_COMPUTING, _COPYING, _COPIED, _TAKEN, _OWN = 0, 1, 2, 3, 4


@nb.njit(cache=True, nogil=True)
def _predict_score_blocks(state, status, helper, h_new, h_local, h_sums, h_log_w, poses, noise,
                          rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s, rotate, resolution,
                          beams, codes, lut, rows, cols, new, local, sums, prior, amcl,
                          temperature, log_w):
    """Claim blocks of :data:`BLOCK_PARTICLES` particles from a counter shared by the two
    threads and run :func:`_predict_score_range` on each.

    The helper computes a block into its own arrays (``h_*``) and copies it into the outputs
    only if the caller has not taken the block over. The caller, once no block is left to
    claim, waits a little for the helper's block in progress and otherwise computes it itself;
    so it never waits for a helper that the machine does not run, and no thread writes the
    outputs after the caller returns. Every particle's values come from the same arithmetic
    whichever thread computes them (the same bits). Returns False if the helper failed."""
    n = poses.shape[0]
    n_blocks = status.shape[0]
    while True:
        b = _fetch_add(state, 0, 1)
        if b >= n_blocks:
            break
        lo = b * BLOCK_PARTICLES
        hi = min(lo + BLOCK_PARTICLES, n)
        if not helper:
            _predict_score_range(lo, hi, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy,
                                 yaw, c, s, rotate, resolution, beams, codes, lut, rows, cols,
                                 new, local, sums, prior, amcl, temperature, log_w)
            status[b] = _OWN
            continue
        m = hi - lo
        _predict_score_range(0, m, poses[lo:hi], noise[:, lo:hi], rot1, trans, rot2, s1, st,
                             s2, ox, oy, yaw, c, s, rotate, resolution, beams, codes, lut, rows,
                             cols, h_new, h_local, h_sums, prior[lo:hi], amcl, temperature,
                             h_log_w)
        if _compare_swap(status, b, _COMPUTING, _COPYING) == _COMPUTING:
            for i in range(m):
                new[lo + i, 0] = h_new[i, 0]
                new[lo + i, 1] = h_new[i, 1]
                new[lo + i, 2] = h_new[i, 2]
                local[lo + i, 0] = h_local[i, 0]
                local[lo + i, 1] = h_local[i, 1]
                local[lo + i, 2] = h_local[i, 2]
                sums[lo + i] = h_sums[i]
            if prior.shape[0] > 0:
                for i in range(m):
                    log_w[lo + i] = h_log_w[i]
            _store(status, b, _COPIED)
    if helper:
        return True
    for b in range(n_blocks):  # the helper's blocks
        if status[b] == _OWN:
            continue
        tries = 0
        while _load(status, b) == _COMPUTING and tries < _PATIENCE:
            tries += 1
        if _compare_swap(status, b, _COMPUTING, _TAKEN) == _COMPUTING:
            lo = b * BLOCK_PARTICLES
            _predict_score_range(lo, min(lo + BLOCK_PARTICLES, n), poses, noise, rot1, trans,
                                 rot2, s1, st, s2, ox, oy, yaw, c, s, rotate, resolution, beams,
                                 codes, lut, rows, cols, new, local, sums, prior, amcl,
                                 temperature, log_w)
            continue
        while _load(status, b) != _COPIED:  # a copy of 64 particles in progress
            if _load(state, 1) != 0:
                return False
    return True


#: From this many particles the fused step always shares its motion and beam sums with a
#: helper thread (when numba is allowed more than one thread). The split does not change a
#: bit of the results, only the time (docs/localization.md, "Speed").
PARALLEL_MIN_PARTICLES = 5000
#: From this many (and below :data:`PARALLEL_MIN_PARTICLES`) it shares them while the helper
#: has been getting a core: its share of the blocks of recent shared steps at least
#: :data:`_MIN_SHARE`; otherwise one step in :data:`_PROBE_EVERY` finds out again. On a
#: loaded machine the helper takes ~1 % of the blocks and the hand-off costs a small step
#: 3-10 %; on a free core it takes about half.
SHARED_MIN_PARTICLES = 1000
_MIN_SHARE = 0.2
_PROBE_EVERY = 32
#: The helper's share of the blocks (a running mean over shared steps) and the small steps
#: run alone since the last probe; racy between threads, harmless (a timing choice only).
_share = [0.5, 0]


def use_threads(n: int) -> bool:
    """Whether the fused step of ``n`` particles offers half its blocks to the helper thread:
    more than one numba thread and at least :data:`PARALLEL_MIN_PARTICLES` particles, or at
    least :data:`SHARED_MIN_PARTICLES` while the helper has been getting a core."""
    if n < SHARED_MIN_PARTICLES and n < PARALLEL_MIN_PARTICLES or nb.get_num_threads() < 2:
        return False
    if n >= PARALLEL_MIN_PARTICLES or _share[0] >= _MIN_SHARE:
        return True
    _share[1] += 1
    if _share[1] >= _PROBE_EVERY:
        _share[1] = 0
        return True
    return False


def _record_share(status: np.ndarray) -> None:
    done = float(np.count_nonzero(status == _COPIED)) / max(status.shape[0], 1)
    # the helper's share if it had the time: a step of fewer than two blocks leaves it none
    _share[0] = 0.5 * _share[0] + 0.5 * min(1.0, 2.0 * done)


def _lower_priority() -> None:
    """Give the calling thread the lowest nice value (19, Linux: per thread). Woken by a step,
    a normal thread preempts the thread that woke it when no core is free (that thread then
    waits behind the machine's other work: measured, the step's median time doubled at load
    12); a nice-19 thread does not, and still runs at once on a free core (where it helps).
    The idle scheduling class would be starved longer, and a starved helper that waits for
    the GIL can make the caller wait at a forced GIL switch."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (OSError, AttributeError):  # not permitted or not supported: a normal thread
        pass


class _Helper:
    """One persistent thread that joins the calling thread's blocks.

    The calling thread hands a step over through a queue and starts on the blocks at once; the
    helper, once woken, claims blocks from the same counter. The caller never waits for the
    helper to wake: when the machine gives the helper no core, the caller does every block
    itself (and the helper, when it runs, finds none left), and otherwise waits at most for
    the helper's block in progress. Between steps the helper sleeps in the queue (no spinning:
    on a loaded machine a spinning worker takes the core the step waits for). Several threads
    may hand steps over at once: each has its own counter.
    """

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self.error: BaseException | None = None
        self._new = np.empty((BLOCK_PARTICLES, 3))  # the helper's own block arrays
        self._local = np.empty((BLOCK_PARTICLES, 3))
        self._sums = np.empty(BLOCK_PARTICLES)
        self._log_w = np.empty(BLOCK_PARTICLES)
        threading.Thread(target=self._run, name="lmplace-step", daemon=True).start()

    def _run(self) -> None:
        _lower_priority()
        while True:
            state, status, args = self._jobs.get()
            try:
                _helper_blocks(state, status, self._new, self._local, self._sums, self._log_w,
                               *args)
            except BaseException as exc:  # noqa: BLE001 -- the caller raises it
                self.error = exc
                state[1] = 1

    def submit(self, state: np.ndarray, status: np.ndarray, args: tuple) -> None:
        self._jobs.put((state, status, args))


_HELPER: _Helper | None = None
_HELPER_LOCK = threading.Lock()


def _reset_helper() -> None:
    global _HELPER, _HELPER_LOCK  # noqa: PLW0603
    _HELPER = None
    _HELPER_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_reset_helper)  # a forked child has none of the threads


def _helper() -> _Helper:
    global _HELPER  # noqa: PLW0603
    helper = _HELPER
    if helper is None:
        with _HELPER_LOCK:
            if _HELPER is None:
                _HELPER = _Helper()
            helper = _HELPER
    return helper


_NO_BLOCK = (np.empty((BLOCK_PARTICLES, 3)), np.empty(BLOCK_PARTICLES))  # the caller's h_*
#: Atomic reads the helper waits for the caller's normals (``state[2]``) before it gives up on
#: the step (a caller that lost its core; the caller then computes every block).
_READY_PATIENCE = 2_000_000
_WAITING, _READY, _ABORTED = 0, 1, 2


@nb.njit(cache=True, nogil=True)
def _helper_blocks(state, status, h_new, h_local, h_sums, h_log_w, poses, noise, rot1, trans,
                   rot2, s1, st, s2, ox, oy, yaw, c, s, rotate, resolution, beams, codes, lut,
                   rows, cols, new, local, sums, prior, amcl, temperature, log_w):
    """The helper's part of a step handed over before its normals were drawn: wait for
    ``state[2]`` to say they are (a bounded number of reads), then
    :func:`_predict_score_blocks`."""
    tries = 0
    while _load(state, 2) == _WAITING:
        tries += 1
        if tries > _READY_PATIENCE:
            return True
    if _load(state, 2) != _READY:
        return True
    return _predict_score_blocks(state, status, True, h_new, h_local, h_sums, h_log_w, poses,
                                 noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s, rotate,
                                 resolution, beams, codes, lut, rows, cols, new, local, sums,
                                 prior, amcl, temperature, log_w)


def _predict_score_shared(args: tuple, draw=None) -> None:
    """:func:`_predict_score_blocks` on this thread with the helper joining in. ``draw``: a
    callable filling the normals (``args[1]``), run after the hand-off so that the helper
    wakes meanwhile."""
    helper = _helper()
    n = args[0].shape[0]
    state = np.zeros(3, np.int64)
    state[2] = _WAITING if draw is not None else _READY
    status = np.zeros((n + BLOCK_PARTICLES - 1) // BLOCK_PARTICLES, np.int64)
    helper.submit(state, status, args)
    if draw is not None:
        try:
            draw()
        except BaseException:
            state[2] = _ABORTED
            raise
        state[2] = _READY
    if not _predict_score_blocks(state, status, False, _NO_BLOCK[0], _NO_BLOCK[0],
                                 _NO_BLOCK[1], _NO_BLOCK[1], *args):
        error, helper.error = helper.error, None
        raise RuntimeError("the filter step's helper thread failed") from error
    _record_share(status)


_NO_PRIOR = np.empty(0)


def predict_and_score(rng: np.random.Generator, poses: np.ndarray, parts: tuple[float, ...],
                      frame: tuple, beams: BeamBatch, table: TermTable, buffers: StepBuffers
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Move ``poses`` ``(P, 3)`` (C-contiguous float64) by the differential motion ``parts``
    (``rot1, trans, rot2, s_rot1, s_trans, s_rot2``) with normals from ``rng``, then sum the
    tabulated values of ``beams`` from the moved poses.

    ``frame`` is the raster's ``(origin_x, origin_y, yaw, cos_yaw, sin_yaw, rotate,
    resolution)`` as :func:`lmplace.sensing._kernels.local_poses` passes it. Returns the new
    poses (a fresh array) and the sums (``buffers.sums``, overwritten by the next step); the
    correction is the caller's (:func:`predict_and_weigh` is this step with it compiled).
    From :data:`PARALLEL_MIN_PARTICLES` particles the work after the normals runs on two
    threads.
    """
    n = poses.shape[0]
    buffers.ensure(n)
    noise = bulk_standard_normal(rng, (3, n), buffers.noise)
    coded = coded_table(table)
    new = np.empty((n, 3))
    # an empty prior: the kernels skip the log-weights
    args = (poses, noise, *parts, *frame, beams, coded.codes, coded.lut, table.rows,
            table.cols, new, buffers.local, buffers.sums, _NO_PRIOR, False, 1.0, _NO_PRIOR)
    if use_threads(n):
        _predict_score_shared(args)
    else:
        _predict_score_range(0, n, *args)
    return new, buffers.sums


# -- the correction and the systematic resampling, compiled (the common configuration) ----------
# numpy's sums of a contiguous float64 array are pairwise (``pairwise_sum`` in numpy's
# ``loops_utils.h``: eight running sums over blocks of at most 128, halves split at a multiple
# of 8); :func:`_pairwise_sum` is that order, so that the compiled correction gives
# ``np.sum``'s bits (tested against it on every length up to a few blocks and beyond).
_PW_BLOCK = 128


@nb.njit(cache=True, nogil=True, inline="always")
def _block_sum(a, lo, n):
    """numpy's ``pairwise_sum`` on at most ``_PW_BLOCK`` values."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@nb.njit(cache=True, nogil=True)
def _pairwise_sum(a, lo, n):
    """numpy's recursion (halves split at a multiple of 8, blocks of at most 128) walked
    with an explicit stack, left half before right, ``left + right`` at each node."""
    if n <= _PW_BLOCK:
        return _block_sum(a, lo, n)
    frames_lo = np.empty(64, np.int64)
    frames_n = np.empty(64, np.int64)
    frames_stage = np.empty(64, np.int64)
    values = np.empty(64)
    top = 0
    n_values = 0
    frames_lo[0], frames_n[0], frames_stage[0] = lo, n, 0
    while top >= 0:
        f_lo, f_n = frames_lo[top], frames_n[top]
        if f_n <= _PW_BLOCK:
            values[n_values] = _block_sum(a, f_lo, f_n)
            n_values += 1
            top -= 1
            continue
        half = f_n // 2
        half -= half % 8
        stage = frames_stage[top]
        frames_stage[top] = stage + 1
        if stage == 0:
            top += 1
            frames_lo[top], frames_n[top], frames_stage[top] = f_lo, half, 0
        elif stage == 1:
            top += 1
            frames_lo[top], frames_n[top], frames_stage[top] = f_lo + half, f_n - half, 0
        else:
            n_values -= 1
            values[n_values - 1] = values[n_values - 1] + values[n_values]
            top -= 1
    return values[0]


def pairwise_sum(a: np.ndarray) -> float:
    """``np.sum(a)`` of a 1-D contiguous float64 array in numpy's pairwise order (compiled)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    return float(_pairwise_sum(a, 0, a.shape[0]))


@nb.njit(cache=True, nogil=True)
def _normalize(log_w, w, scratch):
    """Unnormalized log-weights ``log_w`` normalized in place by
    :func:`lmplace.localization.mcl.logsumexp`'s algorithm, the weights into ``w`` and
    ``N_eff``. Returns ``(ok, n_eff)``; ``ok`` is False (nothing to trust in the outputs)
    when the normalizer is not finite or a log-weight is NaN: the caller then takes the
    Python path."""
    n = log_w.shape[0]
    a_max = log_w[0]
    for i in range(1, n):
        v = log_w[i]
        if v != v:
            return False, 0.0
        if v > a_max:
            a_max = v
    if not (math.isfinite(a_max)):
        return False, 0.0
    m = 0
    for i in range(n):
        if log_w[i] == a_max:
            m += 1
            scratch[i] = 0.0  # exp(-inf): the maxima are counted apart
        else:
            scratch[i] = math.exp(log_w[i] - a_max)
    s = _pairwise_sum(scratch, 0, n)
    if s != 0:
        s = s / m
    total = math.log1p(s) + math.log(m) + a_max
    if not math.isfinite(total):
        return False, 0.0
    for i in range(n):
        log_w[i] = log_w[i] - total
        w[i] = math.exp(log_w[i])
        scratch[i] = w[i] * w[i]
    return True, 1.0 / _pairwise_sum(scratch, 0, n)


@nb.njit(cache=True, nogil=True)
def _weigh(prior, sums, amcl, temperature, log_w, w, scratch):
    """:meth:`MonteCarloLocalizer._weigh`'s arithmetic up to the resampling decision:
    :func:`_log_weight_terms` then :func:`_normalize`."""
    _log_weight_terms(0, prior.shape[0], prior, sums, amcl, temperature, log_w)
    return _normalize(log_w, w, scratch)


def weigh(prior: np.ndarray, sums: np.ndarray, combination: str, temperature: float,
          buffers: StepBuffers) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The compiled correction of the beam ``sums``: ``(log_w, w, n_eff)`` (fresh arrays; the
    caller keeps them) or None when the Python path must decide (a normalizer that is not
    finite, NaN)."""
    n = prior.shape[0]
    log_w = np.empty(n)
    w = np.empty(n)
    if buffers.scratch.shape[0] != n:
        buffers.scratch = np.empty(n)
    ok, n_eff = _weigh(prior, sums, combination == "amcl", float(temperature), log_w, w,
                       buffers.scratch)
    return (log_w, w, float(n_eff)) if ok else None


@nb.njit(cache=True, nogil=True)
def _systematic_take(particles, w, u, scratch, out):
    """:func:`lmplace.localization.resample.systematic_indices` of ``w / sum(w)`` (pairwise
    sum, then ``np.cumsum``'s running sum) and the gather of the chosen particles."""
    n = w.shape[0]
    total = _pairwise_sum(w, 0, n)
    acc = 0.0
    for i in range(n):
        acc += w[i] / total
        scratch[i] = acc
    j = 0
    for i in range(n):
        pos = (u + i) / n
        while j < n - 1 and not pos < scratch[j]:
            j += 1
        out[i, 0] = particles[j, 0]
        out[i, 1] = particles[j, 1]
        out[i, 2] = particles[j, 2]


def systematic_take(particles: np.ndarray, w: np.ndarray, u: float,
                    buffers: StepBuffers) -> np.ndarray:
    """The particles systematic resampling with the uniform ``u`` draws from weights ``w``
    (normalized again, as :meth:`MonteCarloLocalizer.resample` does), a fresh array."""
    n = w.shape[0]
    if buffers.scratch.shape[0] != n:
        buffers.scratch = np.empty(n)
    out = np.empty((n, 3))
    _systematic_take(particles, w, float(u), buffers.scratch, out)
    return out


# -- one compiled call per step (the serial path) -----------------------------------------------
@nb.njit(cache=True, nogil=True)
def _scan_beams(ranges, bearings, landmark, idx, resolution, plane, off_range, off_landmark):
    """:func:`lmplace.sensing._kernels.beam_batch` of the beams ``idx`` of a scan with a
    finite range: the same divisions and libm ``cos``/``sin`` (numpy's on this machine, as the
    motion model's), so the same arrays."""
    k = 0
    for j in range(idx.shape[0]):
        if math.isfinite(ranges[idx[j]]):
            k += 1
    r_cells = np.empty(k)
    cos_b = np.empty(k)
    sin_b = np.empty(k)
    offset = np.empty(k, np.int64)
    off_value = np.empty(k)
    i = 0
    for j in range(idx.shape[0]):
        b = idx[j]
        r = ranges[b]
        if not math.isfinite(r):
            continue
        r_cells[i] = r / resolution
        cos_b[i] = math.cos(bearings[b])
        sin_b[i] = math.sin(bearings[b])
        offset[i] = plane if landmark[b] else 0
        off_value[i] = off_landmark if landmark[b] else off_range
        i += 1
    return BeamBatch(r_cells, cos_b, sin_b, offset, off_value)


def scan_beams(scan, idx: np.ndarray, resolution_m: float, table: TermTable) -> BeamBatch:
    """The :class:`~lmplace.sensing._kernels.BeamBatch` of ``scan``'s beams ``idx`` (those with
    a finite range) in one compiled call: what ``beam_batch`` makes of the selected beams."""
    return _scan_beams(np.asarray(scan.ranges, dtype=np.float64),
                       np.asarray(scan.bearings_rad, dtype=np.float64),
                       np.asarray(scan.landmark, dtype=np.bool_),
                       np.asarray(idx, dtype=np.int64), float(resolution_m),
                       table.rows * table.cols, float(table.off_range),
                       float(table.off_landmark))


@nb.njit(cache=True, nogil=True)
def _predict_weigh_serial(poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                          rotate, resolution, beams, codes, lut, rows, cols, new, local, sums,
                          prior, amcl, temperature, log_w, w, scratch):
    """:func:`_predict_score_range` over every particle then :func:`_normalize`: the whole
    serial step up to the resampling decision in one call."""
    _predict_score_range(0, poses.shape[0], poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy,
                         yaw, c, s, rotate, resolution, beams, codes, lut, rows, cols, new,
                         local, sums, prior, amcl, temperature, log_w)
    return _normalize(log_w, w, scratch)


def predict_and_weigh(rng: np.random.Generator, poses: np.ndarray, parts: tuple[float, ...],
                      frame: tuple, beams: BeamBatch, table: TermTable, buffers: StepBuffers,
                      prior: np.ndarray, amcl: bool, temperature: float, reuse: bool
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """:func:`predict_and_score` with the correction (``prior`` the log-weights ``(P,)``,
    float64) then its normalization: ``(new, log_w, w, n_eff, ok)``, ``ok`` False when the
    normalizer is not finite, as :func:`weigh`'s None (the beam sums are then in
    ``buffers.sums``). One compiled call
    below :func:`use_threads`' count. ``reuse``: the step resamples (the caller knows before),
    so the moved particles, log-weights and weights go to ``buffers`` (no allocation);
    otherwise they are fresh arrays."""
    n = poses.shape[0]
    buffers.ensure(n)
    coded = coded_table(table)
    if reuse and poses is not buffers.moved and prior is not buffers.log_w:
        new, log_w, w = buffers.moved, buffers.log_w, buffers.w
        w.flags.writeable = True  # the filter exposed it read-only during the last step
    else:
        new, log_w, w = np.empty((n, 3)), np.empty(n), np.empty(n)
    if prior.shape != (n,):
        raise ValueError(f"prior log-weights must have shape ({n},), got {prior.shape}")
    if use_threads(n):
        _predict_score_shared((poses, buffers.noise, *parts, *frame, beams, coded.codes,
                               coded.lut, table.rows, table.cols, new, buffers.local,
                               buffers.sums, prior, amcl, temperature, log_w),
                              lambda: bulk_standard_normal(rng, (3, n), buffers.noise))
        ok, n_eff = _normalize(log_w, w, buffers.scratch)
    else:
        noise = bulk_standard_normal(rng, (3, n), buffers.noise)
        ok, n_eff = _predict_weigh_serial(poses, noise, *parts, *frame, beams, coded.codes,
                                          coded.lut, table.rows, table.cols, new, buffers.local,
                                          buffers.sums, prior, amcl, temperature, log_w, w,
                                          buffers.scratch)
    return new, log_w, w, n_eff, ok


@nb.njit(cache=True, nogil=True)
def _systematic_take_seeded(particles, w, seed, scratch, out):
    _systematic_take(particles, w, _legacy_uniforms(seed, 1)[0], scratch, out)


def systematic_take_seeded(particles: np.ndarray, w: np.ndarray, seed: int,
                           buffers: StepBuffers) -> np.ndarray:
    """:func:`systematic_take` with the uniform
    :func:`lmplace.localization.resample.legacy_uniforms` makes of ``seed`` (``[0, 2**32)``),
    in one compiled call."""
    n = w.shape[0]
    if buffers.scratch.shape[0] != n:
        buffers.scratch = np.empty(n)
    out = np.empty((n, 3))
    _systematic_take_seeded(particles, w, np.uint64(seed), buffers.scratch, out)
    return out


@nb.njit(cache=True, nogil=True)
def _mean_pose_sums(particles, w, scratch):
    """``sum(w x)``, ``sum(w y)``, ``sum(w sin th)``, ``sum(w cos th)``, each product array
    summed in numpy's pairwise order (:func:`_pairwise_sum`): what ``np.add.reduce(w * x)``
    gives, with libm ``sin``/``cos`` (numpy's on this machine, as the motion model's; one
    loop computes both, which LLVM merges into one ``sincos`` call)."""
    n = w.shape[0]
    out = np.empty(4)
    for j in range(2):
        for i in range(n):
            scratch[i] = w[i] * particles[i, j]
        out[j] = _pairwise_sum(scratch, 0, n)
    cos_part = np.empty(n)
    for i in range(n):
        th = particles[i, 2]
        scratch[i] = w[i] * math.sin(th)
        cos_part[i] = w[i] * math.cos(th)
    out[2] = _pairwise_sum(scratch, 0, n)
    out[3] = _pairwise_sum(cos_part, 0, n)
    return out


def mean_pose(particles: np.ndarray, w: np.ndarray, buffers: StepBuffers) -> np.ndarray:
    """The weighted mean pose ``(3,)`` of :meth:`MonteCarloLocalizer.estimate` (``"mean"``) in
    one compiled call: the same sums bit for bit, the heading by Python's ``math.atan2`` of
    them as there."""
    n = w.shape[0]
    if buffers.scratch.shape[0] != n:
        buffers.scratch = np.empty(n)
    x, y, s, c = _mean_pose_sums(np.ascontiguousarray(particles, dtype=np.float64),
                                 np.ascontiguousarray(w, dtype=np.float64), buffers.scratch)
    return np.array([x, y, math.atan2(s, c)])
