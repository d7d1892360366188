"""The MCL localizer: convergence, symmetry and landmarks, reproducibility, validation."""

from __future__ import annotations

import numpy as np
import pytest
from rooms import LEFT_WALL_SITE, mirror

from lmplace.errors import InputError
from lmplace.localization.mcl import RESAMPLERS, MonteCarloLocalizer, sample_free_poses
from lmplace.localization.metrics import fraction_within
from lmplace.localization.motion import relative_pose
from lmplace.localization.runs import global_localization
from lmplace.localization.trajectories import random_trajectories
from lmplace.registry import get_registry


def _approach_left_wall(map, sensor, landmarks, rng):
    """Robot drives toward the left wall (heading pi) along y = 2.1: true poses, odometry
    (exact increments), simulated scans."""
    poses = np.array([[3.0 - 0.2 * t, 2.1, np.pi] for t in range(8)])
    odo = np.zeros_like(poses)
    odo[1:] = relative_pose(poses[:-1], poses[1:])
    scans = [sensor.simulate(map, np.asarray(landmarks), p, rng) for p in poses]
    return poses, odo, scans


def _run(map, sensor, landmarks, seed, n=3000, **opts):
    rng = np.random.default_rng(seed)
    poses, odo, scans = _approach_left_wall(map, sensor, landmarks, rng)
    mcl = MonteCarloLocalizer(map, sensor, landmarks, alphas=(0.02, 0.02, 0.02, 0.02),
                              temperature=4.0, **opts)
    mcl.init_global(n, rng)
    for t in range(len(poses)):
        mcl.step(odo[t] if t else None, scans[t])
    truth = poses[-1]
    return (fraction_within(mcl.particles, truth, 0.5),
            fraction_within(mcl.particles, mirror(truth), 0.5), mcl)


def test_registered_as_plugin(unique_room, sensor):
    loc = get_registry().create("localizer", "mcl", unique_room, sensor, (), beam_step=2)
    assert isinstance(loc, MonteCarloLocalizer) and loc.beam_step == 2


def test_symmetric_room_splits_without_landmarks(symmetric_room, sensor):
    for seed in (1, 2):
        near, far, _ = _run(symmetric_room, sensor, (), seed)
        assert near + far > 0.9
        assert 0.2 < near < 0.8, (near, far)


def test_one_landmark_breaks_the_symmetry(symmetric_room, sensor):
    for seed in (1, 2):
        near, far, _ = _run(symmetric_room, sensor, (LEFT_WALL_SITE,), seed)
        assert near > 0.9 and far < 0.05, (near, far)


def test_global_localization_converges_on_unique_map(unique_room, sensor):
    traj = random_trajectories(unique_room, sensor, (), 2, 8, seed=3)
    for i, tr in enumerate(traj):
        trace = global_localization(unique_room, sensor, (), tr, 2000,
                                    np.random.default_rng(i))
        assert trace.fraction[-1] > 0.8
        assert trace.error_m[-1] < 0.3
        assert trace.convergence(0.5) is not None


def test_tracking_follows_the_robot(unique_room, sensor):
    tr = random_trajectories(unique_room, sensor, (), 1, 12, seed=5)[0]
    mcl = MonteCarloLocalizer(unique_room, sensor)
    mcl.init_tracking(tr.poses[0], np.array([0.1, 0.1, 0.05]), 500, np.random.default_rng(0))
    errs = []
    for t in range(len(tr)):
        mcl.step(tr.odometry[t] if t else None, tr.scans[t])
        errs.append(np.hypot(*(mcl.estimate()[:2] - tr.poses[t, :2])))
    # sigma = 0.25 m per beam leaves about 0.1-0.2 m of posterior spread along weakly
    # constrained directions: the estimate wanders within that, never off
    assert max(errs) < 0.6 and np.mean(errs) < 0.3


def test_reproducible_by_seed(unique_room, sensor):
    a = _run(unique_room, sensor, (), 7, n=500)[2]
    b = _run(unique_room, sensor, (), 7, n=500)[2]
    c = _run(unique_room, sensor, (), 8, n=500)[2]
    np.testing.assert_array_equal(a.particles, b.particles)
    assert not np.array_equal(a.particles, c.particles)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_every_resampler_keeps_the_likely_particles(unique_room, sensor, name):
    mcl = MonteCarloLocalizer(unique_room, sensor, resampler=name)
    rng = np.random.default_rng(0)
    parts = np.array([[2.0, 2.0, 0.0]] * 10 + [[4.0, 1.0, 1.0]] * 10)
    mcl.init_particles(parts, rng, weights=np.r_[np.full(10, 1e-9), np.full(10, 1.0)])
    mcl.resample()
    assert np.all(mcl.particles[:, 0] == 4.0)
    np.testing.assert_allclose(mcl.weights, 1 / 20)


