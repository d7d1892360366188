"""Files, bad input, the registry entry and ``lmplace maps convert``."""

from __future__ import annotations

import numpy as np
import pytest
from lmplace_open3d import _o3d
from lmplace_open3d.convert import grid_to_mesh, grid_to_points, write_mesh, write_points
from lmplace_open3d.geometry import cross_section
from lmplace_open3d.maps import MeshMap, PointCloudMap

from lmplace.cli import main
from lmplace.errors import InputError, LmplaceError
from lmplace.maps import load_map
from lmplace.maps.ros import write_ros_map
from lmplace.registry import Registry, make_plugin_manager
from lmplace.testing import make_tiny_grid


@pytest.fixture(scope="module")
def tiny_yaml(tmp_path_factory):
    return write_ros_map(make_tiny_grid(), tmp_path_factory.mktemp("grid") / "map.yaml")


# -- files and the registry ---------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
def test_point_files_round_trip(tmp_path, suffix):
    g = make_tiny_grid()
    path = write_points(grid_to_points(g, 1.0), tmp_path / f"walls{suffix}")
    m = load_map(path, "open3d-points", working_resolution_m=0.5)
    assert isinstance(m, PointCloudMap) and m.source == str(path)
    ref = PointCloudMap(grid_to_points(g, 1.0))
    assert np.array_equal(m.candidates().ids, ref.candidates().ids)


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_mesh_files_round_trip(tmp_path, suffix):
    g = make_tiny_grid()
    v, t = grid_to_mesh(g, 2.0)
    path = write_mesh(v, t, tmp_path / f"walls{suffix}")
    m = load_map(path, "open3d-mesh")
    ref = MeshMap(v, t)
    assert isinstance(m, MeshMap) and m.closed_section
    assert np.array_equal(m.candidates().ids, ref.candidates().ids)
    assert np.array_equal(m.free_space().cell_ids, ref.free_space().cell_ids)


def test_converted_mesh_is_closed_and_outward(tmp_path):
    v, t = grid_to_mesh(make_tiny_grid(), 2.0)
    a, b, normal, closed = cross_section(v, t, 1.0)
    assert bool(closed)
    tv = v[t]
    vol = np.einsum("ij,ij->i", tv[:, 0], np.cross(tv[:, 1], tv[:, 2])).sum() / 6.0
    occupied_area = make_tiny_grid().occupied.sum() * 0.05 ** 2
    assert vol == pytest.approx(occupied_area * 2.0)  # positive: outward normals


def test_plugin_is_listed_only_when_installed(monkeypatch, capsys):
    assert main(["plugins", "--kind", "map"]) == 0
    out = capsys.readouterr().out
    assert "open3d-points" in out and "open3d-mesh" in out and "lmplace-open3d" in out
    monkeypatch.setenv("LMPLACE_DISABLE_PLUGINS", "open3d")
    names = Registry(make_plugin_manager()).names("map")
    assert "open3d-points" not in names and "occupancy-grid" in names
    monkeypatch.delenv("LMPLACE_DISABLE_PLUGINS")
    assert {"open3d-points", "open3d-mesh"} <= set(Registry(make_plugin_manager()).names("map"))


# -- bad input ---------------------------------------------------------------------------
def test_empty_and_unreadable_clouds(tmp_path):
    empty = tmp_path / "empty.xyz"
    empty.write_text("")
    with pytest.raises(InputError, match=r"empty\.xyz: points: .*no points"):
        load_map(empty, "open3d-points")
    junk = tmp_path / "junk.pcd"
    junk.write_bytes(b"\x00\x01not a point cloud")
    with pytest.raises(InputError, match=r"junk\.pcd: points: "):
        load_map(junk, "open3d-points")
    with pytest.raises(InputError, match="format"):
        load_map(tmp_path / "junk.txt" if (tmp_path / "junk.txt").write_text("1 2 3") else None,
                 "open3d-points")
    with pytest.raises(InputError, match="missing.ply: path: file not found"):
        load_map(tmp_path / "missing.ply", "open3d-points")


def test_mesh_without_triangles(tmp_path):
    path = write_points(grid_to_points(make_tiny_grid(), 1.0), tmp_path / "cloud.ply")
    with pytest.raises(InputError, match=r"cloud\.ply: triangles: the mesh has no triangles"):
        load_map(path, "open3d-mesh")
    with pytest.raises(InputError, match="triangles"):
        MeshMap(np.zeros((3, 3)), np.zeros((0, 3), int))


