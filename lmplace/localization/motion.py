"""Odometry motion model: Thrun's ``sample_motion_model_odometry``.

The odometry increment ``u = (dx, dy, dtheta)`` is the motion between two odometry readings in
the robot frame of the first (``prev⁻¹ ∘ cur``). It is decomposed into a first rotation, a
translation and a second rotation (Probabilistic Robotics, sec. 5.4)::

    trans = hypot(dx, dy)
    rot1  = atan2(dy, dx)          (0 when trans < MIN_TRANS_M)
    rot2  = dtheta - rot1

and each part is perturbed by zero-mean Gaussian noise whose *variance* is (table 5.6)::

    var(rot1)  = a1 rot1² + a2 trans²
    var(trans) = a3 trans² + a4 (rot1² + rot2²)
    var(rot2)  = a1 rot2² + a2 trans²

Units: ``a1`` rad²/rad², ``a2`` rad²/m², ``a3`` m²/m², ``a4`` m²/rad².

Defaults (:data:`DEFAULT_ALPHAS` = ``(0.05, 0.05, 0.05, 0.05)``): a 1 m step gets about
0.22 m and 0.22 rad (13°) of standard deviation, a 90° turn in place 0.35 rad (20°) -- broad
enough to cover the drift of the Radish logs (3-9 cm per scan) and the simulated odometry noise
of :mod:`lmplace.localization.trajectories` (which uses the same model) without making position
tracking sloppy.

:func:`sample_motion_model_odometry` is compiled; :func:`sample_motion_model_odometry_numpy` is
its vectorized reference, equal bit for bit for the same generator state.

nav2_amcl's models (``motion_model`` of the filter; ``--amcl-params``, ``--preset amcl``):
:func:`sample_nav2_differential` (the same decomposition, but ``rot1 = 0`` below
:data:`NAV2_MIN_TRANS_M` and the rotation noise from ``min(|rot|, |rot − π|)``, so that a
backward step is as certain as a forward one) and :func:`sample_nav2_omni` (translation along the
increment's bearing, a turn and a sideways strafe, with ``alpha5``). Both are tested against
transcriptions of nav2's ``odometryUpdate`` (``tests/localization/test_nav2_parity.py``).

ROS 1 amcl's ``odom_model_type`` ``diff-corrected`` and ``omni-corrected`` are these two models;
its ``diff`` and ``omni`` (ROS 1's default is ``diff``) are the older forms that pass each
*variance* expression to the Gaussian as its standard deviation (no square root), and ``omni``
also pairs the alphas differently: :func:`sample_ros1_diff`, :func:`sample_ros1_omni`
(``ros1-diff``, ``ros1-omni``; tested against transcriptions of ROS 1's ``amcl_odom.cpp`` in
``tests/localization/test_ros1_amcl.py``). A 1 m step at alpha 0.2 gets 0.2 m of translation
noise from ``diff`` against 0.45 m from ``diff-corrected``; a 0.2 m step 0.008 m against 0.089 m.

References
----------
S. Thrun, W. Burgard, D. Fox, *Probabilistic Robotics*, MIT Press 2005, table 5.6.
nav2_amcl, ``DifferentialMotionModel`` and ``OmniMotionModel`` (``odometryUpdate``).
ROS 1 navigation, ``amcl/src/amcl/sensors/amcl_odom.cpp`` (``AMCLOdom::UpdateAction``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# Pose maths lives in lmplace.geometry (below maps in the layer order, docs/design.md
# section 6); re-exported here for existing imports.
from lmplace.geometry import compose_pose, relative_pose, wrap_angle  # noqa: F401

#: Default ``(alpha1, alpha2, alpha3, alpha4)``.
DEFAULT_ALPHAS: tuple[float, float, float, float] = (0.05, 0.05, 0.05, 0.05)
#: Below this translation (metres) the first rotation is taken as 0 (its direction is noise).
MIN_TRANS_M = 1e-6
#: nav2's threshold for the same (``DifferentialMotionModel::odometryUpdate``: in-place turns).
NAV2_MIN_TRANS_M = 0.01
#: Motion models of :class:`~lmplace.localization.mcl.MonteCarloLocalizer` (``motion_model``):
#: Thrun's table 5.6 as above, or nav2_amcl's differential and omni models.
MOTION_MODELS = ("thrun", "nav2-differential", "nav2-omni", "ros1-diff", "ros1-omni")
#: The motion models of AMCL (nav2's and ROS 1's): a log trial with one of them integrates scans
#: by AMCL's update trigger (:func:`lmplace.localization.amcl.nav2_update_indices`).
AMCL_MOTION_MODELS = ("nav2-differential", "nav2-omni", "ros1-diff", "ros1-omni")


def validate_alphas(alphas) -> np.ndarray:
    """``alphas`` as a float array of four finite values >= 0, or ValueError."""
    a = np.asarray(alphas, dtype=np.float64)
    if a.shape != (4,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"alphas must be four finite numbers >= 0, got {alphas!r}")
    return a


def decompose(odometry: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rot1, trans, rot2)`` of increments ``(..., 3)`` (robot frame of the previous pose)."""
    u = np.asarray(odometry, dtype=np.float64)
    dx, dy, dth = u[..., 0], u[..., 1], u[..., 2]
    trans = np.hypot(dx, dy)
    rot1 = np.where(trans < MIN_TRANS_M, 0.0, np.arctan2(dy, dx))
    rot2 = wrap_angle(dth - rot1)
    return rot1, trans, rot2


