"""Shared CLI fixtures."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.maps.grid import OccupancyGrid
from lmplace.maps.ros import write_ros_map
from lmplace.testing import write_ascii_map
from lmplace.types import Raster


@pytest.fixture
def map_yaml(tmp_path):
    """A 5 x 3.5 m room with a pillar at 0.25 m (modules may define their own ``map_yaml``)."""
    c = np.zeros((14, 20), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    c[5:9, 9:11] = 1
    return write_ros_map(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 0.25, 14, 20)),
                         tmp_path / "map.yaml")


TWO_ROOMS = [
    "###########",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
]


@pytest.fixture
def two_rooms_yaml(tmp_path):
    """Two rooms joined by a doorway, 5.5 x 2.5 m at 0.1 m native (0.5 m design cells)."""
    return write_ascii_map(TWO_ROOMS, tmp_path / "map" / "map.yaml")


@pytest.fixture(autouse=True, scope="session")
def _own_cache_folder(tmp_path_factory):
    """The CLI's caches (the root page's list of commands, lmplace.cli._listing) in a folder
    of this session, not the user's, for this process and the commands it starts."""
    import os

    from lmplace.cli._listing import CACHE_DIR_ENV

    before = os.environ.get(CACHE_DIR_ENV)
    os.environ[CACHE_DIR_ENV] = str(tmp_path_factory.mktemp("lmplace-cache"))
    yield
    if before is None:
        os.environ.pop(CACHE_DIR_ENV, None)
    else:
        os.environ[CACHE_DIR_ENV] = before
