"""Fixtures of the lmplace-open3d tests: the symmetric building as grid, cloud and mesh."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def symmetric_grid():
    from lmplace.maps.synthetic import make_environment

    return make_environment("symmetric")


@pytest.fixture(scope="session")
def symmetric_maps(symmetric_grid):
    """``{"grid", "points", "mesh"}`` maps of the symmetric building at 0.5 m."""
    from lmplace_open3d.convert import grid_to_mesh, grid_to_points
    from lmplace_open3d.maps import MeshMap, PointCloudMap

    from lmplace.maps.grid import OccupancyGridMap

    v, t = grid_to_mesh(symmetric_grid, 2.0)
    return {"grid": OccupancyGridMap(symmetric_grid, 0.5),
            "points": PointCloudMap(grid_to_points(symmetric_grid, 2.0)),
            "mesh": MeshMap(v, t)}
