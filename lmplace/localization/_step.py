"""The filter step's fused compiled path: motion sample, raster frame and beam sum in one call.

:meth:`lmplace.localization.mcl.MonteCarloLocalizer.step` with odometry and a scan, a
differential motion model (Thrun's, nav2's or ROS 1's) and the likelihood-field sensor on
distance rasters runs :func:`predict_and_score` instead of ``predict`` then ``correct``'s
scoring: one compiled call draws the ``(3, P)`` normals from the filter's Generator, moves the
particles (:func:`lmplace.localization.motion._move`), puts them in the raster's frame
(:func:`lmplace.sensing._kernels._local_poses`) and sums the tabulated beam values
(:func:`lmplace.sensing._kernels._pose_sum`, serial below
:data:`~lmplace.sensing._kernels.PARALLEL_MIN_POSES` particles, parallel above). The scratch
arrays (raster-frame poses, sums) live in a :class:`StepBuffers` reused from step to step; the
new particles are a fresh array (callers may keep the old ones). Each part is the unfused
code's own compiled function, so the fused step gives the unfused step's particles and weights
bit for bit (``tests/localization/test_compiled_step.py``), and that one the plain numpy
reference's.

The fixed costs of a step are what this removes at a few thousand particles (docs/localization.md,
"Speed"): the Python between the parts, a numpy round trip per scalar of the motion
decomposition, re-validating the selected beams, allocating scratch per step, and starting
the worker threads for too few particles.
"""

from __future__ import annotations

import math
import weakref
from typing import NamedTuple

import numba as nb
import numpy as np

from lmplace.localization._normals import bulk_standard_normal
from lmplace.localization.motion import MIN_TRANS_M, _move_one
from lmplace.sensing._kernels import (
    BeamBatch,
    TermTable,
    use_parallel,
)

__all__ = ["CodedTable", "StepBuffers", "coded_table", "predict_and_score", "thrun_parts"]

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
    if coded is None or coded.codes.shape != table.values.shape:
        bits = table.values.view(np.int64)
        uniq, inverse = np.unique(bits, return_inverse=True)
        if len(uniq) <= 2**16:
            coded = CodedTable(inverse.astype(np.uint16).reshape(-1),
                               np.ascontiguousarray(uniq.view(np.float64)))
        else:
            coded = CodedTable(np.arange(len(bits), dtype=np.uint32), table.values)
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
                v = lut[codes[beams.offset[k] + row * cols + col]]
        acc += v
    return acc


@nb.njit(fastmath=True, cache=True, nogil=True, boundscheck=False)
def _gather_coded_serial(local, beams, codes, lut, rows, cols, out):
    for p in range(local.shape[0]):
        out[p] = _pose_sum_coded(local[p, 0], local[p, 1], local[p, 2], beams, codes, lut,
                                 rows, cols)


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True, boundscheck=False)
def _gather_coded_parallel(local, beams, codes, lut, rows, cols, out):
    for p in nb.prange(local.shape[0]):
        out[p] = _pose_sum_coded(local[p, 0], local[p, 1], local[p, 2], beams, codes, lut,
                                 rows, cols)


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


@nb.njit(cache=True, nogil=True)
def _predict_score_serial(poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                          rotate, resolution, beams, codes, lut, rows, cols, new, local, sums):
    for i in range(poses.shape[0]):
        _move_local_one(i, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                        rotate, resolution, new, local)
    _gather_coded_serial(local, beams, codes, lut, rows, cols, sums)


@nb.njit(cache=True, nogil=True, parallel=True)
def _predict_score_parallel(poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                            rotate, resolution, beams, codes, lut, rows, cols, new, local,
                            sums):
    for i in nb.prange(poses.shape[0]):
        _move_local_one(i, poses, noise, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                        rotate, resolution, new, local)
    _gather_coded_parallel(local, beams, codes, lut, rows, cols, sums)


def predict_and_score(rng: np.random.Generator, poses: np.ndarray, parts: tuple[float, ...],
                      frame: tuple, beams: BeamBatch, table: TermTable,
                      buffers: StepBuffers) -> tuple[np.ndarray, np.ndarray]:
    """Move ``poses`` ``(P, 3)`` (C-contiguous float64) by the differential motion ``parts``
    (``rot1, trans, rot2, s_rot1, s_trans, s_rot2``) with normals from ``rng``, then sum the
    tabulated values of ``beams`` from the moved poses.

    ``frame`` is the raster's ``(origin_x, origin_y, yaw, cos_yaw, sin_yaw, rotate,
    resolution)`` as :func:`lmplace.sensing._kernels.local_poses` passes it. Returns the new
    poses (a fresh array) and the sums (``buffers.sums``, overwritten by the next step).
    """
    n = poses.shape[0]
    buffers.ensure(n)
    noise = bulk_standard_normal(rng, (3, n), buffers.noise)
    coded = coded_table(table)
    new = np.empty((n, 3))
    kernel = _predict_score_parallel if use_parallel(n) else _predict_score_serial
    kernel(poses, noise, *parts, *frame, beams, coded.codes, coded.lut, table.rows, table.cols,
           new, buffers.local, buffers.sums)
    return new, buffers.sums
