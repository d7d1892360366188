"""Exports of mount points: RViz MarkerArray, ROS mask, GeoJSON."""

from __future__ import annotations

import json
import math

import numpy as np
import yaml
from hypothesis import given
from hypothesis import strategies as st
from wall_maps import room, sensor

from lmplace.placement.exports import (
    MARKER,
    geojson,
    marker_array,
    mount_mask,
    mount_pixels,
    quaternion_from_yaw,
    write_geojson,
    write_marker_array,
)
from lmplace.placement.masks import allowed_sites, read_mask
from lmplace.placement.mounts import mount_points, wall_site_mask
from lmplace.uniqueness import build_problem

MARKER_FIELDS = {"header", "ns", "id", "type", "action", "pose", "scale", "color", "lifetime",
                 "frame_locked", "points", "colors", "text", "mesh_resource",
                 "mesh_use_embedded_materials"}


def mounts_of_room(**kwargs):
    m = room(**kwargs)
    problem = build_problem(m, sensor())
    ids = problem.candidates.ids[wall_site_mask(problem, problem.candidates.ids)]
    return m, mount_points(problem, ids[::3])


def rotate(q: dict, v):
    """Rotate vector ``v`` by quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    return 2 * np.dot(u, v) * u + (w * w - np.dot(u, u)) * v + 2 * w * np.cross(u, v)


@given(st.floats(-10, 10))
def test_quaternion_turns_x_onto_the_yaw(yaw):
    q = quaternion_from_yaw(yaw)
    assert math.isclose(sum(v * v for v in q.values()), 1.0)
    assert np.allclose(rotate(q, [1, 0, 0]), [math.cos(yaw), math.sin(yaw), 0], atol=1e-9)


def test_marker_array_fields_and_round_trip(tmp_path):
    _, mounts = mounts_of_room(yaw=0.4)
    array = marker_array(mounts, frame_id="map")
    markers = array["markers"]
    assert len(markers) == 3 * len(mounts)
    seen = set()
    for mk in markers:
        assert set(mk) == MARKER_FIELDS
        assert mk["header"]["frame_id"] == "map"
        assert set(mk["header"]["stamp"]) == {"sec", "nanosec"}
        assert mk["action"] == MARKER["ADD"]
        assert set(mk["pose"]) == {"position", "orientation"}
        assert set(mk["pose"]["position"]) == {"x", "y", "z"}
        assert set(mk["pose"]["orientation"]) == {"x", "y", "z", "w"}
        assert set(mk["scale"]) == {"x", "y", "z"} and all(v > 0 for v in mk["scale"].values()
                                                             if mk["type"] != 9)
        assert set(mk["color"]) == {"r", "g", "b", "a"} and mk["color"]["a"] == 1.0
        assert mk["lifetime"] == {"sec": 0, "nanosec": 0}
        assert (mk["ns"], mk["id"]) not in seen
        seen.add((mk["ns"], mk["id"]))
    stripes = [mk for mk in markers if mk["ns"] == "lmplace/stripe"]
    for mk, m in zip(stripes, mounts, strict=True):
        assert mk["type"] == MARKER["CUBE"]
        x_axis = rotate(mk["pose"]["orientation"], [1, 0, 0])
        assert np.allclose(x_axis[:2], [m.normal_x, m.normal_y], atol=1e-9)
        assert mk["scale"]["y"] == m.width_m and mk["scale"]["z"] == m.stripe_height_m
        assert mk["pose"]["position"]["z"] == m.height_m
    for name in ("markers.yaml", "markers.json"):
        path = write_marker_array(array, tmp_path / name)
        back = json.loads(path.read_text()) if name.endswith("json") else yaml.safe_load(
            path.read_text())
        assert back == array


def test_mask_reads_back_with_lmplace_and_marks_exactly_the_mount_cells(tmp_path):
    from lmplace.maps.ros import write_ros_map

    m, mounts = mounts_of_room()
    mask = mount_mask(m.grid, mounts)
    path = write_ros_map(mask, tmp_path / "mount_mask.yaml")
    back = read_mask(path, m)
    px = mount_pixels(m.grid, mounts)
    assert (px >= 0).all()
    want = np.zeros(m.grid.shape, dtype=bool)
    want[px[:, 0], px[:, 1]] = True
    assert np.array_equal(back.occupied, want)
    assert want.sum() == len(mounts)
    # used as --mask-forbidden, it removes exactly the mounted sites
    sites = m.candidates().ids
    left = allowed_sites(m, forbidden=back)
    assert set(sites) - set(left) == {mt.site_id for mt in mounts}
    wide = mount_mask(m.grid, mounts, radius_m=0.3)
    assert wide.occupied.sum() > want.sum() and (wide.occupied >= want).all()


def test_geojson_points_and_stripes(tmp_path):
    _, mounts = mounts_of_room()
    collection = geojson(mounts, offsets_m=[0.1] * len(mounts))
    path = write_geojson(collection, tmp_path / "landmarks.geojson")
    back = json.loads(path.read_text())
    assert back["type"] == "FeatureCollection" and back["frame"] == "map"
    points = [f for f in back["features"] if f["geometry"]["type"] == "Point"]
    lines = [f for f in back["features"] if f["geometry"]["type"] == "LineString"]
    assert len(points) == len(lines) == len(mounts)
    for pt, line, m in zip(points, lines, mounts, strict=True):
        assert pt["geometry"]["coordinates"] == [m.x_m, m.y_m]
        assert pt["properties"]["site_id"] == m.site_id
        a, b = np.array(line["geometry"]["coordinates"])
        assert math.isclose(np.hypot(*(b - a)), m.width_m)
        mid = 0.5 * (a + b) - (m.x_m, m.y_m)
        assert np.allclose(mid, 0.1 * np.array([-m.normal_y, m.normal_x]))