def compose(rot1, trans, rot2) -> np.ndarray:
    """Inverse of :func:`decompose`: increments ``(..., 3)``."""
    rot1, trans, rot2 = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                              for v in (rot1, trans, rot2)))
    return np.stack([trans * np.cos(rot1), trans * np.sin(rot1), wrap_angle(rot1 + rot2)], -1)


def motion_std(rot1, trans, rot2, alphas=DEFAULT_ALPHAS):
    """Standard deviations ``(s_rot1, s_trans, s_rot2)`` of the three motion parts."""
    a1, a2, a3, a4 = validate_alphas(alphas)
    r1, t, r2 = (np.asarray(v, dtype=np.float64) for v in (rot1, trans, rot2))
    s_rot1 = np.sqrt(a1 * r1 * r1 + a2 * t * t)
    s_trans = np.sqrt(a3 * t * t + a4 * (r1 * r1 + r2 * r2))
    s_rot2 = np.sqrt(a1 * r2 * r2 + a2 * t * t)
    return s_rot1, s_trans, s_rot2


def _increment_parts(odometry, alphas) -> tuple[float, ...]:
    """``(rot1, trans, rot2, s_rot1, s_trans, s_rot2)`` of one increment, or ValueError."""
    u = np.asarray(odometry, dtype=np.float64)
    if u.shape != (3,) or not np.all(np.isfinite(u)):
        raise ValueError(f"odometry must be three finite numbers, got {odometry!r}")
    rot1, trans, rot2 = (float(v) for v in decompose(u))
    return (rot1, trans, rot2) + tuple(float(v) for v in motion_std(rot1, trans, rot2, alphas))


