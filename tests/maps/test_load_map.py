"""load_map and the occupancy-grid plugin."""

from __future__ import annotations

import pytest

from lmplace.errors import InputError, UnknownPluginError
from lmplace.interfaces import MapModel
from lmplace.maps import OccupancyGridMap, load_map, make_environment, write_ros_map
from lmplace.registry import get_registry


def test_registered():
    entry = get_registry().get("map", "occupancy-grid")
    assert entry.summary and entry.distribution == "lmplace"


def test_load_map_default_kind(tmp_path):
    path = write_ros_map(make_environment("corridor"), tmp_path / "c.yaml")
    m = load_map(path)
    assert isinstance(m, OccupancyGridMap) and isinstance(m, MapModel)
    assert m.kind == "occupancy-grid" and m.working_resolution_m == 0.5
    m = load_map(path, "occupancy-grid", working_resolution_m=1.0)
    assert m.working.resolution_m == 1.0 and m.source == str(path)


def test_load_map_unknown_kind(tmp_path):
    path = write_ros_map(make_environment("corridor"), tmp_path / "c.yaml")
    with pytest.raises(UnknownPluginError, match="unknown map kind 'voxels'.*occupancy-grid"):
        load_map(path, "voxels")


def test_load_map_unknown_suffix(tmp_path):
    with pytest.raises(InputError, match=r"the suffix '.bmp' names no map kind: pass --map-kind"):
        load_map(tmp_path / "cloud.bmp")


def test_load_map_kind_by_declared_suffix(tmp_path, lmplace_registry):
    import lmplace

    def voxels(path, **options):
        return ("voxels", str(path), options)

    voxels.suffixes = (".vox", ".ply")

    class Plugin:
        @lmplace.hookimpl
        def lmplace_register_maps(self, register):
            register("voxels", voxels)

    lmplace_registry.add_plugin(Plugin(), name="voxel-test")
    assert load_map(tmp_path / "a.VOX", working_resolution_m=0.5) == (
        "voxels", str(tmp_path / "a.VOX"), {"working_resolution_m": 0.5})
    if "open3d-points" in lmplace_registry.names("map"):
        with pytest.raises(InputError, match="claimed by several map kinds"):
            load_map(tmp_path / "a.ply")
