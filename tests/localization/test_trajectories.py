"""Random trajectories: collision-free, step lengths, seeds, noisy odometry."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.errors import InputError, LmplaceError
from lmplace.localization.motion import compose_pose, relative_pose
from lmplace.localization.trajectories import random_path, random_trajectories, segment_is_clear


def test_trajectories_are_collision_free_with_steps_in_range(unique_room, sensor):
    trajs = random_trajectories(unique_room, sensor, (), 3, 10, seed=0)
    assert len(trajs) == 3
    for tr in trajs:
        assert tr.poses.shape == (10, 3) and len(tr.scans) == 10
        steps = np.hypot(*np.diff(tr.poses[:, :2], axis=0).T)
        assert np.all((steps >= 0.5 - 1e-9) & (steps <= 1.0 + 1e-9))
        for a, b in zip(tr.poses[:-1], tr.poses[1:], strict=True):
            assert segment_is_clear(unique_room, a, b, 0.3)
        # true odometry chains the poses; noisy odometry differs but not wildly
        np.testing.assert_allclose(compose_pose(tr.poses[:-1], tr.true_odometry[1:]),
                                   tr.poses[1:], atol=1e-9)
        np.testing.assert_array_equal(tr.odometry[0], 0.0)
        err = np.hypot(*(tr.odometry[1:, :2] - tr.true_odometry[1:, :2]).T)
        assert 0 < err.mean() < 0.5
        # scans come from the true poses
        rng_free = np.isfinite(tr.scans[0].ranges)
        assert rng_free.any()


def test_seeded(unique_room, sensor):
    a = random_trajectories(unique_room, sensor, (), 2, 5, seed=11)
    b = random_trajectories(unique_room, sensor, (), 3, 5, seed=11)
    c = random_trajectories(unique_room, sensor, (), 2, 5, seed=12)
    for x, y in zip(a, b[:2], strict=True):
        np.testing.assert_array_equal(x.poses, y.poses)
        np.testing.assert_array_equal(x.odometry, y.odometry)
        np.testing.assert_array_equal(x.scans[3].ranges, y.scans[3].ranges)
    assert not np.array_equal(a[0].poses, c[0].poses)


def test_landmarks_seen_in_simulated_scans(symmetric_room, sensor):
    from rooms import LEFT_WALL_SITE

    rng = np.random.default_rng(0)
    path = np.array([[1.5, 2.2, np.pi]])
    scan = sensor.simulate(symmetric_room, np.array([LEFT_WALL_SITE]), path[0], rng)
    assert scan.landmark.sum() > 3
    assert relative_pose(path[0], path[0]).tolist() == [0.0, 0.0, 0.0]


def test_bad_requests(unique_room, sensor):
    with pytest.raises(InputError):
        random_trajectories(unique_room, sensor, (), 0, 5)
    with pytest.raises(InputError):
        random_path(unique_room, 0, np.random.default_rng(0))
    with pytest.raises(InputError, match="clearance"):
        random_path(unique_room, 3, np.random.default_rng(0), clearance_m=5.0)
    with pytest.raises(LmplaceError, match="collision-free"):
        random_path(unique_room, 3, np.random.default_rng(0), step_range_m=(8.0, 9.0),
                    restarts=3)
