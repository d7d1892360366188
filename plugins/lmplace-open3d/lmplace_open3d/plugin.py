"""lmplace plugin module (entry point ``open3d`` in the ``lmplace`` group): two map kinds and
the ``lmplace maps convert`` command.

Importing this module does not import Open3D; the factories do, on first use.
"""

from __future__ import annotations

from lmplace import hookimpl


def open_points(path, **options):
    """Factory of map kind ``open3d-points``: ``(path, **options) -> PointCloudMap``."""
    from lmplace_open3d.maps import PointCloudMap

    return PointCloudMap.from_file(path, **options)


def open_mesh(path, **options):
    """Factory of map kind ``open3d-mesh``: ``(path, **options) -> MeshMap``."""
    from lmplace_open3d.maps import MeshMap

    return MeshMap.from_file(path, **options)


def _example(to: str, name: str):
    def example_file(folder):
        """A small map of this kind in ``folder`` (the lmplace.testing contract checks)."""
        from lmplace.testing import make_tiny_grid
        from lmplace_open3d.convert import convert_grid

        return convert_grid(make_tiny_grid(), to, folder / name)

    return example_file


open_points.example_file = _example("points", "tiny.pcd")
open_mesh.example_file = _example("mesh", "tiny.ply")

# Suffixes let ``lmplace.maps.load_map`` choose the kind; ``.ply`` holds either, so it needs
# ``--map-kind``.
open_points.suffixes = (".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts", ".ply")
open_mesh.suffixes = (".obj", ".stl", ".off", ".gltf", ".glb", ".ply")


@hookimpl
def lmplace_register_maps(register):
    register("open3d-points", open_points,
             summary="Open3D point cloud (PCD/PLY/XYZ) sliced at the sensor height")
    register("open3d-mesh", open_mesh,
             summary="Open3D triangle mesh (PLY/OBJ/STL) cut by the sensor plane")


@hookimpl
def lmplace_register_commands(register):
    from lmplace_open3d.cli import convert

    register("maps convert", convert,
             summary="Extrude a grid's walls to a point cloud or mesh (lmplace-open3d).")
