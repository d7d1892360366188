"""A tiny study: two rooms, few particles, few steps (seconds per run)."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from lmplace.maps.grid import OccupancyGrid
from lmplace.maps.ros import write_ros_map
from lmplace.types import Raster

ROWS = [
    "#############",
    "#.....#.....#",
    "#...........#",
    "#.....#.....#",
    "#.....#.....#",
    "#############",
]


@pytest.fixture
def tiny_map(tmp_path):
    code = {"#": 1, ".": 0}
    cells = np.array([[code[c] for c in r] for r in reversed(ROWS)], dtype=np.int8)
    cells = np.kron(cells, np.ones((5, 5), dtype=np.int8))
    grid = OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.1, *cells.shape))
    return write_ros_map(grid, tmp_path / "maps" / "rooms.yaml")


@pytest.fixture
def tiny_spec(tmp_path, tiny_map):
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(f"""
        name = "tiny"
        seed = 3

        [[environments]]
        map = "{tiny_map.relative_to(tmp_path)}"
        name = "rooms"

        [sensor]
        n_beams = 21
        max_range_m = 6.0

        [placement]
        placers = ["none", "greedy", "random"]
        counts = [2]

        [localization]
        particles = 300
        trajectories = 3
        runs = 2
        steps = 3
        report_steps = [2, 3]

        [executor]
        plugin = "serial"
    """))
    return path