def test_slice_height_outside_the_geometry():
    pts = grid_to_points(make_tiny_grid(), 2.0)
    with pytest.raises(InputError, match=r"slice_height_m: 5 m is outside the cloud's z range"):
        PointCloudMap(pts, slice_height_m=5.0)
    sparse = pts[np.isin(pts[:, 2], [0.0, 2.0])]
    with pytest.raises(InputError, match="slice_height_m: no point within"):
        PointCloudMap(sparse, slice_height_m=1.0)
    v, t = grid_to_mesh(make_tiny_grid(), 2.0)
    with pytest.raises(InputError, match="slice_height_m: -1 m is outside the mesh's z range"):
        MeshMap(v, t, slice_height_m=-1.0)
    flat = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(InputError, match="slice_height_m: the mesh does not cross"):
        MeshMap(flat, [[0, 1, 2]], slice_height_m=0.0)  # a floor is seen edge-on: nothing


@pytest.mark.parametrize("option,value", [("working_resolution_m", 0), ("surface_radius_m", -1),
                                          ("resolution_m", 2.0), ("working_rays", "magic"),
                                          ("start_xy_m", "here"), ("clearance_m", -0.5)])
def test_bad_options(option, value):
    with pytest.raises(InputError, match=option):
        PointCloudMap(grid_to_points(make_tiny_grid()), **{option: value})


def test_cli_reports_bad_cloud_in_one_line(tmp_path, capsys):
    empty = tmp_path / "empty.xyz"
    empty.write_text("")
    code = main(["place", str(empty), "--map-kind", "open3d-points", "--count", "1",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "no points" in err


def test_missing_open3d_is_explained(monkeypatch):
    monkeypatch.setattr(_o3d, "_MODULE", None)
    monkeypatch.setitem(__import__("sys").modules, "open3d", None)
    with pytest.raises(LmplaceError, match="pip install open3d-cpu"):
        _o3d.open3d()
    err = _o3d.explain_import_error(OSError("libusb-1.0.so.0: cannot open shared object file"))
    assert "apt-get install libusb-1.0-0" in str(err)


# -- maps convert ---------------------------------------------------------------------------
@pytest.mark.parametrize("to,suffix", [("points", ".ply"), ("points", ".pcd"),
                                       ("mesh", ".obj"), ("mesh", ".stl")])
def test_cli_convert(tiny_yaml, tmp_path, capsys, to, suffix):
    out = tmp_path / f"walls{suffix}"
    assert main(["maps", "convert", str(tiny_yaml), "--to", to, "--out", str(out),
                 "--height", "1.5"]) == 0
    assert out.is_file() and "wrote" in capsys.readouterr().out
    kind = "open3d-points" if to == "points" else "open3d-mesh"
    m = load_map(out, kind)
    assert m.slice_height_m == pytest.approx(0.75)


def test_cli_convert_bad_input(tiny_yaml, tmp_path, capsys):
    assert main(["maps", "convert", str(tiny_yaml), "--to", "mesh", "--out",
                 str(tmp_path / "walls.xyz")]) == 2
    assert "out: expected a mesh file" in capsys.readouterr().err
    assert main(["maps", "convert", str(tiny_yaml), "--to", "voxels", "--out",
                 str(tmp_path / "walls.ply")]) == 2
    assert "to: expected one of points, mesh" in capsys.readouterr().err
    assert main(["maps", "convert", str(tiny_yaml), "--to", "mesh", "--height", "0", "--out",
                 str(tmp_path / "walls.ply")]) == 2
    assert "height" in capsys.readouterr().err


def test_cli_convert_comes_from_the_plugin():
    """The core CLI does not know ``maps convert``: the plugin's command hook adds it, and with
    the plugin disabled the command is gone (docs/design.md, section 6)."""
    import os
    import subprocess
    import sys

    def maps_help(disable: str) -> str:
        env = {**os.environ, "LMPLACE_DISABLE_PLUGINS": disable}
        out = subprocess.run([sys.executable, "-m", "lmplace", "maps", "-h"], env=env,
                             capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr
        return out.stdout

    assert "Extrude a grid's walls" in maps_help("")
    assert "Extrude a grid's walls" not in maps_help("open3d")
