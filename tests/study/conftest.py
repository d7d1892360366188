"""A tiny study: two rooms, few particles, few steps (seconds per run)."""

from __future__ import annotations

import textwrap

import pytest

from lmplace.testing import write_ascii_map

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
    return write_ascii_map(ROWS, tmp_path / "maps" / "rooms.yaml")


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
