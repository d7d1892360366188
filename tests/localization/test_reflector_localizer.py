"""The reflector localizer: the EKF step against a hand computation, constellation matching
(every hypothesis, ambiguity on symmetric layouts, misses and false detections), tracking,
re-localization, the localizer contract and the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lmplace.cli import main
from lmplace.localization.reflector import (
    ConstellationMatcher,
    ReflectorEKF,
    ReflectorLocalizer,
    measurement_jacobian,
)
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.maps.ros import write_ros_map
from lmplace.sensing.reflector import ReflectorSensor
from lmplace.testing import check_localizer
from lmplace.types import Raster


def _observe(xy, pose):
    d = np.asarray(xy, float) - pose[:2]
    return np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - pose[2]


def test_ekf_step_equals_the_hand_computation():
    pose, cov = np.array([1.0, 2.0, 0.5]), np.diag([0.04, 0.09, 0.01])
    u, q_u = np.array([0.4, 0.1, 0.2]), np.diag([0.01, 0.01, 0.004])
    lm, rc = np.array([4.0, 3.0]), np.diag([0.02 ** 2, 0.01 ** 2])
    ekf = ReflectorEKF(pose, cov)
    ekf.predict_odometry(u, q_u)
    # by hand: x' = x ⊕ u, F and V of the composition
    c, s = math.cos(0.5), math.sin(0.5)
    x1 = np.array([1.0 + c * 0.4 - s * 0.1, 2.0 + s * 0.4 + c * 0.1, 0.7])
    f = np.array([[1, 0, -s * 0.4 - c * 0.1], [0, 1, c * 0.4 - s * 0.1], [0, 0, 1]])
    v = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p1 = f @ cov @ f.T + v @ q_u @ v.T
    np.testing.assert_allclose(ekf.x[:, 0], x1, atol=1e-12)
    np.testing.assert_allclose(ekf.P, p1, atol=1e-12)
    z = np.array([3.3, 0.05])
    ekf.update_landmark(z, lm, rc)
    dx, dy = lm - x1[:2]
    q = dx * dx + dy * dy
    h = np.array([[-dx / math.sqrt(q), -dy / math.sqrt(q), 0], [dy / q, -dx / q, -1]])
    np.testing.assert_allclose(h, measurement_jacobian(x1, lm))
    zhat = np.array([math.sqrt(q), math.atan2(dy, dx) - x1[2]])
    k = p1 @ h.T @ np.linalg.inv(h @ p1 @ h.T + rc)
    y = z - zhat
    y[1] = math.remainder(y[1], 2 * math.pi)
    x2 = x1 + k @ y
    p2 = (np.eye(3) - k @ h) @ p1 @ (np.eye(3) - k @ h).T + k @ rc @ k.T  # Joseph form
    np.testing.assert_allclose(ekf.x[:, 0], x2, atol=1e-10)
    np.testing.assert_allclose(ekf.P, p2, atol=1e-10)


def test_symmetric_layout_gives_every_hypothesis_and_says_it_is_ambiguous():
    # a 12 x 6 m rectangle: turned by 180° about its centre it looks the same
    xy = np.array([[0, 0], [12, 0], [12, 6], [0, 6]], float)
    pose = np.array([3.0, 2.0, 0.4])
    m = ConstellationMatcher(xy, max_range_m=30.0)
    fix = m.match(*_observe(xy, pose))
    assert fix.ambiguous and fix.pose is None
    poses = np.array([h.pose for h in fix.hypotheses])
    mirror = np.array([12 - 3.0, 6 - 2.0, 0.4 + math.pi])
    for want in (pose, mirror):
        err = np.hypot(*(poses[:, :2] - want[:2]).T)
        dth = np.abs([math.remainder(t - want[2], 2 * math.pi) for t in poses[:, 2]])
        assert np.any((err < 1e-6) & (dth < 1e-6)), f"{want} not among {poses}"
    assert len(fix.hypotheses) == 2


def test_breaking_the_symmetry_gives_one_fix_despite_a_miss_and_a_false_detection():
    xy = np.array([[0, 0], [12, 0], [12, 6], [0, 6], [4, 6], [7, 0]], float)
    pose = np.array([3.0, 2.0, 0.4])
    r, b = _observe(xy, pose)
    rng = np.random.default_rng(3)
    r = r + rng.normal(0, 0.02, len(r))
    b = b + rng.normal(0, math.radians(0.1), len(b))
    r, b = np.append(np.delete(r, 1), 5.0), np.append(np.delete(b, 1), 2.0)  # miss + false
    fix = ConstellationMatcher(xy, max_range_m=30.0).match(r, b)
    assert not fix.ambiguous and fix.pose is not None
    assert np.hypot(*(fix.pose[:2] - pose[:2])) < 0.05
    assert abs(math.remainder(fix.pose[2] - pose[2], 2 * math.pi)) < math.radians(1)
    assert fix.hypotheses[0].inliers == 5


def test_too_few_detections_give_no_hypothesis():
    xy = np.array([[0, 0], [12, 0], [12, 6]], float)
    fix = ConstellationMatcher(xy).match(*_observe(xy[:2], np.zeros(3)))
    assert fix.hypotheses == [] and fix.pose is None and not fix.ambiguous


def _hall():
    """A 20 x 10 m hall at 0.05 m with a wall stub, reflectors on its walls."""
    c = np.zeros((200, 400), np.int8)
    c[:2, :] = c[-2:, :] = c[:, :2] = c[:, -2:] = 1
    c[:80, 200:204] = 1
    m = OccupancyGridMap(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 0.05, 200, 400)), 0.5)
    sites = m.candidates()
    pos = sites.positions
    picks = [np.argmin(np.hypot(*(pos - p).T)) for p in
             [(3, 0.25), (8.2, 0.25), (15, 0.25), (19.75, 3), (19.75, 7.4), (14, 9.75),
              (6.3, 9.75), (0.25, 6), (0.25, 2.2), (10.25, 2.5), (12, 9.75)]]
    return m, sites.ids[picks]


def test_localizer_fixes_tracks_and_relocalizes_after_a_kidnap():
    m, ids = _hall()
    s = ReflectorSensor(false_positive_rate=0.0, false_negative_rate=0.0)
    loc = ReflectorLocalizer(m, s, ids)
    rng = np.random.default_rng(0)
    loc.init_global(100, rng)
    pose = np.array([5.0, 5.0, 0.3])
    loc.step(None, s.simulate(m, ids, pose, rng))
    assert loc.diagnostics()["tracking"] == 1.0
    assert np.hypot(*(loc.estimate()[:2] - pose[:2])) < 0.05
    u = np.array([0.5, 0.0, 0.05])
    for _ in range(4):
        pose = np.array([*pose[:2] + 0.5 * np.array([math.cos(pose[2]), math.sin(pose[2])]),
                         pose[2] + 0.05])
        loc.step(u, s.simulate(m, ids, pose, rng))
        assert np.hypot(*(loc.estimate()[:2] - pose[:2])) < 0.1
        assert loc.diagnostics()["associated"] >= 3
    kidnapped = np.array([15.0, 6.0, -2.0])
    loc.step(u, s.simulate(m, ids, kidnapped, rng))
    d = loc.diagnostics()
    assert d["relocalized"] == 1.0 and d["tracking"] == 1.0
    assert np.hypot(*(loc.estimate()[:2] - kidnapped[:2])) < 0.1
    w = loc.weights
    assert abs(w.sum() - 1) < 1e-9 and loc.particles.shape == (100, 3)


def test_contract_with_the_reflector_and_the_laser(tiny_map, tiny_sensor):
    check_localizer(ReflectorLocalizer(tiny_map, ReflectorSensor(), ()), tiny_map,
                    ReflectorSensor())
    check_localizer(ReflectorLocalizer(tiny_map, tiny_sensor, ()), tiny_map, tiny_sensor)


def test_bad_options_are_refused(tiny_map):
    with pytest.raises(ValueError, match="gate_probability"):
        ReflectorLocalizer(tiny_map, ReflectorSensor(), (), gate_probability=1.5)


def test_localize_cli_with_the_reflector(tmp_path, capsys):
    m, ids = _hall()
    path = write_ros_map(m.grid, tmp_path / "map" / "hall.yaml")
    layout = tmp_path / "layout"
    assert main(["place", str(path), "--sensor", "reflector", "--objective", "coverage",
                 "-o", str(layout), "-q"]) == 0
    out = tmp_path / "loc"
    assert main(["localize", str(path), "--landmarks", str(layout / "landmarks.yaml"),
                 "--localizer", "reflector", "--sensor", "reflector", "--trajectories", "2",
                 "--steps", "3", "--particles", "50", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "step   3: fraction within 1.5 m = 1.000" in text
    assert (out / "localization.csv").is_file()


def test_check_reports_coverage_gdop_and_ambiguous_places(tmp_path, capsys):
    m, _ = _hall()
    path = write_ros_map(m.grid, tmp_path / "map" / "hall.yaml")
    # four reflectors at the corners of the hall's rectangle, facing in: symmetric
    layout = tmp_path / "corners.csv"
    layout.write_text("x,y,normal_x,normal_y,height_m\n"
                      "2.1,0.1,0,1,0.5\n17.9,9.9,0,-1,0.5\n17.9,0.1,0,1,0.5\n2.1,9.9,0,-1,0.5\n")
    assert main(["check", str(layout), "--map", str(path), "-o", str(tmp_path / "c")]) == 0
    text = capsys.readouterr().out
    assert "4 reflectors, mounted 0.50-0.50 m high" in text
    assert "coverage:" in text and "ambiguous places:" in text
    amb = int(text.split("ambiguous places: ")[1].split(" of")[0])
    assert amb > 0  # the rectangle looks the same turned by 180°
    assert (tmp_path / "c" / "coverage.csv").is_file()
    layout.write_text("x,y,normal_x,normal_y\n2.1,0.1,0,1\n17.9,9.9,0,-1\n17.9,0.1,0,1\n"
                      "2.1,9.9,0,-1\n6.0,9.9,0,-1\n")
    assert main(["check", str(layout), "--map", str(path)]) == 0
    text = capsys.readouterr().out
    assert int(text.split("ambiguous places: ")[1].split(" of")[0]) < amb


def test_check_refuses_a_bad_normal(tmp_path, capsys):
    m, _ = _hall()
    path = write_ros_map(m.grid, tmp_path / "map" / "hall.yaml")
    layout = tmp_path / "bad.csv"
    layout.write_text("x,y,normal_x,normal_y\n2.1,0.1,0,0\n")
    assert main(["check", str(layout), "--map", str(path)]) == 2
    assert "normal" in capsys.readouterr().err


def test_check_writes_the_layout_as_dxf(tmp_path, capsys):
    ezdxf = pytest.importorskip("ezdxf")
    m, _ = _hall()
    path = write_ros_map(m.grid, tmp_path / "map" / "hall.yaml")
    layout = tmp_path / "l.csv"
    layout.write_text("x,y,normal_x,normal_y\n2.1,0.1,0,1\n17.9,9.9,0,-1\n17.9,0.1,0,1\n")
    assert main(["check", str(layout), "--map", str(path), "--dxf", str(tmp_path / "l.dxf")]) == 0
    doc = ezdxf.readfile(tmp_path / "l.dxf")
    msp = doc.modelspace()
    circles = msp.query('CIRCLE[layer=="REFLECTORS"]')
    assert len(circles) == 3
    centres = sorted((round(c.dxf.center.x, 2), round(c.dxf.center.y, 2)) for c in circles)
    assert centres[0] == (2.1, 0.1)
    walls = msp.query('LINE[layer=="WALLS"]')
    xs = [p for w in walls for p in (w.dxf.start.x, w.dxf.end.x)]
    assert len(walls) >= 8 and min(xs) == pytest.approx(0.0) and max(xs) == pytest.approx(20.0)
