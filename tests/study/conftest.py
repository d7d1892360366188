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


def _write_tiny_spec(folder):
    tiny_map = write_ascii_map(ROWS, folder / "maps" / "rooms.yaml")
    path = folder / "tiny.toml"
    path.write_text(textwrap.dedent(f"""
        name = "tiny"
        seed = 3

        [[environments]]
        map = "{tiny_map.relative_to(folder)}"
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


@pytest.fixture
def tiny_map(tmp_path):
    return write_ascii_map(ROWS, tmp_path / "maps" / "rooms.yaml")


@pytest.fixture
def tiny_spec(tmp_path, tiny_map):
    return _write_tiny_spec(tmp_path)


@pytest.fixture(scope="session")
def tiny_reference(tmp_path_factory):
    """The folder of the tiny study run whole, once (tests only read it: the uninterrupted
    run that an interrupted and resumed one must equal)."""
    from lmplace.study.runner import run_study
    from lmplace.study.spec import load_spec

    folder = tmp_path_factory.mktemp("tiny-reference")
    run_study(load_spec(_write_tiny_spec(folder)), folder / "reference")
    return folder / "reference"
