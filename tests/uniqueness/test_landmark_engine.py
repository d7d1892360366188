"""The landmark engine (eq. 5 for the reflector scanner) against the literal pair-by-pair
computation, its behaviour on a symmetric room, and the contract."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.sensing.reflector import ReflectorSensor
from lmplace.testing import LiteralLandmarkEngine, _landmark_problem, check_engine
from lmplace.types import Raster
from lmplace.uniqueness import build_problem, make_engine
from lmplace.uniqueness.landmark import LandmarkEngine


def test_equals_the_literal_computation():
    problem = _landmark_problem()
    ids = problem.candidates.ids[[0, 5, 9, 14]]
    fast, slow = LandmarkEngine(problem).evaluate(ids), LiteralLandmarkEngine(problem).evaluate(ids)
    np.testing.assert_allclose(fast.log_u, slow.log_u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.log_un, slow.log_un, rtol=0, atol=1e-9)


def test_contract():
    check_engine(LandmarkEngine, _landmark_problem())


def test_symmetric_room_stays_ambiguous_until_a_landmark_breaks_it():
    c = np.zeros((6, 10), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    m = OccupancyGridMap(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 1.0, 6, 10)), 1.0)
    problem = build_problem(m, ReflectorSensor(max_range_m=20.0, n_beams=72), n_theta=2)
    eng = make_engine("landmark", problem)
    assert np.allclose(eng.evaluate(()).u_n, 1.0 / len(problem.states))
    ids = problem.candidates.ids
    pos = problem.candidates.positions
    # two mounts symmetric about the room's centre, then one more that breaks the symmetry
    a = ids[np.argmin(np.hypot(*(pos - (2.5, 0.5)).T))]
    b = ids[np.argmin(np.hypot(*(pos - (7.5, 5.5)).T))]
    c3 = ids[np.argmin(np.hypot(*(pos - (0.5, 3.5)).T))]
    sym = eng.evaluate((a, b)).u_n
    broken = eng.evaluate((a, b, c3)).u_n
    assert sym.max() <= 0.5 + 1e-9  # every state has its mirror image
    assert broken.mean() > sym.mean() + 0.2


def test_refuses_a_laser_problem(tiny_problem):
    with pytest.raises(InputError, match="landmark-only sensor"):
        LandmarkEngine(tiny_problem.uniqueness)
