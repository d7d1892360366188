"""Fixtures of the localization tests: the rooms of :mod:`rooms` and a sensor."""

from __future__ import annotations

import pytest
from rooms import make_room

from lmplace.maps.grid import OccupancyGridMap
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor


@pytest.fixture(scope="session")
def symmetric_room() -> OccupancyGridMap:
    return make_room(False)


@pytest.fixture(scope="session")
def unique_room() -> OccupancyGridMap:
    return make_room(True)


@pytest.fixture(scope="session")
def sensor() -> LikelihoodFieldSensor:
    return LikelihoodFieldSensor(n_beams=61, max_range_m=10.0, range_noise_m=0.02,
                                 false_negative_rate=0.0, false_positive_rate=0.0)
