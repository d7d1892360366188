"""Forbidden and mountable masks restrict candidates; misaligned masks are refused."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.maps.ros import write_ros_map
from lmplace.placement import allowed_sites, read_mask
from lmplace.types import Raster


def _room(resolution_m=0.1, size_m=4.0):
    n = int(round(size_m / resolution_m))
    cells = np.zeros((n, n), dtype=np.int8)
    cells[:2, :] = cells[-2:, :] = cells[:, :2] = cells[:, -2:] = 1
    return OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, resolution_m, n, n))


def _mask_like(grid, marked):
    cells = np.where(marked, 1, 0).astype(np.int8)
    return OccupancyGrid(cells, grid.raster)


def test_forbidden_and_mountable(tmp_path):
    grid = _room()
    m = OccupancyGridMap(grid, 0.5)
    sites = m.candidates()
    left = np.zeros(grid.shape, dtype=bool)
    left[:, :20] = True  # x < 2 m
    write_ros_map(_mask_like(grid, left), tmp_path / "left.yaml")
    mask = read_mask(tmp_path / "left.yaml", m)
    forbidden = allowed_sites(m, forbidden=mask)
    mountable = allowed_sites(m, mountable=mask)
    x = dict(zip(sites.ids.tolist(), sites.positions[:, 0], strict=True))
    assert forbidden.size and all(x[s] > 2.0 for s in forbidden)
    assert mountable.size and all(x[s] < 2.0 for s in mountable)
    assert len(forbidden) + len(mountable) == len(sites)
    both = allowed_sites(m, forbidden=mask, mountable=mask)
    assert both.size == 0


def test_mask_with_other_resolution_or_size_is_refused(tmp_path):
    grid = _room()
    m = OccupancyGridMap(grid, 0.5)
    coarse = _room(resolution_m=0.2)
    write_ros_map(_mask_like(coarse, np.ones(coarse.shape, bool)), tmp_path / "coarse.yaml")
    with pytest.raises(InputError, match=r"coarse.yaml: resolution: mask resolution 0.2"):
        read_mask(tmp_path / "coarse.yaml", m)
    small = _room(size_m=3.0)
    write_ros_map(_mask_like(small, np.ones(small.shape, bool)), tmp_path / "small.yaml")
    with pytest.raises(InputError, match=r"small.yaml: image: mask size 30x30 px"):
        read_mask(tmp_path / "small.yaml", m)
    shifted = OccupancyGrid(grid.cells, Raster(1.0, 0.0, 0.0, 0.1, *grid.shape))
    write_ros_map(shifted, tmp_path / "shifted.yaml")
    with pytest.raises(InputError, match=r"shifted.yaml: origin"):
        read_mask(tmp_path / "shifted.yaml", m)
