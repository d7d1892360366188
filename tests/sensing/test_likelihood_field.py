"""The likelihood-field sensor: validation, bearings, kernel vs per-beam evaluation, simulate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor, beam_bearings
from lmplace.types import Raster, Scan


def _map(yaw=0.0, origin=(0.0, 0.0)):
    c = np.zeros((8, 12), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    c[3:5, 5] = 1
    return OccupancyGridMap(OccupancyGrid(c, Raster(origin[0], origin[1], yaw, 0.5, 8, 12)), 0.5)


@pytest.mark.parametrize("kwargs, field", [
    ({"n_beams": 0}, "n_beams"), ({"n_beams": 2.5}, "n_beams"), ({"n_beams": "x"}, "n_beams"),
    ({"fov_deg": 0}, "fov_deg"), ({"fov_deg": 360.5}, "fov_deg"), ({"fov_deg": -10}, "fov_deg"),
    ({"sigma_range_m": 0}, "sigma_range_m"), ({"sigma_landmark_m": -1}, "sigma_landmark_m"),
    ({"max_range_m": 0}, "max_range_m"), ({"max_dist_m": float("nan")}, "max_dist_m"),
    ({"false_negative_rate": 1.5}, "false_negative_rate"),
    ({"false_positive_rate": -0.1}, "false_positive_rate"), ({"range_noise_m": -1},
                                                             "range_noise_m"),
])
def test_validation_names_the_parameter(kwargs, field):
    with pytest.raises(InputError, match=field):
        LikelihoodFieldSensor(**kwargs)


def test_bearings_even_and_centred():
    b = beam_bearings(180, 61)
    assert len(b) == 61 and b[0] == pytest.approx(-math.pi / 2) and b[-1] == pytest.approx(
        math.pi / 2)
    assert b[30] == 0.0
    np.testing.assert_allclose(np.diff(b), math.radians(3))
    full = beam_bearings(360, 8)
    np.testing.assert_allclose(np.diff(full), 2 * math.pi / 8)
    assert full[-1] - full[0] == pytest.approx(2 * math.pi * 7 / 8)  # no duplicate endpoint
    np.testing.assert_allclose(full, -full[::-1])  # centred on the heading
    np.testing.assert_array_equal(beam_bearings(90, 1), [0.0])


@settings(max_examples=40, deadline=None)
@given(seed=hst.integers(0, 2**31 - 1), yaw=hst.sampled_from([0.0, 0.3, -1.1]),
       n_beams=hst.integers(1, 9))
def test_compiled_tables_match_point_queries(seed, yaw, n_beams):
    """Random beams and poses (many endpoints off the raster): the compiled gather over the
    tables equals the map's point queries through the same beam term (tests/sensing/
    test_evaluator.py checks both against a direct per-beam formula)."""
    rng = np.random.default_rng(seed)
    m = _map(yaw=yaw, origin=(1.0, -2.0))
    ids = m.candidates().ids[rng.choice(len(m.candidates()), 3)]
    poses = np.column_stack([rng.uniform(-2, 8, 20), rng.uniform(-4, 5, 20),
                             rng.uniform(-np.pi, np.pi, 20)])
    ranges = rng.uniform(0, 6, n_beams)
    ranges[rng.random(n_beams) < 0.2] = np.inf
    scan = Scan(ranges, rng.random(n_beams) < 0.4, rng.uniform(-np.pi, np.pi, n_beams))
    s = LikelihoodFieldSensor(sigma_range_m=0.2, sigma_landmark_m=0.35, max_dist_m=1.5)
    for working in (True, False):
        fast = s.evaluator(m, ids, working=working, method="tables").log_likelihood(scan, poses)
        slow = s.evaluator(m, ids, working=working, method="points").log_likelihood(scan, poses)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-9)


def test_log_likelihood_best_at_true_pose_and_point_fallback():
    m = _map()
    s = LikelihoodFieldSensor(n_beams=15, max_range_m=4.0)
    poses = np.array([[2.25, 1.25, 0.0], [3.75, 2.75, np.pi / 2], [1.25, 2.75, 3 * np.pi / 2]])
    scans = s.ideal_scans(m, poses, [])
    ids = np.unique(scans.hit_ids[scans.hit_ids >= 0])[:3]
    scans = s.ideal_scans(m, poses, ids)
    assert scans.landmark.any()
    for i in range(len(poses)):
        scan = scans.scan(i)
        ll = s.log_likelihood(m, ids, scan, poses, working=True)
        valid = np.isfinite(scan.ranges)
        best = (valid & ~scan.landmark).sum() * s.const_range + (
            valid & scan.landmark).sum() * s.const_landmark
        assert ll[i] == pytest.approx(best, abs=1e-12)
        assert np.argmax(ll) == i
        # maps without rasters use point queries: same numbers
        fallback = s.evaluator(m, ids, working=True, method="points").log_likelihood(scan, poses)
        np.testing.assert_allclose(fallback, ll, atol=1e-9)


def test_simulate_noise_and_detection_errors():
    m = _map()
    pose = np.array([2.25, 1.25, 0.3])
    ids = m.candidates().ids
    clean = LikelihoodFieldSensor(n_beams=31, range_noise_m=0, false_negative_rate=0,
                                  false_positive_rate=0, max_range_m=3.0)
    scan = clean.simulate(m, ids[:10], pose, np.random.default_rng(0))
    truth = np.isin(scan.hit_ids, ids[:10]) & (scan.hit_ids >= 0)
    np.testing.assert_array_equal(scan.landmark, truth)
    assert np.isinf(scan.ranges[scan.hit_ids < 0]).all()
    assert np.all(scan.ranges[np.isfinite(scan.ranges)] <= 3.0)
    ranges, hits = m.raycast(np.repeat(pose[None, :2], 31, 0), pose[2] + clean.bearings_rad, 3.0)
    np.testing.assert_array_equal(scan.ranges, ranges)
    all_fn = LikelihoodFieldSensor(n_beams=31, false_negative_rate=1.0, false_positive_rate=0)
    assert not all_fn.simulate(m, ids, pose, np.random.default_rng(1)).landmark.any()
    all_fp = LikelihoodFieldSensor(n_beams=31, false_negative_rate=0, false_positive_rate=1.0)
    s = all_fp.simulate(m, [], pose, np.random.default_rng(1))
    np.testing.assert_array_equal(s.landmark, np.isfinite(s.ranges))
    noisy = LikelihoodFieldSensor(n_beams=31, range_noise_m=0.1)
    a = noisy.simulate(m, ids[:3], pose, np.random.default_rng(5))
    b = noisy.simulate(m, ids[:3], pose, np.random.default_rng(5))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    assert isinstance(a, Scan)
    ok = np.isfinite(a.ranges) & np.isfinite(ranges)
    assert 0 < np.abs(a.ranges - ranges)[ok].mean() < 0.3


def test_registered_as_plugin():
    from lmplace.registry import get_registry

    sensor = get_registry().create("sensor", "likelihood-field", n_beams=5)
    assert isinstance(sensor, LikelihoodFieldSensor) and sensor.n_beams == 5
