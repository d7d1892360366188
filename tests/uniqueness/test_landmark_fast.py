"""The landmark-fast engine (eq. 5 over the associable pairs) against the landmark engine
(every pair), on small maps and random layouts and sensors, and the contract."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.sensing.reflector import ReflectorSensor
from lmplace.testing import _landmark_problem, check_engine, make_tiny_grid
from lmplace.types import Raster
from lmplace.uniqueness import build_problem, make_engine
from lmplace.uniqueness.landmark import LandmarkEngine
from lmplace.uniqueness.landmark_fast import LandmarkFastEngine, association_gate

# the two sum the same terms in another order (log-sum-exp); the terms themselves are equal
ATOL = 1e-12


def _assert_same(problem, ids):
    fast, slow = LandmarkFastEngine(problem), LandmarkEngine(problem)
    a, b = fast.evaluate(ids), slow.evaluate(ids)
    np.testing.assert_allclose(a.log_u, b.log_u, rtol=0, atol=ATOL)
    np.testing.assert_allclose(a.log_un, b.log_un, rtol=0, atol=ATOL)
    return fast.last_stats


def test_equals_the_landmark_engine_on_the_tiny_map():
    problem = _landmark_problem()
    ids = problem.candidates.ids
    for sel in ((), ids[[0, 5, 9, 14]], ids[::2], ids):
        stats = _assert_same(problem, sel)
        assert stats["pairs_all"] == len(problem.states) ** 2


def test_contract():
    check_engine(LandmarkFastEngine, _landmark_problem())
    assert make_engine("landmark-fast", _landmark_problem()).name == "landmark-fast"


def _symmetric_room_problem(**sensor):
    c = np.zeros((6, 10), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    m = OccupancyGridMap(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 1.0, 6, 10)), 1.0)
    return build_problem(m, ReflectorSensor(max_range_m=20.0, n_beams=72, **sensor),
                         n_theta=4)


def test_mirrored_constellations_are_compared_and_the_rest_is_not():
    # two mounts symmetric about the room's centre: every state's constellation has a mirror
    # twin (same size and shape), which the join must find; most pairs share nothing
    problem = _symmetric_room_problem()
    pos, ids = problem.candidates.positions, problem.candidates.ids
    a = ids[np.argmin(np.hypot(*(pos - (2.5, 0.5)).T))]
    b = ids[np.argmin(np.hypot(*(pos - (7.5, 5.5)).T))]
    stats = _assert_same(problem, (a, b))
    u = LandmarkFastEngine(problem).evaluate((a, b)).u_n
    assert u.max() <= 0.5 + 1e-9
    assert stats["pairs_compared"] < stats["pairs_all"] / 4


def test_no_association_possible_is_still_exact():
    # noise so large that no detection beats clutter + miss: every pair by its sizes only
    problem = _symmetric_room_problem(range_noise_m=50.0, bearing_noise_deg=170.0,
                                      false_positive_rate=0.5)
    ev = problem.sensor.evaluator(problem.map, problem.candidates.ids[:1])
    assert association_gate(ev._params) <= 0
    stats = _assert_same(problem, problem.candidates.ids[::3])
    assert stats["pairs_compared"] == 0


def test_evaluate_rows_is_the_full_evaluation_restricted():
    problem = _landmark_problem()
    ids = problem.candidates.ids[::2]
    eng = LandmarkFastEngine(problem)
    full = eng.evaluate(ids)
    rows = np.array([3, 0, 7])
    lu, lun = eng.evaluate_rows(ids, rows)
    np.testing.assert_array_equal(lu, full.log_u[rows])
    np.testing.assert_array_equal(lun, full.log_un[rows])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 31 - 1), n_theta=st.sampled_from([1, 2, 3, 8]),
       range_noise_m=st.floats(0.005, 3.0), bearing_noise_deg=st.floats(0.02, 30.0),
       fn=st.floats(0.0, 0.5), fp=st.floats(0.0, 0.05), share=st.floats(0.05, 1.0))
def test_property_equals_the_landmark_engine(seed, n_theta, range_noise_m, bearing_noise_deg,
                                             fn, fp, share):
    sensor = ReflectorSensor(max_range_m=8.0, n_beams=36, range_noise_m=range_noise_m,
                             bearing_noise_deg=bearing_noise_deg, false_negative_rate=fn,
                             false_positive_rate=fp)
    problem = _problem(sensor, n_theta)
    ids = problem.candidates.ids
    rng = np.random.default_rng(seed)
    k = max(1, int(round(share * len(ids))))
    _assert_same(problem, tuple(int(i) for i in rng.choice(ids, size=k, replace=False)))


_PROBLEMS: dict = {}


def _problem(sensor, n_theta):
    # the tiny map at 1 m; states, probe scans and candidates do not depend on the noise
    if n_theta not in _PROBLEMS:
        _PROBLEMS[n_theta] = build_problem(OccupancyGridMap(make_tiny_grid(), 1.0),
                                           ReflectorSensor(max_range_m=8.0, n_beams=36),
                                           n_theta=n_theta)
    return dataclasses.replace(_PROBLEMS[n_theta], sensor=sensor)


def test_refuses_a_laser_problem(tiny_problem):
    from lmplace.errors import InputError

    with pytest.raises(InputError, match="landmark-only sensor"):
        LandmarkFastEngine(tiny_problem.uniqueness)
