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

import numba as nb
import numpy as np

from lmplace.localization.motion import MIN_TRANS_M, _move
from lmplace.sensing._kernels import (
    BeamBatch,
    TermTable,
    _gather_sum,
    _gather_sum_serial,
    _local_poses,
    use_parallel,
)

__all__ = ["StepBuffers", "predict_and_score", "thrun_parts"]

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
    """Scratch arrays of the fused step, kept between steps and resized when the particle
    count changes (KLD sampling): raster-frame poses ``(P, 3)`` and beam sums ``(P,)``."""

    def __init__(self) -> None:
        self.local = np.empty((0, 3))
        self.sums = np.empty(0)

    def ensure(self, n: int) -> None:
        if len(self.sums) != n:
            self.local = np.empty((n, 3))
            self.sums = np.empty(n)


@nb.njit(cache=True, nogil=True)
def _predict_score_serial(rng, poses, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                          rotate, resolution, beams, table, new, local, sums):
    noise = rng.standard_normal((3, poses.shape[0]))
    _move(poses, noise, rot1, trans, rot2, s1, st, s2, new)
    _local_poses(new, ox, oy, yaw, c, s, rotate, resolution, local)
    _gather_sum_serial(local, beams, table, sums)


@nb.njit(cache=True, nogil=True)
def _predict_score_parallel(rng, poses, rot1, trans, rot2, s1, st, s2, ox, oy, yaw, c, s,
                            rotate, resolution, beams, table, new, local, sums):
    noise = rng.standard_normal((3, poses.shape[0]))
    _move(poses, noise, rot1, trans, rot2, s1, st, s2, new)
    _local_poses(new, ox, oy, yaw, c, s, rotate, resolution, local)
    _gather_sum(local, beams, table, sums)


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
    new = np.empty((n, 3))
    kernel = _predict_score_parallel if use_parallel(n) else _predict_score_serial
    kernel(rng, poses, *parts, *frame, beams, table, new, buffers.local, buffers.sums)
    return new, buffers.sums
