"""``lmplace place`` on Open3D maps end to end: a ROS map converted to a mesh (and a cloud)
places again, with mount points from the geometry's own surfaces."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.maps import load_map
from lmplace.maps.ros import write_ros_map
from lmplace.testing import make_tiny_grid


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("place3d")
    yaml_path = write_ros_map(make_tiny_grid(), tmp / "map.yaml")
    for to, name in (("mesh", "walls.ply"), ("points", "walls.pcd")):
        assert main(["maps", "convert", str(yaml_path), "--to", to, "--height", "1.6",
                     "--out", str(tmp / name)]) == 0
    return tmp


@pytest.mark.parametrize("name, kind", [("walls.ply", "open3d-mesh"),
                                        ("walls.pcd", "open3d-points")])
def test_place_on_a_converted_map_writes_mounts_on_its_surfaces(converted, name, kind, capsys):
    out = converted / f"out-{kind}"
    assert main(["place", str(converted / name), "--map-kind", kind, "--beams", "21",
                 "--count", "2", "--out", str(out)]) == 0
    assert "greedy: 2 landmarks" in " ".join(capsys.readouterr().out.split())
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    assert len(doc["landmarks"]) == 2 and (out / "placement.png").stat().st_size > 0
    m = load_map(converted / name, kind, working_resolution_m=0.5)
    for entry in doc["landmarks"]:
        mount = entry["mount"]
        p = np.array([mount["x"], mount["y"]])
        n = np.array(mount["normal"])
        assert abs(np.hypot(*n) - 1) < 1e-6
        # on the surface (the exact geometry), facing free space, at the sensor plane
        assert m.scene.distance(p[None])[0] < 0.02 + m._surface_radius_m
        assert m.is_free((p + 0.15 * n)[None])[0]
        assert not m.is_free((p - 0.1 * n)[None])[0]
        assert mount["height_m"] == pytest.approx(0.8)  # the middle of a 1.6 m extrusion
        assert mount["beams"] > 0 and mount["width_m"] <= 0.4


def test_mesh_mounts_take_the_meshs_face_normals(converted):
    """The converted grid's walls are axis-aligned: every mesh mount normal is an axis."""
    from lmplace.placement.mounts import surface_mount_points
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import build_problem

    m = load_map(converted / "walls.ply", "open3d-mesh", working_resolution_m=0.5)
    problem = build_problem(m, LikelihoodFieldSensor(n_beams=21))
    mounts = surface_mount_points(problem, problem.candidates.ids, strict=False)
    seen = [mt for mt in mounts if mt is not None]
    assert len(seen) >= 0.8 * len(mounts)
    for mt in seen:
        assert min(abs(mt.normal_x), abs(mt.normal_y)) < 1e-6
