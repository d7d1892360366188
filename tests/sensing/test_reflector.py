"""The reflector scanner: geometry of detection (range, incidence, occlusion, resolution),
the constellation likelihood, simulation, validation and the sensor contract."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.sensing.reflector import (
    INCIDENCE,
    OCCLUDED,
    OUT_OF_RANGE,
    OUTSIDE_FOV,
    UNRESOLVED,
    VISIBLE,
    Reflectors,
    ReflectorSensor,
    detections_from_scan,
    site_reflectors,
    visibility,
)
from lmplace.testing import check_sensor_model
from lmplace.types import Raster, Scan


def _room(pillar=True):
    """A 10 x 6 m room at 0.5 m; walls one cell thick; a pillar cell at (5.25, 3.25)."""
    c = np.zeros((12, 20), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    if pillar:
        c[6, 10] = 1
    return OccupancyGridMap(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 0.5, 12, 20)), 0.5)


def _wall(xy, normal, site=0):
    return Reflectors(np.array([site]), np.array([xy], float), np.array([normal], float))


def test_site_reflector_sits_on_the_face_and_looks_into_the_room():
    m = _room()
    bottom = 0 * 20 + 10  # row 0, col 10: the bottom wall under the room's middle
    r = site_reflectors(m, [bottom])
    np.testing.assert_allclose(r.normals[0], [0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(r.xy[0], [5.25, 0.5], atol=1e-9)  # the wall's free face


def test_range_fov_incidence_occlusion_are_told_apart():
    m = _room()
    refl = site_reflectors(m, [10])  # bottom wall at (5.25, 0.5), normal +y
    poses = np.array([[5.25, 2.0, 0.0],    # straight above: visible
                      [5.25, 5.0, 0.0],    # behind the pillar at (5.25, 3.25): occluded
                      [9.25, 1.0, 0.0],    # 4 m aside, 0.5 m up: 83° from the normal
                      [5.25, 2.0, np.pi / 2]])  # facing away, with a 180° field of view
    v = visibility(m, poses[:3], refl, max_range_m=30.0)
    assert v.reason[:, 0].tolist() == [VISIBLE, OCCLUDED, INCIDENCE]
    assert visibility(m, poses[:1], refl, max_range_m=1.0).reason[0, 0] == OUT_OF_RANGE
    assert visibility(m, poses[3:], refl, fov_deg=180.0).reason[0, 0] == OUTSIDE_FOV
    assert visibility(m, poses[2:3], refl, incidence_limit_deg=85.0).reason[0, 0] == VISIBLE
    np.testing.assert_allclose(v.ranges[0, 0], 1.5)
    np.testing.assert_allclose(v.bearings_rad[0, 0], -np.pi / 2)


def test_a_mount_is_seen_only_from_the_side_its_normal_faces():
    m = _room(pillar=False)
    refl = _wall((5.0, 3.0), (0.0, 1.0))  # free-standing, facing +y
    v = visibility(m, np.array([[5.0, 4.0, 0.0], [5.0, 2.0, 0.0]]), refl)
    assert v.reason[:, 0].tolist() == [VISIBLE, INCIDENCE]


def test_reflectors_closer_than_the_separation_are_not_resolved():
    m = _room(pillar=False)
    refl = Reflectors(np.array([1, 2, 3]), np.array([[5.0, 0.5], [5.1, 0.5], [8.0, 0.5]]),
                      np.array([[0.0, 1.0]] * 3))
    pose = np.array([[5.05, 4.0, 0.0]])  # the first two are 1.6° apart seen from here
    v = visibility(m, pose, refl, min_separation_deg=2.0)
    assert v.reason[0].tolist() == [UNRESOLVED, UNRESOLVED, VISIBLE]
    assert visibility(m, pose, refl, min_separation_deg=1.0).visible.all()


def test_true_pose_scores_best_and_a_shifted_pose_worse():
    m = _room()
    s = ReflectorSensor(false_negative_rate=0.05, false_positive_rate=0.0)
    ids = np.array([10, 15, 0 * 20 + 3, 11 * 20 + 5, 5 * 20 + 19])
    poses = np.array([[3.0, 2.0, 0.0], [3.3, 2.0, 0.0], [3.0, 2.0, 0.05], [7.0, 4.0, 1.0]])
    scan = s.ideal_detections(m, poses[:1], ids)[0]
    assert len(scan) >= 3 and scan.landmark.all()
    ll = s.evaluator(m, ids, working=True).log_likelihood(scan, poses)
    assert np.argmax(ll) == 0 and np.all(ll[1:] < ll[0] - 1.0)


def test_likelihood_counts_a_missed_reflector_and_a_false_one():
    m = _room(pillar=False)
    s = ReflectorSensor(false_negative_rate=0.1, false_positive_rate=0.01, n_beams=100)
    refl = Reflectors(np.array([1, 2]), np.array([[2.0, 0.5], [8.0, 0.5]]),
                      np.array([[0.0, 1.0]] * 2))
    ev = s.evaluator(m, refl, working=True)
    pose = np.array([[5.0, 3.0, 0.0]])
    full = ev.expected(pose)
    r, b = full.ranges[0], full.bearings_rad[0]
    both = ev.score(r, b, full)[0]
    one = ev.score(r[:1], b[:1], full)[0]
    extra = ev.score(np.append(r, 4.0), np.append(b, 1.0), full)[0]
    sr, sb = s.range_noise_m, math.radians(s.bearing_noise_deg)
    hit = math.log(0.9) - math.log(2 * math.pi * sr * sb)
    clutter = math.log(s.clutter_per_scan / (30.0 * 2 * math.pi))
    assert both == pytest.approx(2 * hit)
    assert one == pytest.approx(hit + math.log(0.1))
    assert extra == pytest.approx(2 * hit + clutter)


def test_simulate_noise_misses_and_false_detections_are_seeded():
    m = _room()
    ids = np.array([10, 15, 3, 11 * 20 + 5])
    pose = np.array([3.0, 2.0, 0.3])
    exact = ReflectorSensor(range_noise_m=1e-9, bearing_noise_deg=1e-9, false_negative_rate=0.0,
                            false_positive_rate=0.0)
    ideal = exact.ideal_detections(m, pose[None], ids, working=False)[0]
    sim = exact.simulate(m, ids, pose, np.random.default_rng(1))
    np.testing.assert_allclose(sim.ranges, ideal.ranges, atol=1e-6)
    assert sim.hit_ids.tolist() == ideal.hit_ids.tolist()
    noisy = ReflectorSensor(false_negative_rate=0.5, false_positive_rate=0.2)
    a = noisy.simulate(m, ids, pose, np.random.default_rng(7))
    b = noisy.simulate(m, ids, pose, np.random.default_rng(7))
    assert np.array_equal(a.ranges, b.ranges) and np.array_equal(a.hit_ids, b.hit_ids)
    assert (a.hit_ids == -1).any(), "false reflectors at 20 % of 360 probe beams"
    counts = [np.sum(noisy.simulate(m, ids, pose, np.random.default_rng(s)).hit_ids >= 0)
              for s in range(200)]
    assert abs(np.mean(counts) / len(ideal) - 0.5) < 0.1


def test_laser_scans_merge_into_one_detection_per_stripe():
    b = np.radians([-10.0, -9.5, -9.0, 40.0, 179.6, -179.6])
    r = np.array([2.0, 2.0, 2.0, 3.0, 1.0, 1.0])
    scan = Scan(r, np.array([True, True, True, True, True, True]), b)
    dr, db = detections_from_scan(scan)
    assert len(dr) == 3  # the stripe at -9.5°, the one at 40° and the one across ±180°
    np.testing.assert_allclose(np.sort(np.degrees(db))[:2], [-9.5, 40.0], atol=0.05)
    assert abs(abs(np.degrees(db)).max() - 180.0) < 0.05


@pytest.mark.parametrize("kwargs, field", [
    ({"max_range_m": 0}, "max_range_m"), ({"fov_deg": 400}, "fov_deg"),
    ({"incidence_limit_deg": 95}, "incidence_limit_deg"),
    ({"min_separation_deg": -1}, "min_separation_deg"), ({"range_noise_m": 0}, "range_noise_m"),
    ({"bearing_noise_deg": -1}, "bearing_noise_deg"),
    ({"false_negative_rate": 1.0}, "false_negative_rate"),
    ({"false_positive_rate": 2}, "false_positive_rate"), ({"n_beams": 0}, "n_beams"),
])
def test_validation_names_the_parameter(kwargs, field):
    with pytest.raises(InputError, match=field):
        ReflectorSensor(**kwargs)


@settings(max_examples=40, deadline=None)
@given(hst.floats(0.6, 9.4), hst.floats(0.6, 5.4), hst.floats(-np.pi, np.pi),
       hst.floats(10.0, 80.0), hst.floats(1.0, 12.0))
def test_detected_means_in_range_and_within_the_incidence_limit(x, y, th, limit, max_range):
    m = _room()
    ids = np.array([3, 10, 15, 11 * 20 + 5, 11 * 20 + 14, 5 * 20 + 19, 4 * 20])
    refl = site_reflectors(m, ids)
    v = visibility(m, np.array([[x, y, th]]), refl, max_range_m=max_range,
                   incidence_limit_deg=limit)
    seen = v.visible[0]
    d = np.array([x, y]) - refl.xy
    cos = np.sum(d * refl.normals, 1) / np.linalg.norm(d, axis=1)
    assert (v.ranges[0, seen] <= max_range).all()
    assert (cos[seen] >= math.cos(math.radians(limit)) - 1e-12).all()


def test_contract(tiny_map):
    check_sensor_model(ReflectorSensor(), tiny_map)
