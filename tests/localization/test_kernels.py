"""The compiled gather kernel (now :mod:`lmplace.sensing._kernels`, re-exported from its old home)
against plain numpy, the beam term, and the filter scoring through the sensor's evaluator."""

from __future__ import annotations

import numpy as np
import pytest
from rooms import LEFT_WALL_SITE

from lmplace.localization.mcl import MonteCarloLocalizer
from lmplace.sensing import _kernels as K
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.types import Raster, Scan

MODEL = dict(sigma_range_m=0.25, sigma_landmark_m=0.4, max_dist_m=2.0)


@pytest.mark.parametrize("yaw", [0.0, 0.4])
@pytest.mark.parametrize("mixture", [(1.0, 0.0, "product"), (0.8, 0.2, "product"),
                                     (0.5, 0.5, "amcl")])
def test_kernel_equals_numpy(yaw, mixture):
    rng = np.random.default_rng(0)
    raster = Raster(-1.0, 2.0, yaw, 0.1, 37, 53)
    obst = rng.uniform(0, 3, raster.shape)
    lm = rng.uniform(0, 3, raster.shape)
    poses = np.column_stack([rng.uniform(-3, 7, 500), rng.uniform(0, 8, 500),
                             rng.uniform(-np.pi, np.pi, 500)])  # many endpoints off the raster
    r = rng.uniform(0.1, 6, 41)
    b = np.linspace(-np.pi / 2, np.pi / 2, 41)
    flags = rng.random(41) < 0.3
    table = K.term_tables(obst, lm, **MODEL, z_hit=mixture[0], z_rand=mixture[1],
                          max_range_m=10.0, combination=mixture[2])
    fast = K.log_likelihood(raster, table, poses, r, b, flags)
    ref = K.log_likelihood_numpy(raster, table, poses, r, b, flags)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)


def test_beam_term_is_the_gaussian_log_density():
    d = np.array([0.0, 0.1, 1.0, 5.0])
    t = K.beam_term(d, 0.25, 2.0)
    dd = np.minimum(d, 2.0)
    gauss = np.exp(-dd**2 / (2 * 0.0625)) / (0.25 * np.sqrt(2 * np.pi))
    np.testing.assert_allclose(t, np.log(gauss))
    mix = K.beam_term(d, 0.25, 2.0, z_hit=0.7, z_rand=0.3, max_range_m=10.0)
    np.testing.assert_allclose(mix, np.log(0.7 * np.exp(t) + 0.3 / 10.0))
    amcl = K.beam_term(d, 0.25, 2.0, z_hit=0.5, z_rand=0.5, max_range_m=10.0, normalized=False)
    np.testing.assert_allclose(amcl, np.log(0.5 * np.exp(-dd**2 / 0.125) + 0.05))


def test_kernel_needs_finite_ranges():
    raster = Raster(0, 0, 0, 1.0, 2, 2)
    table = K.term_tables(np.zeros((2, 2)), np.zeros((2, 2)), **MODEL)
    with pytest.raises(ValueError, match="finite"):
        K.log_likelihood(raster, table, np.zeros((1, 3)), np.array([np.inf]), np.zeros(1),
                         np.zeros(1, bool))


def test_localizer_equals_the_sensor_log_likelihood(symmetric_room):
    sensor = LikelihoodFieldSensor(sigma_landmark_m=0.35, range_noise_m=0.03,
                                   false_negative_rate=0.1, false_positive_rate=0.05)
    rng = np.random.default_rng(2)
    ids = (LEFT_WALL_SITE, LEFT_WALL_SITE + 14 * 3)
    scan = sensor.simulate(symmetric_room, np.asarray(ids), np.array([1.5, 2.2, 3.0]), rng)
    assert scan.landmark.any() and not scan.landmark.all()
    poses = np.column_stack([rng.uniform(0.5, 6.5, 300), rng.uniform(0.5, 3.5, 300),
                             rng.uniform(-np.pi, np.pi, 300)])
    ref = sensor.log_likelihood(symmetric_room, np.asarray(ids), scan, poses, working=False)
    mcl = MonteCarloLocalizer(symmetric_room, sensor, ids)
    assert mcl.evaluator.method == "tables"
    np.testing.assert_allclose(mcl.scan_log_likelihood(scan, poses), ref, atol=1e-8)


def test_no_return_beams_are_skipped(symmetric_room):
    sensor = LikelihoodFieldSensor()
    mcl = MonteCarloLocalizer(symmetric_room, sensor)
    poses = np.array([[2.0, 2.0, 0.0], [3.0, 1.0, 1.0]])
    b = np.linspace(-1, 1, 5)
    full = Scan(np.array([1.0, np.inf, 2.0, np.inf, 1.5]), np.zeros(5, bool), b)
    kept = Scan(np.array([1.0, 2.0, 1.5]), np.zeros(3, bool), b[[0, 2, 4]])
    np.testing.assert_allclose(mcl.scan_log_likelihood(full, poses),
                               mcl.scan_log_likelihood(kept, poses))
