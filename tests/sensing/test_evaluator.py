"""The sensor's evaluator (eq. 7-8 with mixture, combination and temperature) on every path equals
a direct per-beam formula written here: compiled tables, point-query fallback on a map without
distance rasters, and the filter (MCL) and reference engine that score through it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from lmplace.interfaces import MapModel
from lmplace.localization.mcl import MonteCarloLocalizer
from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.types import Raster, Scan


def _map(yaw=0.0, origin=(1.0, -2.0)) -> OccupancyGridMap:
    c = np.zeros((16, 24), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    c[5:9, 10] = 1
    c[11, 3:7] = 1
    return OccupancyGridMap(OccupancyGrid(c, Raster(origin[0], origin[1], yaw, 0.25, 16, 24)),
                            0.5)


class NoRasters(MapModel):
    """The same map without distance rasters: only point queries (like an Open3D mesh map)."""

    kind = "no-rasters"

    def __init__(self, inner: MapModel):
        self.inner = inner
        self.working_resolution_m = inner.working_resolution_m

    @property
    def bounds(self):
        return self.inner.bounds

    def raycast(self, origins, angles, max_range_m, *, working=False):
        return self.inner.raycast(origins, angles, max_range_m, working=working)

    def obstacle_distance(self, points, *, working=False):
        return self.inner.obstacle_distance(points, working=working)

    def landmark_distance(self, points, landmark_ids, *, working=False):
        return self.inner.landmark_distance(points, landmark_ids, working=working)

    def candidates(self):
        return self.inner.candidates()

    def free_space(self):
        return self.inner.free_space()

    def is_free(self, points):
        return self.inner.is_free(points)


def direct(map, ids, scan, poses, sensor, *, working, z_hit=1.0, z_rand=0.0, max_range_m=None,
           temperature=1.0, combination="product"):
    """Beam by beam: endpoint, the map's distance at it (``max_dist`` beyond), the mixture of
    Thrun's table 6.3 (AMCL: unnormalized, ``1 + Σ p³``), divided by the temperature."""
    max_range_m = sensor.max_range_m if max_range_m is None else max_range_m
    ids = np.asarray(ids, dtype=np.int64)
    out = []
    for x, y, th in np.asarray(poses, dtype=float):
        total = 0.0
        for r, phi, is_lm in zip(scan.ranges, scan.bearings_rad, scan.landmark, strict=True):
            if not np.isfinite(r):
                continue
            e = np.array([[x + r * math.cos(th + phi), y + r * math.sin(th + phi)]])
            if is_lm:
                d = float(map.landmark_distance(e, ids, working=working)[0]) if len(ids) \
                    else math.inf
                sigma = sensor.sigma_landmark_m
            else:
                d = float(map.obstacle_distance(e, working=working)[0])
                sigma = sensor.sigma_range_m
            d = min(d, sensor.max_dist_m)
            if combination == "amcl":
                p = z_hit * math.exp(-d * d / (2 * sigma * sigma)) + z_rand / max_range_m
                total += p ** 3
            elif z_rand == 0.0:
                total += math.log(z_hit) + float(norm.logpdf(d, 0.0, sigma))
            else:
                total += float(np.logaddexp(math.log(z_hit) + norm.logpdf(d, 0.0, sigma),
                                            math.log(z_rand / max_range_m)))
        out.append((math.log1p(total) if combination == "amcl" else total) / temperature)
    return np.array(out)


def _scan_and_poses(m, sensor, seed=0):
    rng = np.random.default_rng(seed)
    ids = m.candidates().ids[rng.choice(len(m.candidates()), 6, replace=False)]
    true = np.array([3.2, 0.4, 0.7])
    scan = sensor.simulate(m, ids, true, rng)
    flags = scan.landmark.copy()
    flags[::5] = True  # landmark beams that hit no landmark: d_lm large
    scan = Scan(scan.ranges, flags, scan.bearings_rad, scan.hit_ids)
    poses = np.column_stack([rng.uniform(-1, 8, 40), rng.uniform(-4, 3, 40),
                             rng.uniform(-np.pi, np.pi, 40)])  # some endpoints off the map
    return ids, scan, np.vstack([true, poses])


MODELS = [
    dict(),
    dict(z_hit=0.9, z_rand=0.1),
    dict(z_hit=0.8, z_rand=0.2, temperature=10.0),
    dict(z_hit=0.5, z_rand=0.5, combination="amcl"),
    dict(z_hit=1.0, z_rand=0.0, temperature=2.5, combination="amcl"),
]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: ",".join(f"{k}={v}" for k, v in
                                                                  m.items()) or "plain")
