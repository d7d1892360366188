"""Synthetic environments: deterministic, closed, the designed (a)symmetry, small enough."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.ros import write_ros_map
from lmplace.maps.synthetic import ENVIRONMENTS, design_grid, make_environment

KINDS = ["symmetric", "office", "irregular", "corridor"]


def test_kinds():
    assert list(ENVIRONMENTS) == KINDS


@pytest.mark.parametrize("kind", KINDS)
def test_deterministic_same_bytes(tmp_path, kind):
    a = write_ros_map(make_environment(kind), tmp_path / "a" / "map.yaml")
    b = write_ros_map(ENVIRONMENTS[kind](), tmp_path / "b" / "map.yaml")
    assert a.read_bytes() == b.read_bytes()
    assert (a.parent / "map.pgm").read_bytes() == (b.parent / "map.pgm").read_bytes()


@pytest.mark.parametrize("kind", KINDS)
def test_resolution_closed_and_small(kind):
    g = make_environment(kind)
    assert g.resolution_m == 0.05
    r = g.raster
    assert (r.origin_x_m, r.origin_y_m, r.yaw_rad) == (0.0, 0.0, 0.0)
    w = g.resample(0.5)
    assert w == design_grid(kind)  # walls survive as exactly one working cell
    free = w.free
    assert 0 < 4 * free.sum() <= 5000
    # free space is closed: no free cell 8-touches an unknown cell or the raster's edge
    touches = ndimage.binary_dilation(np.pad(w.unknown, 1, constant_values=True),
                                      structure=np.ones((3, 3)))[1:-1, 1:-1]
    assert not (touches & free).any()
    _, n = ndimage.label(free)
    assert n == 1  # one connected free space (4-connected)
    # native free space is also closed against the exterior
    touches = ndimage.binary_dilation(np.pad(g.unknown, 1, constant_values=True),
                                      structure=np.ones((3, 3)))[1:-1, 1:-1]
    assert not (touches & g.free).any()


def test_symmetric_is_mirror_symmetric():
    c = make_environment("symmetric").cells
    np.testing.assert_array_equal(c, c[::-1, :])
    np.testing.assert_array_equal(c, c[:, ::-1])
    # and each room is the same: the ten rooms' cells are identical up to mirroring
    w = design_grid("symmetric").cells
    bottom = [w[0:10, c0:c0 + 13] for c0 in (0, 12, 24, 36, 48)]
    for room in bottom[1:]:
        np.testing.assert_array_equal(room, bottom[0])
    for c0 in (0, 12, 24, 36, 48):
        np.testing.assert_array_equal(w[14:24, c0:c0 + 13], bottom[0][::-1])


@pytest.mark.parametrize("kind", ["office", "irregular", "corridor"])
def test_others_are_not_mirror_symmetric(kind):
    c = make_environment(kind).cells
    assert not np.array_equal(c, c[::-1, :])
    assert not np.array_equal(c, c[:, ::-1])


def test_state_counts_documented():
    counts = {k: 4 * int(OccupancyGridMap(make_environment(k)).working.free.sum())
              for k in KINDS}
    assert counts == {"symmetric": 4584, "office": 4524, "irregular": 3808, "corridor": 3184}


def test_unknown_kind():
    with pytest.raises(InputError, match="known: symmetric, office, irregular, corridor"):
        make_environment("castle")
