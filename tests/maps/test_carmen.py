"""CARMEN log reader, map transform and map building from a log."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.errors import InputError
from lmplace.localization.motion import relative_pose
from lmplace.maps.carmen import MapTransform, build_map_from_log, read_carmen_log

LOG = """\
# message formats defined: PARAM SYNC ODOM FLASER
PARAM robot_frontlaser_offset 0.0 nohost 0
ODOM 0 0 0 0 0 0 0.1 pippo 0.1
FLASER 4 1.0 2.0 81.83 0.5 1.0 2.0 0.1 1.0 2.0 0.1 1.0 pippo 1.0
ODOM 1.0 2.0 0.1 0 0 0 0 pippo 0
NEFF 15
ODOM 1.2 2.05 0.15 0 0 0 1.5 pippo 1.5
ODOM 1.5 2.1 0.2 0 0 0 1.9 pippo 1.9
FLASER 4 81.83 1.5 1.5 1.5 1.45 2.12 0.22 1.45 2.12 0.22 2.0 pippo 2.0
FLASER 4 1 1 1 1 1.6 2.2 0.3 1.7 2.3 0.35 3.0 pippo 3.0
"""


def _write(tmp_path, text, gz=False):
    path = tmp_path / ("log.gz" if gz else "log.txt")
    if gz:
        with gzip.open(path, "wt") as fh:
            fh.write(text)
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize("gz", [False, True])
def test_reads_scans_poses_and_odometry(tmp_path, gz):
    log = read_carmen_log(_write(tmp_path, LOG, gz))
    assert len(log) == 3 and log.n_beams == 4
    assert log.max_reading_m == 81.83
    np.testing.assert_array_equal(log.ranges[0], [1.0, 2.0, np.inf, 0.5])
    np.testing.assert_array_equal(log.ranges[1], [np.inf, 1.5, 1.5, 1.5])
    np.testing.assert_allclose(log.bearings_rad, np.linspace(-np.pi / 2, np.pi / 2, 4))
    np.testing.assert_allclose(log.poses[1], [1.45, 2.12, 0.22])
    np.testing.assert_array_equal(log.odometry[0], 0.0)
    # last ODOM before scan 1 relative to scan 0's pose
    np.testing.assert_allclose(log.odometry[1], relative_pose(np.array([1.0, 2.0, 0.1]),
                                                              np.array([1.5, 2.1, 0.2])))
    # no ODOM between scans 1 and 2: the FLASER odometry poses' difference
    np.testing.assert_allclose(log.odometry[2], relative_pose(np.array([1.45, 2.12, 0.22]),
                                                              np.array([1.7, 2.3, 0.35])))
    assert list(log.line_numbers) == [4, 9, 10]
    np.testing.assert_allclose(log.timestamps, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("bad, lineno, what", [
    ("FLASER 4 1.0 2.0 81.83 0.5 1.0 2.0 0.1 1.0 2.0\n", 4, "truncated"),
    ("FLASER 4 1.0 2.0 x 0.5 1.0 2.0 0.1 1.0 2.0 0.1 1.0 pippo 1.0\n", 4, "ranges"),
    ("FLASER four 1.0\n", 4, "integer"),
    ("FLASER 0 1.0 2.0 0.1 1.0 2.0 0.1 1.0 pippo 1.0\n", 4, ">= 1"),
    ("FLASER 3 1.0 2.0 0.5 1.0 2.0 0.1 1.0 2.0 0.1 1.0 pippo 1.0\n", 4, "earlier scans"),
])
def test_malformed_lines_name_the_line(tmp_path, bad, lineno, what):
    lines = LOG.splitlines(keepends=True)
    if "earlier" in what:
        text = "".join(lines[:4]) + bad + "".join(lines[4:])
        lineno = 5
    else:
        text = "".join(lines[:3]) + bad + "".join(lines[4:])
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=f"line {lineno}: .*{what}"):
        read_carmen_log(path)
    log = read_carmen_log(path, skip_malformed=True)
    assert log.skipped == 1


def test_truncated_odom_and_empty(tmp_path):
    text = LOG.replace("ODOM 1.2 2.05 0.15 0 0 0 1.5 pippo 1.5", "ODOM 1.2 2.05")
    with pytest.raises(InputError, match="line 7: ODOM needs 10 fields"):
        read_carmen_log(_write(tmp_path, text))
    with pytest.raises(InputError, match="no FLASER"):
        read_carmen_log(_write(tmp_path, "ODOM 0 0 0 0 0 0 1 h 1\n"))


def test_truncated_gzip_file(tmp_path):
    path = _write(tmp_path, LOG * 50, gz=True)
    data = path.read_bytes()
    cut = tmp_path / "cut.gz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated or corrupt"):
        read_carmen_log(cut)


def test_map_transform():
    t = MapTransform(10.86, 23.16, -2.9)
    p = np.array([[1.0, 2.0, 0.5]])
    yaw = math.radians(-2.9)
    expect = [math.cos(yaw) * 1 - math.sin(yaw) * 2 + 10.86,
              math.sin(yaw) * 1 + math.cos(yaw) * 2 + 23.16, 0.5 + yaw]
    np.testing.assert_allclose(t.apply(p)[0], expect)
    assert MapTransform.parse("10.86, 23.16,-2.9") == t
    for bad in ("1,2", "a,b,c", "1,2,nan"):
        with pytest.raises(InputError, match="map-transform"):
            MapTransform.parse(bad)


@settings(max_examples=100, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-180, 180),
       st.lists(st.floats(-20, 20), min_size=6, max_size=6))
def test_transform_keeps_relative_motion(x, y, yaw, vals):
    t = MapTransform(x, y, yaw)
    a = np.array(vals[:3])
    b = np.array(vals[3:])
    np.testing.assert_allclose(relative_pose(t.apply(a), t.apply(b)), relative_pose(a, b),
                               atol=1e-8)


def test_build_map_from_synthetic_log(tmp_path):
    """A robot in the middle of a square room of side 4 m: walls occupied, inside free."""
    bearings = np.linspace(-np.pi / 2, np.pi / 2, 91)
    lines = []
    for k, th in enumerate(np.linspace(0, 2 * np.pi, 8, endpoint=False)):
        a = th + bearings
        # distance to the walls of the square [-2, 2]^2 from the origin
        r = np.minimum(np.where(np.cos(a) != 0, 2 / np.abs(np.cos(a) + 1e-300), np.inf),
                       np.where(np.sin(a) != 0, 2 / np.abs(np.sin(a) + 1e-300), np.inf))
        rs = " ".join(f"{v:.4f}" for v in r)
        lines.append(f"FLASER 91 {rs} 0 0 {th:.6f} 0 0 {th:.6f} {k} h {k}")
    log = read_carmen_log(_write(tmp_path, "\n".join(lines) + "\n"), max_reading_m=80.0)
    grid = build_map_from_log(log, 0.1, max_range_m=10.0)
    r = grid.raster

    def cell(x, y):
        row, col, _ = r.cell_of(np.array([x, y]))
        return grid.cells[row, col]

    assert cell(0.0, 0.0) == 0 and cell(1.0, -1.0) == 0
    assert cell(2.0, 0.3) == 1 and cell(-0.7, -2.0) == 1
    assert cell(3.0, 3.0) == -1  # behind the walls: never seen


def test_real_logs(shared_data):
    for name, scans, beams in (("intel", 910, 180), ("freiburg-079", 4791, 360),
                               ("infinite-corridor", 1941, 180)):
        log = read_carmen_log(shared_data / "logs" / f"{name}-corrected.log.gz")
        assert len(log) == scans and log.n_beams == beams and log.skipped == 0
        assert 0 < np.isinf(log.ranges).mean() < 0.1 or name == "infinite-corridor"
        # odometry increments are close to the corrected motion (drift of a few cm)
        true = relative_pose(log.poses[:-1], log.poses[1:])
        err = np.hypot(*(log.odometry[1:, :2] - true[:, :2]).T)
        assert 0.005 < np.median(err) < 0.1


def test_intel_endpoints_fall_on_the_map_walls(shared_data):
    from lmplace.maps.grid import OccupancyGridMap

    m = OccupancyGridMap.from_yaml(shared_data / "maps" / "intel" / "intel_res0.05.yaml")
    log = read_carmen_log(shared_data / "logs" / "intel-corrected.log.gz").transformed(
        MapTransform(10.86, 23.16, -2.9))
    ends = np.concatenate([log.endpoints(k, 10.0) for k in range(0, len(log), 10)])
    d = m.obstacle_distance(ends)
    assert np.mean(d <= 0.1) > 0.9


def test_log_map_beam_through_vertices_clears_no_side_cell():
    """A 45° beam steps diagonally through vertices: the cells it only touches at a corner get
    no pass (a corner between two cells is not an opening, as in lmplace.maps.raycast)."""
    from lmplace.maps import carmen

    count = carmen._traverse_kernel()
    for x1, y1 in ((3.5, 3.5), (3.0, 3.0)):  # ends in a cell centre / exactly on a vertex
        hits = np.zeros((5, 5), np.int32)
        passes = np.zeros((5, 5), np.int32)
        count(np.array([0.5]), np.array([0.5]), np.array([x1]), np.array([y1]),
              np.array([True]), 5, 5, hits, passes)
        want = np.zeros((5, 5), np.int32)
        want[0, 0] = want[1, 1] = want[2, 2] = 1
        assert passes.tolist() == want.tolist()
        assert hits.sum() == 1 and hits[3, 3] == 1
    # off 45° the traversal is the usual one: 4-connected, every crossed cell passed
    hits[:] = 0
    passes[:] = 0
    count(np.array([0.5]), np.array([0.5]), np.array([4.5]), np.array([1.5]),
          np.array([True]), 5, 5, hits, passes)
    assert np.argwhere(passes).tolist() == [[0, 0], [0, 1], [0, 2], [1, 2], [1, 3]]
    assert hits[1, 4] == 1


# -- odometry against the truth --------------------------------------------------------------


def _log_with(odometry, poses):
    from lmplace.maps.carmen import CarmenLog

    n = len(poses)
    return CarmenLog(ranges=np.ones((n, 3)), bearings_rad=np.array([-1.0, 0.0, 1.0]),
                     poses=np.asarray(poses, float), odometry=np.asarray(odometry, float),
                     odom_poses=np.asarray(poses, float), timestamps=np.arange(n, dtype=float),
                     max_reading_m=math.inf, line_numbers=np.arange(n), source="synthetic.log")


def _shuttle(n=40):
    """A robot driving 0.1 m per scan forward, then back, then forward, then back."""
    legs = [np.arange(10), np.arange(10, 0, -1)]
    x = np.concatenate(legs + legs)
    poses = np.column_stack([0.1 * x[:n], np.zeros(n), np.zeros(n)])
    truth = np.zeros_like(poses)
    truth[1:] = relative_pose(poses[:-1], poses[1:])
    return poses, truth


def test_odometry_that_never_reverses_gets_one_warning_line():
    from lmplace.maps.carmen import check_odometry, odometry_sign_from_truth, warn_on_odometry

    poses, truth = _shuttle()
    unsigned = truth.copy()
    unsigned[:, 0] = np.abs(unsigned[:, 0])  # Freiburg 079's defect
    log = _log_with(unsigned, poses)
    result = check_odometry(log)
    assert result.never_reverses and not result.ok
    assert result.truth_backward.tolist()[:3] == [11, 12, 13]
    assert len(result.reversed_as_forward) == len(result.truth_backward) == 19
    with pytest.warns(Warning) as record:
        warn_on_odometry(log)
    (w,) = record
    line = str(w.message)
    assert "\n" not in line and "synthetic.log" in line and "19 times" in line
    assert "first scans 11, 12, 13" in line
    fixed = odometry_sign_from_truth(log)
    assert np.allclose(fixed.odometry, truth) and fixed.info["odometry_sign_from_truth"] == 19
    assert check_odometry(fixed).ok and check_odometry(_log_with(truth, poses)).ok
    assert "verdict: the odometry's translation has no sign" in result.report()


def test_odometry_often_off_the_truth_warns():
    from lmplace.maps.carmen import check_odometry

    poses, truth = _shuttle()
    bad = truth.copy()
    bad[5:10, 1] += 0.4  # five increments 40 cm off
    result = check_odometry(_log_with(bad, poses))
    assert result.off.tolist() == [5, 6, 7, 8, 9] and result.too_often_off
    assert "5 of 39 increments are off the truth" in result.warning("x")


def test_freiburg_warns_and_intel_does_not(shared_data, recwarn):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        read_carmen_log(shared_data / "logs" / "intel-corrected.log.gz")
        assert not [w for w in recwarn if "odometry" in str(w.message)]
        log = read_carmen_log(shared_data / "logs" / "freiburg-079-corrected.log.gz")
    lines = [str(w.message) for w in recwarn if "odometry never goes backward" in str(w.message)]
    assert len(lines) == 1 and "168 times" in lines[0]
    from lmplace.maps.carmen import check_odometry, odometry_sign_from_truth

    assert check_odometry(odometry_sign_from_truth(log)).ok


def test_check_log_command(shared_data, capsys):
    from lmplace.cli import main

    assert main(["maps", "check-log",
                 str(shared_data / "logs" / "freiburg-079-corrected.log.gz")]) == 0
    out = capsys.readouterr().out
    assert "truth goes back > 3 cm: 168" in out and "odometry goes back > 3 cm: 0" in out
    assert "has no sign" in out
