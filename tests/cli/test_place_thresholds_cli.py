"""``--occupied-thresh`` / ``--free-thresh`` override a map's YAML; a placement that finds
nothing to do says why in one line and what to try."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.maps.ros import read_ros_map

ROWS = [
    "###########",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
]


@pytest.fixture
def grey_map(tmp_path):
    """Twin rooms at 0.1 m whose walls are grey 110 (occupancy 0.57 < the YAML's 0.65), as a
    map scanned with grey walls."""
    cells = np.array([[c == "#" for c in r] for r in ROWS])
    cells = np.kron(cells, np.ones((5, 5), dtype=bool))
    pixels = np.where(cells, 110, 254).astype(np.uint8)
    h, w = pixels.shape
    folder = tmp_path / "grey"
    folder.mkdir()
    (folder / "grey.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes())
    (folder / "grey.yaml").write_text("image: grey.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
                                      "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return folder / "grey.yaml"


def test_overrides_read_grey_walls_as_walls(grey_map):
    assert read_ros_map(grey_map, check_thresholds=False).occupied.sum() == 0
    grid = read_ros_map(grey_map, occupied_thresh=0.5)
    assert grid.occupied.sum() == 750
    # free_thresh too: with 0.6 the grey walls (0.57) become free
    assert read_ros_map(grey_map, occupied_thresh=0.9, free_thresh=0.6,
                        check_thresholds=False).free.all()


def test_place_with_grey_walls_says_why_and_the_override_places(tmp_path, grey_map, capsys):
    assert main(["place", str(grey_map), "--beams", "21", "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "greedy: 0 landmarks" in out
    note = " ".join(out.split("nothing placed:")[1].split())
    assert note.startswith("no wall faces seen")
    assert "thresholds look wrong" in note and "try --occupied-thresh 0.55" in note

    assert main(["place", str(grey_map), "--beams", "21", "--occupied-thresh", "0.55",
                 "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "nothing placed" not in out
    doc = yaml.safe_load((tmp_path / "b" / "landmarks.yaml").read_text())
    assert len(doc["landmarks"]) > 0


def test_uniqueness_takes_the_overrides(tmp_path, grey_map, capsys):
    assert main(["uniqueness", str(grey_map), "--beams", "21", "--occupied-thresh", "0.55",
                 "--out", str(tmp_path / "u")]) == 0
    out = capsys.readouterr().out
    assert "candidates N = 0 " not in out
    assert "drops clutter" in out  # why `place` may report fewer candidates


def test_nothing_to_pick_says_so(tmp_path, capsys):
    """Walls fine but no pick passes the stop rule: the note says to use --count."""
    from lmplace.maps.grid import OccupancyGrid
    from lmplace.maps.ros import write_ros_map
    from lmplace.types import Raster

    cells = np.zeros((30, 30), np.int8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = 1
    path = write_ros_map(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.1, 30, 30)),
                         tmp_path / "room.yaml")
    assert main(["place", str(path), "--beams", "21", "--epsilon", "1e9",
                 "--out", str(tmp_path / "o")]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "nothing placed: the first pick's gain does not pass the stop rule" in out
    assert "--count" in out


@pytest.mark.parametrize("args, expected", [
    (["--occupied-thresh", "1.5"], "--occupied-thresh: expected a number in [0, 1], got 1.5"),
    (["--free-thresh", "-0.1"], "--free-thresh: expected a number in [0, 1], got -0.1"),
    (["--occupied-thresh", "0.3", "--free-thresh", "0.4"],
     "expected 0 <= free < occupied <= 1, got --free-thresh 0.4 and --occupied-thresh 0.3"),
    (["--free-thresh", "0.7"], "free_thresh: must be less than occupied_thresh (0.65), got 0.7 "
                               "(with --free-thresh 0.7)"),
])
def test_bad_thresholds_are_one_line(tmp_path, grey_map, capsys, args, expected):
    assert main(["place", str(grey_map), *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_only_clutter_says_so(tmp_path, capsys):
    """A floor whose only occupied pixels are specks: every candidate is clutter, and the note
    says so and what to try."""
    from lmplace.maps.grid import UNKNOWN, OccupancyGrid
    from lmplace.maps.ros import write_ros_map
    from lmplace.types import Raster

    cells = np.full((40, 40), UNKNOWN, np.int8)
    cells[2:-2, 2:-2] = 0
    for r, c in ((10, 10), (10, 30), (30, 20)):
        cells[r, c] = 1
    path = write_ros_map(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.1, 40, 40)),
                         tmp_path / "specks.yaml")
    assert main(["place", str(path), "--beams", "21", "--out", str(tmp_path / "o")]) == 0
    out = " ".join(capsys.readouterr().out.split())
    # the thresholds look wrong too (3 occupied cells): the note names the clutter first
    assert "nothing placed: all 3 candidates are clutter" in out, out
    assert "--allow-clutter" in out
    # a budget larger than what is left says why so few are left
    assert main(["place", str(path), "--beams", "21", "--count", "2",
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "count 2 is larger than the number of candidates (0); 3 clutter sites" in err, err
    assert "--allow-clutter keeps them" in err