def sample_motion_model_odometry(poses: np.ndarray, odometry: np.ndarray,
                                 rng: np.random.Generator,
                                 alphas=DEFAULT_ALPHAS) -> np.ndarray:
    """Sample successor poses ``(P, 3)`` of ``poses`` ``(P, 3)`` given one odometry increment.

    The compiled form of :func:`sample_motion_model_odometry_numpy` (the reference): the same
    normal draws from ``rng`` (one ``(3, P)`` block) and the same floating-point operations in
    the same order (the draws by :func:`standard_normal`), so the poses are bit for bit those
    of the reference (``tests/localization/test_compiled_step.py``).

    Parameters
    ----------
    poses : ndarray, shape (P, 3)
        ``x, y, theta`` in the map frame (metres, radians).
    odometry : array_like, shape (3,)
        ``(dx, dy, dtheta)`` in the robot frame of the previous odometry pose.
    rng : numpy.random.Generator
        Source of the noise.
    alphas : sequence of 4 floats
        Noise parameters ``a1..a4`` (module docstring).

    Returns
    -------
    ndarray, shape (P, 3)
        New poses, heading wrapped to ``[-pi, pi)``.

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics* (2005), table 5.6.
    """
    return _sample_differential(poses, rng, lambda: _increment_parts(odometry, alphas))


