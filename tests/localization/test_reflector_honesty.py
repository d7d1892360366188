"""The reflector localizer's honesty rules (docs/reflectors.md, "The localizer"): a fix resting
on three detections is refused when two of them fit another pose the map allows (there the
third would be a false detection), small scans find the truth despite two false detections,
and the tracker re-localizes when a clear global fix contradicts it or it leaves free space."""

from __future__ import annotations

import numpy as np

from lmplace.localization.reflector import ConstellationMatcher, ReflectorLocalizer
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.sensing.reflector import ReflectorSensor, site_reflectors
from lmplace.types import Raster


def _observe(xy, pose):
    d = np.asarray(xy, float) - pose[:2]
    return np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - pose[2]


def _room(width_px=400, height_px=200):
    """An empty ``20 x 10`` m room at 0.05 m: the same turned by 180° about its centre."""
    c = np.zeros((height_px, width_px), np.int8)
    c[:2, :] = c[-2:, :] = c[:, :2] = c[:, -2:] = 1
    return OccupancyGridMap(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 0.05, height_px, width_px)),
                            0.5)


def _site(m, xy):
    sites = m.candidates()
    return int(sites.ids[np.argmin(np.hypot(*(sites.positions - np.asarray(xy)).T))])


def _turned(xy, centre=(10.0, 5.0)):
    return 2 * np.asarray(centre) - np.asarray(xy)


def _two_plus_false(m):
    """Reflectors A, B, A*, B*, C* (* = turned by 180° about the centre), C not installed; the
    truth T sees A and B (the rest missed) and a false detection at C: at T* the scan is
    A*, B*, C*, three inliers, while the truth explains only two."""
    a, b, c = (2.75, 0.25), (19.75, 2.75), (6.25, 9.75)  # site centres
    ids = [_site(m, p) for p in (a, b, _turned(a), _turned(b), _turned(c))]
    refl = site_reflectors(m, [_site(m, a), _site(m, b), _site(m, c)])
    truth = np.array([8.0, 4.0, 0.3])
    r, br = _observe(refl.xy, truth)
    return ids, truth, r, br


def test_a_three_detection_fix_whose_pair_fits_the_truth_is_refused():
    m = _room()
    ids, truth, r, b = _two_plus_false(m)
    sensor = ReflectorSensor()
    loc = ReflectorLocalizer(m, sensor, ids)
    fix = loc.matcher.match(r, b)
    assert fix.hypotheses and fix.hypotheses[0].inliers == 3
    wrong = fix.hypotheses[0].pose
    assert np.hypot(*(wrong[:2] - _turned(truth[:2]))) < 0.05  # the look-alike at T*
    assert fix.ambiguous and fix.pose is None and fix.look_alikes > 0
    # without the rule the same matcher takes the look-alike: a false fix
    guessing = ReflectorLocalizer(m, sensor, ids, robust_inliers=0).matcher.match(r, b)
    assert guessing.pose is not None and np.hypot(*(guessing.pose[:2] - truth[:2])) > 1.0
    # the localizer stays lost instead of tracking the wrong pose
    loc.init_global(20, np.random.default_rng(0))
    from lmplace.types import Scan

    loc.step(None, Scan(ranges=r, bearings_rad=b, landmark=np.ones(len(r), bool)))
    assert loc.diagnostics()["tracking"] == 0.0 and loc.diagnostics()["ambiguous"] == 1.0


def test_a_three_detection_fix_without_a_look_alike_is_taken():
    # no map: three reflectors whose pair distances differ, nothing else to fit
    xy = np.array([[0.0, 0.0], [9.0, 0.0], [2.0, 5.0]])  # sides 9, 8.6 and 5.4 m
    pose = np.array([3.0, 1.5, 0.4])
    fix = ConstellationMatcher(xy, max_range_m=30.0).match(*_observe(xy, pose))
    assert not fix.ambiguous and fix.look_alikes == 0
    assert np.hypot(*(fix.pose[:2] - pose[:2])) < 1e-6
    # another reflector pair as long as one side of the triangle: a look-alike without a map
    more = np.vstack([xy, [[30.0, 30.0], [39.0, 30.0]]])
    fix = ConstellationMatcher(more, max_range_m=30.0).match(*_observe(xy, pose))
    assert fix.ambiguous and fix.pose is None and fix.look_alikes > 0


