"""Odometry motion model (Thrun table 5.6): sample statistics against the model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from lmplace.localization.motion import (
    compose,
    compose_pose,
    decompose,
    motion_std,
    perturb_odometry,
    relative_pose,
    sample_motion_model_odometry,
    wrap_angle,
)

finite = st.floats(-5, 5, allow_nan=False)
angle = st.floats(-3.1, 3.1, allow_nan=False)


@pytest.mark.parametrize("u", [(0.8, 0.3, 0.5), (0.5, -0.2, -1.0), (1.0, 0.0, 0.0)])
def test_sample_mean_and_spread_match_the_model(u):
    alphas = (0.02, 0.03, 0.04, 0.01)
    start = np.array([1.0, -2.0, 0.7])
    n = 200_000
    out = sample_motion_model_odometry(np.tile(start, (n, 1)), np.array(u),
                                       np.random.default_rng(0), alphas)
    # recover the sampled (rot1, trans, rot2) of each particle
    rel = relative_pose(np.tile(start, (n, 1)), out)
    trans = np.hypot(rel[:, 0], rel[:, 1])
    rot1 = np.arctan2(rel[:, 1], rel[:, 0])
    rot2 = wrap_angle(rel[:, 2] - rot1)
    r1, t, r2 = decompose(np.array(u))
    s1, s_t, s2 = motion_std(r1, t, r2, alphas)
    for sample, mean, std in ((rot1, r1, s1), (trans, t, s_t), (rot2, r2, s2)):
        assert abs(sample.mean() - mean) < 4 * std / np.sqrt(n) + 1e-12
        assert abs(sample.std() - std) < 0.01 * std + 1e-12


def test_small_noise_mean_pose_is_the_odometry():
    start = np.array([[0.5, 0.5, -2.0]])
    u = np.array([0.7, 0.1, 0.4])
    out = sample_motion_model_odometry(np.repeat(start, 50_000, 0), u,
                                       np.random.default_rng(1), (1e-4,) * 4)
    expect = compose_pose(start[0], u)
    np.testing.assert_allclose(out[:, :2].mean(0), expect[:2], atol=1e-3)
    assert abs(wrap_angle(np.angle(np.exp(1j * out[:, 2]).mean()) - expect[2])) < 1e-3


def test_zero_noise_is_exact():
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 1.0, 3.0]])
    u = np.array([0.3, -0.4, 1.0])
    out = sample_motion_model_odometry(poses, u, np.random.default_rng(0), (0, 0, 0, 0))
    np.testing.assert_allclose(out, compose_pose(poses, u), atol=1e-12)


def test_no_motion_no_noise():
    poses = np.random.default_rng(0).normal(size=(10, 3))
    poses[:, 2] = wrap_angle(poses[:, 2])
    out = sample_motion_model_odometry(poses, np.zeros(3), np.random.default_rng(0))
    np.testing.assert_allclose(out, poses, atol=1e-12)


def test_bad_odometry():
    with pytest.raises(ValueError, match="odometry"):
        sample_motion_model_odometry(np.zeros((1, 3)), np.array([np.nan, 0, 0]),
                                     np.random.default_rng(0))


def test_perturb_odometry_spread():
    u = np.array([0.8, 0.2, 0.6])
    rng = np.random.default_rng(3)
    noisy = np.array([perturb_odometry(u, rng, (0.01, 0.01, 0.01, 0.01)) for _ in range(4000)])
    r1, t, r2 = decompose(noisy)
    s1, s_t, s2 = motion_std(*decompose(u), (0.01,) * 4)
    assert abs(t.std() - s_t) < 0.05 * s_t
    assert abs(np.std(wrap_angle(r1 - decompose(u)[0])) - s1) < 0.05 * s1


@settings(max_examples=200, deadline=None)
@given(finite, finite, angle, finite, finite, angle)
def test_relative_and_compose_are_inverse(x, y, th, dx, dy, dth):
    a = np.array([x, y, th])
    u = np.array([dx, dy, dth])
    b = compose_pose(a, u)
    np.testing.assert_allclose(relative_pose(a, b), u, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(finite, finite, angle)
def test_decompose_compose_round_trip(dx, dy, dth):
    assume(np.hypot(dx, dy) > 1e-5)  # below MIN_TRANS_M the first rotation is set to 0
    u = np.array([dx, dy, dth])
    back = compose(*decompose(u))
    np.testing.assert_allclose(back[:2], u[:2], atol=1e-9)
    assert abs(wrap_angle(back[2] - dth)) < 1e-9
