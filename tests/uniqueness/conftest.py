"""Fixtures for the uniqueness tests: tiny maps and a small sensor."""

from __future__ import annotations

import pytest
from tiny_maps import grid_map, odd_room, symmetric_room

from lmplace.sensing.likelihood_field import LikelihoodFieldSensor


@pytest.fixture
def small_sensor():
    return LikelihoodFieldSensor(fov_deg=180, n_beams=13, max_range_m=4.0)


@pytest.fixture(params=["symmetric", "odd"])
def small_map(request):
    return grid_map(symmetric_room() if request.param == "symmetric" else odd_room())
