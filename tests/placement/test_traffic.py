"""Traffic weights from logged poses and rasters; ``lmplace place --traffic``."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.errors import InputError
from lmplace.maps.carmen import MapTransform
from lmplace.placement.traffic import (
    heading_kernel,
    log_traffic_weights,
    pose_traffic_weights,
    raster_traffic_weights,
    traffic_weights,
    traffic_weights_reference,
)
from lmplace.testing import write_ascii_map
from lmplace.types import StateSpace


def states(n_cells=6, n_theta=4, res=0.5):
    ij = np.array([(i, j) for i in range(n_cells) for j in range(n_cells)])
    xy = (ij + 0.5) * res
    theta = 2 * np.pi * np.arange(n_theta) / n_theta
    return StateSpace(np.repeat(xy, n_theta, axis=0), np.tile(theta, len(xy)),
                      np.repeat(np.arange(len(xy)), n_theta), np.tile(np.arange(n_theta), len(xy)),
                      n_theta)


def write_log(path, poses):
    lines = [f"FLASER 3 1.0 1.0 1.0 {x} {y} {t} {x} {y} {t} {k}.0 host {k}.0"
             for k, (x, y, t) in enumerate(poses)]
    path.write_text("\n".join(lines) + "\n")
    return path


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 4), st.floats(-1, 4), st.floats(-4, 4)), min_size=1,
                max_size=12), st.floats(0.2, 1.5), st.floats(10, 120), st.floats(0, 0.5),
       st.sampled_from([1, 4, 8]))
def test_fast_weights_equal_the_double_loop(poses, kernel_m, kernel_deg, floor, n_theta):
    s = states(n_theta=n_theta)
    poses = np.array(poses)
    try:
        want = traffic_weights_reference(s, poses, kernel_m=kernel_m,
                                         kernel_heading_deg=kernel_deg, floor=floor)
    except InputError:
        with pytest.raises(InputError, match="no logged pose"):
            pose_traffic_weights(s, poses, kernel_m=kernel_m, kernel_heading_deg=kernel_deg,
                                 floor=floor)
        return
    got = pose_traffic_weights(s, poses, kernel_m=kernel_m, kernel_heading_deg=kernel_deg,
                               floor=floor)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12)
    assert got.mean() == pytest.approx(1.0) and (got >= 0).all()


def test_headings_are_kept_and_the_kernel_spreads_positions():
    s = states()
    w = pose_traffic_weights(s, [[1.25, 1.25, 0.0]]).reshape(-1, 4)  # one pose, heading east
    cell = 2 * 6 + 2  # the cell at (1.25, 1.25)
    assert np.argmax(w[cell]) == 0 and w[cell, 0] > w[cell, 2] * 10
    assert w[cell].sum() == w.sum(axis=1).max()  # the nearest cell weighs most
    far = 5 * 6 + 5
    assert w[far].sum() == 0  # beyond 3 kernel widths
    assert np.allclose(heading_kernel(np.array([0.3]), 4, 45).sum(), 1)


def test_log_weights_use_the_map_transform(tmp_path):
    s = states()
    path = write_log(tmp_path / "run.log", [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
    shifted = log_traffic_weights(s, path, map_transform=MapTransform(1.25, 1.25, 90.0))
    direct = pose_traffic_weights(s, [[1.25, 1.25, math.pi / 2]] * 2)
    assert np.allclose(shifted, direct)
    callable_ = traffic_weights(path, map_transform=MapTransform(1.25, 1.25, 90.0))
    assert np.allclose(callable_(s), direct)


def test_raster_weights_dark_is_busy(tmp_path):
    from PIL import Image

    s = states()
    img = np.full((6, 6), 255, np.uint8)
    img[:, :3] = 0  # the left half (image columns 0-2) is busy
    Image.fromarray(img).save(tmp_path / "traffic.png")
    (tmp_path / "traffic.yaml").write_text(yaml.safe_dump({
        "image": "traffic.png", "resolution": 0.5, "origin": [0.0, 0.0, 0.0], "negate": 0,
        "occupied_thresh": 0.65, "free_thresh": 0.196}))
    w = raster_traffic_weights(s, tmp_path / "traffic.yaml", floor=0.0)
    left = s.xy[:, 0] < 1.5
    assert np.allclose(w[left], 2.0) and np.allclose(w[~left], 0.0)
    with pytest.raises(InputError, match="--map-transform"):
        traffic_weights(tmp_path / "traffic.yaml", map_transform=MapTransform())
    with pytest.raises(InputError, match="not found"):
        traffic_weights(tmp_path / "nope.log")


def test_place_with_traffic_puts_landmarks_where_robots_drive(tmp_path):
    """Two identical rooms; robots only drive in the left one: the weighted layout's landmarks
    are all seen from it, the unweighted one's are not."""
    from lmplace.cli import main

    rows = ["#################",
            "#.......#.......#",
            "#...............#",
            "#.......#.......#",
            "#.......#.......#",
            "#################"]
    map_yaml = write_ascii_map(rows, tmp_path / "map.yaml")
    log = write_log(tmp_path / "left.log", [(x, y, t) for x in (1.0, 1.8, 2.6, 3.4)
                                            for y in (1.2, 2.0) for t in (0.0, 3.14)])
    common = ["--count", "3", "--beams", "21", "--max-range", "5"]
    assert main(["place", str(map_yaml), "--traffic", str(log), "--out", str(tmp_path / "w"),
                 *common]) == 0
    weighted = yaml.safe_load((tmp_path / "w" / "landmarks.yaml").read_text())
    assert weighted["traffic"] == str(log)
    xs = [e["mount"]["x"] for e in weighted["landmarks"]]
    assert all(x < 4.5 for x in xs), xs  # in or on the walls of the left room
    assert main(["place", str(map_yaml), "--out", str(tmp_path / "u"), *common]) == 0
    plain = yaml.safe_load((tmp_path / "u" / "landmarks.yaml").read_text())
    assert [e["id"] for e in plain["landmarks"]] != [e["id"] for e in weighted["landmarks"]]


@pytest.mark.parametrize("args, expected", [
    (["--traffic", "nope.log"], "nope.log: --traffic: file not found"),
    (["--traffic", "LOG", "--map-transform", "1,2"], "--map-transform: expected x,y,yaw_deg"),
    (["--mount-height", "-1"], "height_m: expected metres > 0"),
])
def test_place_traffic_and_mount_options_fail_in_one_line(tmp_path, capsys, args, expected):
    from wall_maps import room_grid

    from lmplace.cli import main
    from lmplace.maps.ros import write_ros_map

    map_yaml = write_ros_map(room_grid(), tmp_path / "map.yaml")
    log = write_log(tmp_path / "run.log", [(0.5, 0.5, 0.0)])
    args = [str(log) if a == "LOG" else str(tmp_path / a) if a == "nope.log" else a
            for a in args]
    assert main(["place", str(map_yaml), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