@pytest.mark.parametrize("working", [False, True])
@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_evaluator_paths_equal_the_direct_formula(model, working, yaw):
    m = _map(yaw=yaw)
    sensor = LikelihoodFieldSensor(n_beams=25, max_range_m=5.0, sigma_range_m=0.2,
                                   sigma_landmark_m=0.35, max_dist_m=1.5)
    ids, scan, poses = _scan_and_poses(m, sensor)
    assert scan.landmark.any()
    ref = direct(m, ids, scan, poses, sensor, working=working, **model)
    tables = sensor.evaluator(m, ids, working=working, **model)
    points = sensor.evaluator(NoRasters(m), ids, working=working, **model)
    assert tables.method == "tables" and points.method == "points"
    np.testing.assert_allclose(tables(scan, poses), ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(points(scan, poses), ref, rtol=1e-9, atol=1e-9)
    t = model.get("temperature", 1.0)
    np.testing.assert_allclose(points.log_likelihood(scan, poses), ref * t, rtol=1e-9,
                               atol=1e-9)


def test_mcl_scores_the_mixture_on_maps_without_rasters():
    """The bug of issue 12: MCL dropped z_hit / z_rand on maps without distance rasters."""
    m = _map()
    sensor = LikelihoodFieldSensor(n_beams=31, max_range_m=5.0)
    ids, scan, poses = _scan_and_poses(m, sensor, seed=3)
    model = dict(z_hit=0.9, z_rand=0.1, temperature=3.0)
    for map_ in (m, NoRasters(m)):
        mcl = MonteCarloLocalizer(map_, sensor, ids, **model)
        idx = mcl.select_beams(scan)
        sub = Scan(scan.ranges[idx], scan.landmark[idx], scan.bearings_rad[idx])
        ref = direct(m, ids, sub, poses, sensor, working=False, **model)
        np.testing.assert_allclose(mcl.scan_log_likelihood(scan, poses) / 3.0, ref,
                                   rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(mcl.evaluator(sub, poses), ref, rtol=1e-9, atol=1e-9)
    plain = direct(m, ids, sub, poses[:1], sensor, working=False)
    mixed = direct(m, ids, sub, poses[:1], sensor, working=False, z_hit=0.9, z_rand=0.1)
    assert mixed[0] != pytest.approx(plain[0])  # the mixture matters for this scan


def test_reference_engine_scores_through_the_evaluator():
    from lmplace.uniqueness.problem import build_problem
    from lmplace.uniqueness.reference import ReferenceEngine

    m = _map(origin=(0.0, 0.0))
    sensor = LikelihoodFieldSensor(n_beams=9, max_range_m=4.0, sigma_landmark_m=0.4)
    problem = build_problem(m, sensor, n_theta=2)
    engine = ReferenceEngine(problem)
    ids = tuple(int(i) for i in problem.candidates.ids[:3])
    for x in (0, len(problem.states) // 2):
        row = engine.loglik_row(x, ids)
        flags = np.isin(problem.scans.hit_ids[x], ids) & (problem.scans.hit_ids[x] >= 0)
        scan = Scan(problem.scans.ranges[x], flags, problem.scans.bearings_rad)
        ref = direct(m, ids, scan, problem.states.poses, sensor, working=True)
        np.testing.assert_allclose(row, ref, rtol=1e-9, atol=1e-9)
        assert row[x] == pytest.approx(row.max())


def test_bad_weighting_names_the_option():
    from lmplace.errors import InputError

    m = _map()
    s = LikelihoodFieldSensor(n_beams=5)
    for opts, field in [(dict(z_hit=-1), "z_hit"), (dict(z_hit=0, z_rand=0), "z_hit"),
                        (dict(temperature=0), "temperature"),
                        (dict(combination="max"), "combination")]:
        with pytest.raises(InputError, match=field):
            s.evaluator(m, (), **opts)


def test_gaussian_field_declares_the_parameters():
    s = LikelihoodFieldSensor(sigma_range_m=0.3, sigma_landmark_m=0.4, max_dist_m=1.5)
    assert s.gaussian_field() == (0.3, 0.4, 1.5)
    assert s.gaussian_field().sigma_landmark_m == 0.4