def standard_normal(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """``rng.standard_normal(shape)``: the same values from the same bit-generator words,
    leaving ``rng`` in the same state, several times faster -- for PCG64 (``default_rng``)
    numpy's ziggurat on a block of raw words
    (:func:`lmplace.localization._normals.bulk_standard_normal`), for other bit generators
    numba's port of it (tested equal to numpy's in ``tests/localization/test_compiled_step.py``)."""
    from lmplace.localization._normals import bulk_standard_normal

    return bulk_standard_normal(rng, shape)


def sample_motion_model_odometry_numpy(poses: np.ndarray, odometry: np.ndarray,
                                       rng: np.random.Generator,
                                       alphas=DEFAULT_ALPHAS) -> np.ndarray:
    """Vectorized numpy reference of :func:`sample_motion_model_odometry` (same arguments)."""
    poses = np.asarray(poses, dtype=np.float64)
    rot1, trans, rot2, s1, st, s2 = _increment_parts(odometry, alphas)
    n = len(poses)
    noise = rng.standard_normal((3, n))
    r1 = rot1 - s1 * noise[0]
    t = trans - st * noise[1]
    r2 = rot2 - s2 * noise[2]
    heading = poses[:, 2] + r1
    out = np.empty_like(poses)
    out[:, 0] = poses[:, 0] + t * np.cos(heading)
    out[:, 1] = poses[:, 1] + t * np.sin(heading)
    out[:, 2] = wrap_angle(heading + r2)
    return out


@nb.njit(cache=True, nogil=True, inline="always")
def _move_one(x, y, theta, n0, n1, n2, rot1, trans, rot2, s1, st, s2):
    """One particle of :func:`_move`: ``(x, y, theta)`` moved by normals ``n0, n1, n2``
    (inlined only into functions compiled without fastmath, as :func:`_move` and the fused
    step's kernels, so that it keeps the reference's rounding)."""
    r1 = rot1 - s1 * n0
    t = trans - st * n1
    r2 = rot2 - s2 * n2
    heading = theta + r1
    shifted = heading + r2 + np.pi
    # the floored modulo returns a value already in (0, 2 pi) unchanged (fmod is exact)
    wrapped = (shifted if 0.0 < shifted < 2.0 * np.pi else shifted % (2.0 * np.pi)) - np.pi
    return x + t * math.cos(heading), y + t * math.sin(heading), wrapped


@nb.njit(cache=True, nogil=True)
def _move(poses, noise, rot1, trans, rot2, s1, st, s2, out):
    """Per particle, the reference's operations in its order (no fused multiply-add: numba
    compiles without fastmath; ``math.cos``/``sin`` are the C library's, as numpy's are here,
    and ``%`` is Python's floored modulo, as ``np.remainder``)."""
    for i in range(poses.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _move_one(
            poses[i, 0], poses[i, 1], poses[i, 2], noise[0, i], noise[1, i], noise[2, i],
            rot1, trans, rot2, s1, st, s2)


def _checked_poses(poses) -> np.ndarray:
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (P, 3), got {poses.shape}")
    return poses


def _sample_differential(poses, rng, parts) -> np.ndarray:
    """The differential models' sampling (:func:`_move`) with ``parts()``: the decomposed
    increment and its spreads, of Thrun's, nav2's or ROS 1's model (computed after the poses
    are checked)."""
    poses = _checked_poses(poses)
    noise = standard_normal(rng, (3, len(poses)))
    out = np.empty_like(poses)
    _move(poses, noise, *parts(), out)
    return out


def perturb_odometry(true_increment: np.ndarray, rng: np.random.Generator,
                     alphas=DEFAULT_ALPHAS) -> np.ndarray:
    """A noisy odometry reading ``(3,)`` of a true increment, with the motion model's noise.

    The true ``(rot1, trans, rot2)`` is perturbed by zero-mean Gaussian noise of the variances
    above (computed from the true motion), so that the true motion is, to first order, a sample
    of the motion model given the returned reading.
    """
    rot1, trans, rot2 = (float(v) for v in decompose(true_increment))
    s1, st, s2 = (float(v) for v in motion_std(rot1, trans, rot2, alphas))
    e = rng.standard_normal(3)
    return compose(rot1 + s1 * e[0], max(trans + st * e[1], 0.0), rot2 + s2 * e[2])


# -- nav2_amcl's motion models -----------------------------------------------------------------
# Written from nav2_amcl's DifferentialMotionModel / OmniMotionModel::odometryUpdate (read, not
# copied). nav2 takes its delta in the odometry frame and subtracts the previous odometry heading
# from the bearing; that equals the bearing of the robot-frame increment used here.

def angle_diff(a, b):
    """nav2's ``angleutils::angle_diff(a, b)``: ``a - b`` wrapped to ``[-pi, pi]``."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - b)


def folded(angle):
    """``min(|angle|, |angle - pi|)`` (both wrapped): the rotation noise nav2's differential
    model uses, so that driving backwards (a first rotation near ±pi) is as certain as
    driving forwards."""
    return np.minimum(np.abs(angle_diff(angle, 0.0)), np.abs(angle_diff(angle, np.pi)))


def nav2_differential_parts(odometry, alphas) -> tuple[float, ...]:
    """``(rot1, trans, rot2, s_rot1, s_trans, s_rot2)`` of nav2's differential model for one
    increment ``(dx, dy, dtheta)`` (robot frame), or ValueError.

    ``rot1 = atan2(dy, dx)`` (0 below :data:`NAV2_MIN_TRANS_M` of translation),
    ``rot2 = dtheta - rot1``; the standard deviations use the folded rotations
    ``r̃ = min(|rot|, |rot - pi|)``: ``sqrt(a1 r̃1² + a2 t²)``, ``sqrt(a3 t² + a4 r̃1² + a4 r̃2²)``,
    ``sqrt(a1 r̃2² + a2 t²)``.
    """
    u = np.asarray(odometry, dtype=np.float64)
    if u.shape != (3,) or not np.all(np.isfinite(u)):
        raise ValueError(f"odometry must be three finite numbers, got {odometry!r}")
    a1, a2, a3, a4 = validate_alphas(alphas)
    dx, dy, dth = (float(v) for v in u)
    trans = math.hypot(dx, dy)
    rot1 = 0.0 if trans < NAV2_MIN_TRANS_M else math.atan2(dy, dx)
    rot2 = float(angle_diff(dth, rot1))
    n1, n2 = float(folded(rot1)), float(folded(rot2))
    return (rot1, trans, rot2, math.sqrt(a1 * n1 * n1 + a2 * trans * trans),
            math.sqrt(a3 * trans * trans + a4 * n1 * n1 + a4 * n2 * n2),
            math.sqrt(a1 * n2 * n2 + a2 * trans * trans))


def sample_nav2_differential(poses: np.ndarray, odometry: np.ndarray, rng: np.random.Generator,
                             alphas=DEFAULT_ALPHAS) -> np.ndarray:
    """Successor poses ``(P, 3)`` under nav2_amcl's ``DifferentialMotionModel``.

    The parts and noise of :func:`nav2_differential_parts`; per particle
    ``r1 = rot1 - s_rot1·n0``, ``t = trans - s_trans·n1``, ``r2 = rot2 - s_rot2·n2`` (nav2
    subtracts its draws too) with ``n`` one ``(3, P)`` block of standard normals from ``rng``,
    then ``x += t cos(theta + r1)``, ``y += t sin(theta + r1)``, ``theta += r1 + r2`` (wrapped).

    References
    ----------
    nav2_amcl, ``DifferentialMotionModel::odometryUpdate``; Thrun, Burgard, Fox (2005), table 5.6.
    """
    return _sample_differential(poses, rng, lambda: nav2_differential_parts(odometry, alphas))


def nav2_omni_std(odometry, alphas, alpha5: float) -> tuple[float, float, float]:
    """``(s_trans, s_rot, s_strafe)`` of nav2's omni model: ``sqrt(a3 t² + a4 r²)``,
    ``sqrt(a1 r² + a2 t²)``, ``sqrt(a4 r² + a5 t²)`` with ``t = hypot(dx, dy)``,
    ``r = dtheta``."""
    a1, a2, a3, a4 = validate_alphas(alphas)
    u = np.asarray(odometry, dtype=np.float64)
    if u.shape != (3,) or not np.all(np.isfinite(u)):
        raise ValueError(f"odometry must be three finite numbers, got {odometry!r}")
    if not (math.isfinite(alpha5) and alpha5 >= 0):
        raise ValueError(f"alpha5 must be a finite number >= 0, got {alpha5!r}")
    t = math.hypot(float(u[0]), float(u[1]))
    r = float(angle_diff(float(u[2]), 0.0))
    return (math.sqrt(a3 * t * t + a4 * r * r), math.sqrt(a1 * r * r + a2 * t * t),
            math.sqrt(a4 * r * r + alpha5 * t * t))


def sample_nav2_omni(poses: np.ndarray, odometry: np.ndarray, rng: np.random.Generator,
                     alphas=DEFAULT_ALPHAS, alpha5: float = 0.2) -> np.ndarray:
    """Successor poses ``(P, 3)`` under nav2_amcl's ``OmniMotionModel``.

    Per particle: bearing ``b = atan2(dy, dx) + theta``, ``t = trans + s_trans·n0``,
    ``r = dtheta + s_rot·n1``, strafe ``s = s_strafe·n2`` (:func:`nav2_omni_std`, ``n`` one
    ``(3, P)`` block of standard normals), then ``x += t cos b + s sin b``,
    ``y += t sin b - s cos b``, ``theta += r`` (wrapped).

    References
    ----------
    nav2_amcl, ``OmniMotionModel::odometryUpdate``.
    """
    return _sample_omni(poses, odometry, rng, lambda: nav2_omni_std(odometry, alphas, alpha5))


def _sample_omni(poses, odometry, rng, spreads) -> np.ndarray:
    """The omni models' sampling with ``spreads()``: ``(s_trans, s_rot, s_strafe)`` of nav2's
    or ROS 1's model (computed after the poses are checked)."""
    poses = _checked_poses(poses)
    st, sr, ss = spreads()
    u = np.asarray(odometry, dtype=np.float64)
    trans = math.hypot(float(u[0]), float(u[1]))
    bearing = math.atan2(float(u[1]), float(u[0]))
    rot = float(angle_diff(float(u[2]), 0.0))
    noise = standard_normal(rng, (3, len(poses)))
    out = np.empty_like(poses)
    _move_omni(poses, noise, trans, bearing, rot, st, sr, ss, out)
    return out


@nb.njit(cache=True, nogil=True)
def _move_omni(poses, noise, trans, bearing, rot, st, sr, ss, out):
    two_pi = 2.0 * np.pi
    for i in range(poses.shape[0]):
        b = bearing + poses[i, 2]
        cb = math.cos(b)
        sb = math.sin(b)
        t = trans + st * noise[0, i]
        r = rot + sr * noise[1, i]
        s = ss * noise[2, i]
        out[i, 0] = poses[i, 0] + (t * cb + s * sb)
        out[i, 1] = poses[i, 1] + (t * sb - s * cb)
        out[i, 2] = (poses[i, 2] + r + np.pi) % two_pi - np.pi


# -- ROS 1 amcl's uncorrected models (odom_model_type "diff" and "omni") --------------------------
# Written from ROS 1 amcl's AMCLOdom::UpdateAction (read, not copied): the same decompositions as
# the corrected (nav2) models, but pf_ran_gaussian gets the variance expression as its sigma.

def ros1_diff_parts(odometry, alphas) -> tuple[float, ...]:
    """``(rot1, trans, rot2, s_rot1, s_trans, s_rot2)`` of ROS 1 amcl's ``diff`` model: the
    parts of :func:`nav2_differential_parts` with the "standard deviations"
    ``a1 r̃1² + a2 t²``, ``a3 t² + a4 r̃1² + a4 r̃2²``, ``a1 r̃2² + a2 t²`` (no square root)."""
    a1, a2, a3, a4 = validate_alphas(alphas)
    rot1, trans, rot2 = nav2_differential_parts(odometry, alphas)[:3]
    n1, n2 = float(folded(rot1)), float(folded(rot2))
    return (rot1, trans, rot2, a1 * n1 * n1 + a2 * trans * trans,
            a3 * trans * trans + a4 * n1 * n1 + a4 * n2 * n2, a1 * n2 * n2 + a2 * trans * trans)


def sample_ros1_diff(poses: np.ndarray, odometry: np.ndarray, rng: np.random.Generator,
                     alphas=DEFAULT_ALPHAS) -> np.ndarray:
    """Successor poses ``(P, 3)`` under ROS 1 amcl's ``odom_model_type: diff`` (its default):
    :func:`sample_nav2_differential`'s sampling with the spreads of :func:`ros1_diff_parts`.

    References
    ----------
    ROS 1 amcl, ``AMCLOdom::UpdateAction``, case ``ODOM_MODEL_DIFF``.
    """
    return _sample_differential(poses, rng, lambda: ros1_diff_parts(odometry, alphas))


def ros1_omni_std(odometry, alphas, alpha5: float) -> tuple[float, float, float]:
    """``(s_trans, s_rot, s_strafe)`` of ROS 1 amcl's ``omni`` model: ``a3 t² + a1 r²``,
    ``a4 r² + a2 t²``, ``a1 r² + a5 t²`` (no square root; ``omni-corrected`` is
    :func:`nav2_omni_std`), ``t = hypot(dx, dy)``, ``r = dtheta``."""
    a1, a2, a3, a4 = validate_alphas(alphas)
    nav2_omni_std(odometry, alphas, alpha5)  # validates the increment and alpha5
    u = np.asarray(odometry, dtype=np.float64)
    t = math.hypot(float(u[0]), float(u[1]))
    r = float(angle_diff(float(u[2]), 0.0))
    return (a3 * t * t + a1 * r * r, a4 * r * r + a2 * t * t, a1 * r * r + alpha5 * t * t)


def sample_ros1_omni(poses: np.ndarray, odometry: np.ndarray, rng: np.random.Generator,
                     alphas=DEFAULT_ALPHAS, alpha5: float = 0.2) -> np.ndarray:
    """Successor poses ``(P, 3)`` under ROS 1 amcl's ``odom_model_type: omni``:
    :func:`sample_nav2_omni`'s sampling with the spreads of :func:`ros1_omni_std`.

    References
    ----------
    ROS 1 amcl, ``AMCLOdom::UpdateAction``, case ``ODOM_MODEL_OMNI``.
    """
    return _sample_omni(poses, odometry, rng, lambda: ros1_omni_std(odometry, alphas, alpha5))