def test_resample_only_when_neff_low(unique_room, sensor):
    tr = random_trajectories(unique_room, sensor, (), 1, 3, seed=1)[0]
    mcl = MonteCarloLocalizer(unique_room, sensor, resample_neff_ratio=0.5, temperature=20.0)
    mcl.init_tracking(tr.poses[0], np.array([0.05, 0.05, 0.02]), 200, np.random.default_rng(0))
    mcl.step(None, tr.scans[0])  # flattened likelihood: N_eff stays high, no resampling
    assert mcl.n_resamples == 0 and not np.allclose(mcl.weights, 1 / 200)
    sharp = MonteCarloLocalizer(unique_room, sensor, resample_neff_ratio=0.5)
    sharp.init_global(200, np.random.default_rng(0))
    sharp.step(None, tr.scans[0])
    assert sharp.n_resamples == 1


def test_beam_selection(unique_room, sensor):
    from lmplace.types import Scan

    r = np.r_[np.full(10, 1.0), np.inf, 20.0, np.full(8, 2.0)]
    scan = Scan(r, np.zeros(20, bool), np.linspace(-1, 1, 20))
    mcl = MonteCarloLocalizer(unique_room, sensor)
    assert list(mcl.select_beams(scan)) == [*range(10), *range(12, 20)]
    step = MonteCarloLocalizer(unique_room, sensor, beam_step=3)
    assert list(step.select_beams(scan)) == [0, 3, 6, 9, 12, 15, 18]
    cap = MonteCarloLocalizer(unique_room, sensor, max_beams=3)
    assert list(cap.select_beams(scan)) == [0, 8, 19]  # evenly spaced among the 18 usable


def test_estimate_is_weighted_circular_mean(unique_room, sensor):
    mcl = MonteCarloLocalizer(unique_room, sensor)
    parts = np.array([[1.0, 1.0, np.pi - 0.1], [3.0, 2.0, -np.pi + 0.1]])
    mcl.init_particles(parts, np.random.default_rng(0), weights=np.array([1.0, 3.0]))
    est = mcl.estimate()
    np.testing.assert_allclose(est[:2], [2.5, 1.75])
    assert abs(abs(est[2]) - np.pi) < 0.1


def test_init_global_samples_free_space(unique_room):
    p = sample_free_poses(unique_room, 5000, np.random.default_rng(0))
    assert p.shape == (5000, 3) and unique_room.is_free(p[:, :2]).all()
    assert -np.pi <= p[:, 2].min() and p[:, 2].max() < np.pi
    # uniform: the left and right halves of the (asymmetric) room get particles in
    # proportion to their free area
    free = unique_room.grid.free
    left_area = free[:, :35].sum() / free.sum()
    assert abs(np.mean(p[:, 0] < 3.5) - left_area) < 0.03


@pytest.mark.parametrize("n", [0, -3, 2.5])
def test_particles_must_be_at_least_one(unique_room, sensor, n):
    mcl = MonteCarloLocalizer(unique_room, sensor)
    with pytest.raises(InputError, match="particles"):
        mcl.init_global(n, np.random.default_rng(0))
    with pytest.raises(InputError, match="particles"):
        mcl.init_tracking(np.zeros(3), np.ones(3), n, np.random.default_rng(0))


@pytest.mark.parametrize("opts, field", [
    ({"resampler": "magic"}, "resampler"),
    ({"resample_neff_ratio": 0.0}, "resample_neff_ratio"),
    ({"beam_step": 0}, "beam_step"),
    ({"max_beams": 0}, "max_beams"),
    ({"temperature": 0.0}, "temperature"),
    ({"z_hit": 0.0, "z_rand": 0.0}, "z_hit"),
    ({"random_particle_ratio": 1.0}, "random_particle_ratio"),
    ({"combination": "max"}, "combination"),
])
def test_bad_options(unique_room, sensor, opts, field):
    with pytest.raises(InputError, match=field):
        MonteCarloLocalizer(unique_room, sensor, **opts)


def test_bad_alphas(unique_room, sensor):
    with pytest.raises(ValueError, match="alphas"):
        MonteCarloLocalizer(unique_room, sensor, alphas=(0.1, -1, 0, 0))


def test_landmark_off_the_map(unique_room, sensor):
    free_cell = int(unique_room.free_space().cell_ids[0])
    for bad in (10**6, -1, free_cell):
        with pytest.raises(InputError, match="not a site"):
            MonteCarloLocalizer(unique_room, sensor, (bad,))


def test_step_before_init(unique_room, sensor):
    with pytest.raises(RuntimeError, match="init"):
        MonteCarloLocalizer(unique_room, sensor).step(np.zeros(3), None)