def test_four_inliers_are_not_checked_for_look_alikes():
    xy = np.array([[0.0, 0.0], [7.0, 0.0], [2.0, 5.0], [6.0, 6.0], [30.0, 30.0], [37.0, 30.0]])
    pose = np.array([3.0, 1.5, 0.4])
    fix = ConstellationMatcher(xy, max_range_m=30.0).match(*_observe(xy[:4], pose))
    assert fix.pose is not None and fix.look_alikes == 0
    assert np.hypot(*(fix.pose[:2] - pose[:2])) < 1e-6


def test_a_small_scan_with_two_false_detections_still_finds_the_truth():
    # three reflectors seen and two false detections placed where the three check points
    # farthest from the true base pairs fall: the truth must still be a hypothesis
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 40, (60, 2))
    pose = np.array([20.0, 20.0, 0.7])
    d = np.hypot(*(xy - pose[:2]).T)
    seen = np.argsort(d)[[0, 3, 6]]
    r, b = _observe(xy[seen], pose)
    r = np.append(r, [14.0, 13.0])
    b = np.append(b, [2.5, -2.0])
    fix = ConstellationMatcher(xy, max_range_m=30.0, robust_inliers=0).match(r, b)
    poses = np.array([h.pose for h in fix.hypotheses])
    assert len(poses) and np.any(np.hypot(*(poses[:, :2] - pose[:2]).T) < 1e-3)


def _corridor():
    """A 40 x 4 m corridor with reflectors every 4 m on both long walls and one more that
    breaks the period near x = 12 m."""
    c = np.zeros((80, 800), np.int8)
    c[:2, :] = c[-2:, :] = c[:, :2] = c[:, -2:] = 1
    m = OccupancyGridMap(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 0.05, 80, 800)), 0.5)
    pts = [(x, 0.25) for x in np.arange(2.0, 39.0, 4.0)] + \
        [(x, 3.75) for x in np.arange(4.0, 39.0, 4.0)] + [(13.3, 3.75)]
    return m, [_site(m, p) for p in pts]


def test_a_clear_global_fix_outside_the_gate_relocalizes_the_tracker():
    m, ids = _corridor()
    s = ReflectorSensor(false_positive_rate=0.0, false_negative_rate=0.0, max_range_m=10.0)
    truth = np.array([12.0, 2.0, 0.0])
    scan = s.simulate(m, ids, truth, np.random.default_rng(1))
    shifted = truth + np.array([8.0, 0.0, 0.0])  # two periods on: the walls' reflectors agree
    loc = ReflectorLocalizer(m, s, ids)
    loc.init_tracking(shifted, np.array([0.02, 0.02, 0.01]), 20, np.random.default_rng(0))
    loc.step(None, scan)
    d = loc.diagnostics()
    # the shifted pose associates enough of the walls' reflectors to pass the innovation
    # test; the period-breaking reflector makes the scan's own fix clear and far likelier
    assert d["associated"] >= max(2.0, 0.5 * d["expected"])
    assert d.get("contradicted", 0.0) == 1.0 and d["relocalized"] == 1.0
    assert d["tracking"] == 1.0
    assert np.hypot(*(loc.estimate()[:2] - truth[:2])) < 0.05


def test_a_tracker_that_left_free_space_relocalizes():
    m, ids = _corridor()
    s = ReflectorSensor(false_positive_rate=0.0, false_negative_rate=0.0, max_range_m=10.0)
    truth = np.array([12.0, 2.0, 0.0])
    scan = s.simulate(m, ids, truth, np.random.default_rng(1))
    loc = ReflectorLocalizer(m, s, ids, min_associated_share=0.0, min_associated=0)
    loc.init_tracking(np.array([12.0, 5.0, 0.0]), np.array([0.02, 0.02, 0.01]), 20,
                      np.random.default_rng(0))  # outside the corridor
    loc.step(None, scan)
    d = loc.diagnostics()
    assert d.get("left_free_space", 0.0) == 1.0 and d["relocalized"] == 1.0
    assert np.hypot(*(loc.estimate()[:2] - truth[:2])) < 0.05
