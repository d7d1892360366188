"""Open3D point-cloud and triangle-mesh maps for lmplace (map kinds ``open3d-points`` and
``open3d-mesh``), and conversion of occupancy grids to clouds and meshes.

The public names are imported lazily, so ``import lmplace_open3d`` works without Open3D; using
them imports Open3D and raises a clear :class:`lmplace.errors.LmplaceError` if it cannot load.
"""

from __future__ import annotations

__version__ = "0.1.0"

_EXPORTS = {
    "PointCloudMap": "lmplace_open3d.maps",
    "MeshMap": "lmplace_open3d.maps",
    "PlanarMap": "lmplace_open3d.maps",
    "load_points": "lmplace_open3d.maps",
    "load_mesh": "lmplace_open3d.maps",
    "convert_grid": "lmplace_open3d.convert",
    "grid_to_points": "lmplace_open3d.convert",
    "grid_to_mesh": "lmplace_open3d.convert",
    "write_points": "lmplace_open3d.convert",
    "write_mesh": "lmplace_open3d.convert",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'lmplace_open3d' has no attribute {name!r}")
