"""Pytest plugin for lmplace and for plugin authors (entry point ``pytest11``).

Fixtures
--------
lmplace_registry
    The process registry; plugins registered through :func:`register_plugin` during a test are
    removed afterwards.
tiny_grid, tiny_map, tiny_sensor, tiny_problem
    A 6 x 4 m room (:func:`make_tiny_grid`), its occupancy-grid map at 0.5 m, a 19-beam
    likelihood-field sensor and a placement problem on them (fast engine, ``avg``).

Maps drawn in text
------------------
:func:`write_ascii_map` writes a ROS map (YAML + PGM) from rows of ``#`` and ``.``.

Contract tests (plain functions that raise ``AssertionError``)
---------------------------------------------------------------
:func:`check_map_model`, :func:`check_sensor_model`, :func:`check_engine`,
:func:`check_objective`, :func:`check_placer`, :func:`check_localizer`, :func:`check_executor`.

Every registered plugin, checked (as scikit-learn's ``parametrize_with_checks``)
-------------------------------------------------------------------------------
:func:`parametrize_with_checks` parametrizes a test over one :class:`PluginCheck` per
registered plugin of the kinds asked for (yours, the built-ins and every installed one): each
builds the plugin on the tiny fixtures with its declared defaults and runs the contract check of
its kind::

    from lmplace.testing import parametrize_with_checks

    @parametrize_with_checks(kinds=("placer",), names=("farthest-point",),
                             options={"placer:farthest-point": {"count": 3}})
    def test_my_plugin(plugin_check):
        plugin_check()

Heavy imports happen inside the fixtures and checks, so loading this plugin costs nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import pytest

from lmplace.registry import get_registry


@pytest.fixture
def lmplace_registry():
    """The registry, with runtime-registered plugins removed after the test."""
    registry = get_registry()
    before = {registry.pm.get_name(p) for p in registry.pm.get_plugins()}
    yield registry
    for plugin in list(registry.pm.get_plugins()):
        name = registry.pm.get_name(plugin)
        if name not in before:
            registry.remove_plugin(name)


def executor_probe(item: tuple[int, int]) -> list[float]:
    """A seeded trial for executor contract tests: ``(seed, n) -> n random numbers``.

    Module-level so every executor (process pools, Dask workers) can import it.
    """
    import numpy as np

    seed, n = item
    return np.random.default_rng(seed).standard_normal(n).tolist()


def check_executor(executor, n_items: int = 6) -> None:
    """Contract test: ``executor.map_unordered`` runs every item once and returns the same
    results as a plain loop, whatever the completion order."""
    items = [(1000 + i, 3 + i) for i in range(n_items)]
    expected = [executor_probe(item) for item in items]
    got: dict[int, list[float]] = {}
    for index, result in executor.map_unordered(executor_probe, items):
        assert index not in got, f"item {index} returned twice"
        got[index] = result
    assert sorted(got) == list(range(n_items)), "every item must be run exactly once"
    assert [got[i] for i in range(n_items)] == expected


# ---------------------------------------------------------------------------------------------
# Small synthetic fixtures for plugin authors
# ---------------------------------------------------------------------------------------------
def write_ascii_map(rows: list[str], path, *, x0_m: float = 0.0, y0_m: float = 0.0):
    """Write a ROS map (``path``, a YAML beside its PGM) drawn as text and return its path.

    Each character of ``rows`` (the first row at the top) is a 0.5 m block of 5 x 5 native
    cells at 0.1 m, ``#`` occupied and ``.`` free, so the default working cells of 0.5 m are
    the characters; the origin is ``(x0_m, y0_m)`` with yaw 0.
    """
    import numpy as np

    from lmplace.maps.grid import OccupancyGrid
    from lmplace.maps.ros import write_ros_map
    from lmplace.types import Raster

    code = {"#": 1, ".": 0}
    cells = np.array([[code[c] for c in r] for r in reversed(rows)], dtype=np.int8)
    cells = np.kron(cells, np.ones((5, 5), dtype=np.int8))
    return write_ros_map(OccupancyGrid(cells, Raster(x0_m, y0_m, 0.0, 0.1, *cells.shape)), path)


def make_tiny_grid():
    """A 6 x 4 m room at 0.05 m with a wall stub and a pillar (so places differ), walls 0.1 m.

    Returns an :class:`lmplace.maps.grid.OccupancyGrid` (origin (0, 0), yaw 0); at the default
    working resolution 0.5 m it has about 60 free cells.
    """
    from lmplace.maps._tiny import tiny_room

    return tiny_room()


@pytest.fixture
def tiny_grid():
    """:func:`make_tiny_grid`."""
    return make_tiny_grid()


@pytest.fixture
def tiny_map(tiny_grid):
    """An :class:`~lmplace.maps.grid.OccupancyGridMap` of :func:`make_tiny_grid` at 0.5 m."""
    from lmplace.maps.grid import OccupancyGridMap

    return OccupancyGridMap(tiny_grid, 0.5)


@pytest.fixture
def tiny_sensor():
    """A small likelihood-field sensor: 180°, 19 beams, 6 m."""
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    return LikelihoodFieldSensor(fov_deg=180.0, n_beams=19, max_range_m=6.0)


def make_placement_problem(map, sensor, *, objective=None, engine: str = "fast"):
    """A :class:`lmplace.placement.problem.PlacementProblem` (``avg`` objective by default)."""
    from lmplace.placement.problem import build_placement_problem
    from lmplace.uniqueness.objectives import AverageUniqueness

    return build_placement_problem(map, sensor, objective=objective or AverageUniqueness(),
                                   engine=engine)


@pytest.fixture
def tiny_problem(tiny_map, tiny_sensor):
    """A placement problem on :func:`tiny_map` with :func:`tiny_sensor` (fast engine, avg)."""
    return make_placement_problem(tiny_map, tiny_sensor)


# ---------------------------------------------------------------------------------------------
# Contract tests: call them from your plugin's tests with your implementation
# ---------------------------------------------------------------------------------------------
def _rays_from_free_space(map, n_rays: int, seed: int):
    import numpy as np

    rng = np.random.default_rng(seed)
    free = map.free_space()
    pick = rng.integers(len(free), size=n_rays)
    return np.asarray(free.positions, float)[pick], rng.uniform(-np.pi, np.pi, n_rays)


def check_map_model(map, *, n_rays: int = 300, max_range_m: float = 8.0, seed: int = 0) -> None:
    """Contract test of a :class:`~lmplace.interfaces.MapModel`.

    Checks bounds, sites (stable, unique ids), free space, ``raycast`` at both fidelities
    (shapes, broadcasting, ``inf`` / ``-1`` together, hit ids are sites, the range limit),
    the working-range convention (an ideal endpoint lies in the raster cell of its hit site, so
    its obstacle distance is 0: what the fast uniqueness engine relies on), distances
    (non-negative, landmark distance >= obstacle distance, ``inf`` without landmarks) and the
    optional distance rasters.
    """
    import numpy as np

    from lmplace.types import FreeSpace, Sites

    b = tuple(float(v) for v in map.bounds)
    assert len(b) == 4 and all(np.isfinite(b)), f"bounds must be 4 finite numbers, got {b}"
    assert b[0] < b[2] and b[1] < b[3], f"bounds must be (xmin, ymin, xmax, ymax), got {b}"
    assert float(map.working_resolution_m) > 0, "working_resolution_m must be > 0"

    sites = map.candidates()
    assert isinstance(sites, Sites), "candidates() must return Sites"
    ids = np.asarray(sites.ids)
    pos = np.asarray(sites.positions, float)
    assert len(ids) >= 1, "a map needs at least one site"
    assert np.issubdtype(ids.dtype, np.integer), "site ids must be integers"
    assert len(np.unique(ids)) == len(ids), "site ids must be unique"
    assert pos.shape == (len(ids), 2) and np.isfinite(pos).all(), "site positions (N, 2)"
    again = map.candidates()
    assert np.array_equal(np.asarray(again.ids), ids), "site ids must be stable"

    free = map.free_space()
    assert isinstance(free, FreeSpace), "free_space() must return FreeSpace"
    fpos = np.asarray(free.positions, float)
    assert len(free) >= 1 and fpos.shape == (len(free), 2), "free space positions (M, 2)"
    assert len(np.unique(np.asarray(free.cell_ids))) == len(free), "free cell ids unique"
    inside = (fpos[:, 0] >= b[0]) & (fpos[:, 0] <= b[2]) & (fpos[:, 1] >= b[1]) & \
        (fpos[:, 1] <= b[3])
    assert inside.all(), "free space must lie inside the bounds"
    flags = np.asarray(map.is_free(fpos))
    assert flags.shape == (len(free),) and flags.dtype == bool, "is_free -> bool (P,)"
    far = np.array([[b[2] + 100.0, b[3] + 100.0]])
    assert not np.asarray(map.is_free(far))[0], "a point far outside the map is not free"

    origins, angles = _rays_from_free_space(map, n_rays, seed)
    site_set = set(ids.tolist())
    for working in (False, True):
        r, h = map.raycast(origins, angles, max_range_m, working=working)
        r, h = np.asarray(r, float), np.asarray(h)
        assert r.shape == (n_rays,) and h.shape == (n_rays,), "raycast -> (R,), (R,)"
        hit = h >= 0
        assert np.array_equal(hit, np.isfinite(r)), "a range is finite exactly when hit_id >= 0"
        assert hit.any(), "no ray from free space hit anything within max_range_m"
        assert set(h[hit].tolist()) <= site_set, "hit ids must be site ids"
        assert (r[hit] >= 0).all(), "ranges must be >= 0"
        slack = 0.75 * map.working_resolution_m if working else 1e-6
        assert (r[hit] <= max_range_m + slack).all(), "hits must lie within max_range_m"
        r2, h2 = map.raycast(origins[:1], angles[:1], max_range_m, working=working)
        assert np.array_equal(np.asarray(h2), h[:1]), "raycast must be deterministic"
        rb, hb = map.raycast(origins[0], angles[:5], max_range_m, working=working)
        assert np.asarray(rb).shape == (5,), "origins (2,) must broadcast against angles (R,)"
        ends = origins[hit] + r[hit, None] * np.stack([np.cos(angles[hit]),
                                                       np.sin(angles[hit])], -1)
        d_end = np.asarray(map.obstacle_distance(ends, working=working), float)
        assert d_end.shape == (int(hit.sum()),) and (d_end >= 0).all(), "distances >= 0"
        limit = 1e-9 if working else map.working_resolution_m
        assert np.mean(d_end <= limit) >= 0.99, (
            f"beam endpoints must lie on obstacles (working={working}): "
            f"{np.mean(d_end <= limit):.3f} do")
        if working:
            grid = map.distance_grid(working=True)
            if grid is not None:
                raster = grid.raster
                row, col, ok = raster.cell_of(ends)
                cells = np.asarray(map.site_cells(h[hit]))
                assert ok.all() and np.array_equal(row * raster.cols + col, cells), (
                    "working-range convention: an ideal endpoint must lie in its hit site's "
                    "raster cell")
    d_free = np.asarray(map.obstacle_distance(fpos, working=True), float)
    assert np.isfinite(d_free).all() and (d_free >= 0).all()
    none = np.asarray(map.landmark_distance(fpos[:5], np.zeros(0, np.int64)), float)
    assert np.isinf(none).all(), "landmark distance without landmarks must be inf"
    lm = ids[: min(3, len(ids))]
    for working in (False, True):
        d_o = np.asarray(map.obstacle_distance(fpos, working=working), float)
        d_l = np.asarray(map.landmark_distance(fpos, lm, working=working), float)
        assert (d_l >= d_o - 1e-6).all(), "landmarks are obstacles: D_lm >= D_obst"
        grid = map.distance_grid(working=working)
        if grid is not None:
            assert grid.obstacle_m.shape == grid.raster.shape and (grid.obstacle_m >= 0).all()
            lg = map.landmark_distance_grid(lm, working=working)
            assert lg is not None and lg.shape == grid.raster.shape
            assert (lg >= grid.obstacle_m - 1e-6).all(), "landmark raster >= obstacle raster"
            if working:
                cells = np.asarray(map.site_cells(ids))
                assert (grid.obstacle_m.ravel()[cells] == 0).all(), "0 on every site cell"
                assert (lg.ravel()[np.asarray(map.site_cells(lm))] == 0).all()


def check_sensor_model(sensor, map, *, n_states: int = 20, seed: int = 0) -> None:
    """Contract test of a :class:`~lmplace.interfaces.SensorModel` on ``map``.

    Ideal scans have the documented shapes; on the working representation the true pose scores
    at least as well as any other pose (the ideal scan is the most likely one there);
    ``simulate`` is reproducible for a seed.

    A sensor declaring ``observes = "landmarks"`` (detections of landmarks only, such as the
    reflector scanner) has no fixed number of entries per scan and no beams on plain walls, so
    two laser checks change (:func:`_check_landmark_sensor`): its simulated scan holds any
    number of detections (not ``len(bearings_rad)`` beams), and the true pose must score best
    on its ideal *detections* with landmarks installed (a landmark-free scan is empty and scores
    every pose alike). Its probe-beam ``ideal_scans`` (which sites are in sight) are checked
    like a laser's.
    """
    import numpy as np

    from lmplace.types import Scan, ScanBatch

    free = map.free_space()
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(free), size=min(n_states, len(free)), replace=False)
    poses = np.column_stack([np.asarray(free.positions)[pick],
                             rng.integers(0, 4, len(pick)) * (np.pi / 2)])
    k = len(sensor.bearings_rad)
    assert k >= 1 and float(sensor.max_range_m) > 0
    scans = sensor.ideal_scans(map, poses, np.zeros(0, np.int64))
    assert isinstance(scans, ScanBatch)
    assert scans.ranges.shape == scans.hit_ids.shape == scans.landmark.shape == (len(poses), k)
    assert not scans.landmark.any(), "no landmark beams without landmarks"
    lm = np.unique(scans.hit_ids[scans.hit_ids >= 0])[:2]
    with_lm = sensor.ideal_scans(map, poses, lm)
    assert np.array_equal(with_lm.landmark, np.isin(with_lm.hit_ids, lm) & (with_lm.hit_ids >= 0))
    if getattr(sensor, "observes", "beams") == "landmarks":
        _check_landmark_sensor(sensor, map, poses, lm, seed)
        return
    for i in range(min(5, len(poses))):
        scan = scans.scan(i)
        ll = np.asarray(sensor.log_likelihood(map, np.zeros(0, np.int64), scan, poses,
                                              working=True), float)
        assert ll.shape == (len(poses),) and np.isfinite(ll).all()
        assert ll[i] >= ll.max() - 1e-9, "the true pose must score best on its ideal scan"
    a = sensor.simulate(map, lm, poses[0], np.random.default_rng(seed))
    b2 = sensor.simulate(map, lm, poses[0], np.random.default_rng(seed))
    assert isinstance(a, Scan) and len(a) == k
    assert np.array_equal(a.ranges, b2.ranges) and np.array_equal(a.landmark, b2.landmark), \
        "simulate must be reproducible for a seed"
    assert ((a.ranges >= 0) | np.isinf(a.ranges)).all()


def _check_landmark_sensor(sensor, map, poses, lm, seed: int) -> None:
    """The parts of :func:`check_sensor_model` for ``observes = "landmarks"`` sensors."""
    import numpy as np

    from lmplace.types import Scan

    assert hasattr(sensor, "ideal_detections"), \
        "a landmark sensor needs ideal_detections(map, poses, landmark_ids)"
    sites = np.asarray(map.candidates().ids)
    lm = np.unique(np.concatenate([lm, sites[:: max(1, len(sites) // 12)]]))
    ideal = sensor.ideal_detections(map, poses, lm)
    assert len(ideal) == len(poses) and all(isinstance(s, Scan) for s in ideal)
    assert any(len(s) for s in ideal), "no pose detects any of the landmarks"
    ev = sensor.evaluator(map, lm, working=True)
    for i in range(min(5, len(poses))):
        scan = ideal[i]
        assert np.asarray(scan.landmark).all(), "landmark scans hold detections only"
        ll = np.asarray(ev.log_likelihood(scan, poses), float)
        assert ll.shape == (len(poses),) and np.isfinite(ll).all()
        assert ll[i] >= ll.max() - 1e-9, "the true pose must score best on its ideal detections"
    empty = np.asarray(sensor.log_likelihood(map, np.zeros(0, np.int64), ideal[0], poses,
                                             working=True), float)
    assert np.isfinite(empty).all() and np.ptp(empty) == 0, \
        "without landmarks every pose explains the detections alike (all clutter)"
    a = sensor.simulate(map, lm, poses[0], np.random.default_rng(seed))
    b2 = sensor.simulate(map, lm, poses[0], np.random.default_rng(seed))
    assert isinstance(a, Scan) and np.asarray(a.landmark).all()
    assert np.array_equal(a.ranges, b2.ranges) and np.array_equal(a.bearings_rad,
                                                                    b2.bearings_rad), \
        "simulate must be reproducible for a seed"
    assert (np.asarray(a.ranges) >= 0).all() and np.isfinite(a.ranges).all()


def check_objective(objective, *, seed: int = 0, problem=None) -> None:
    """Contract test of an :class:`~lmplace.interfaces.Objective`.

    Every objective: a name and a known reduction (``"mean"``, ``"min"`` or None). With a
    reduction: a finite float in [0, 1] for U_n in (0, 1], weights accepted, monotone in every
    U_n, and the declared reduction matching its value for unit weights (the fast engine
    updates it by that reduction). Without (None): called with an
    :class:`~lmplace.interfaces.ObjectiveContext` on a uniqueness problem (``problem``, default
    the tiny one), it gives a finite, reproducible float, and the fast and reference engines'
    greedy sessions score every candidate alike.
    """
    import numpy as np

    assert objective.name, "an objective needs a name"
    assert objective.reduction in ("mean", "min", None), "reduction must be 'mean', 'min' or None"
    if objective.reduction is None:
        _check_context_objective(objective, problem)
        return
    rng = np.random.default_rng(seed)
    u = rng.uniform(0.01, 1.0, 50)
    v = float(objective(u))
    assert isinstance(objective(u), float) and np.isfinite(v) and 0.0 <= v <= 1.0
    expected = float(np.mean(u) if objective.reduction == "mean" else np.min(u))
    # engines update the objective incrementally by its declared reduction, so it must match
    assert abs(v - expected) <= 1e-9 * max(1.0, abs(expected)), (
        f"{objective.reduction} reduction: expected {expected}, got {v}")
    w = rng.uniform(0.5, 2.0, 50)
    assert np.isfinite(float(objective(u, w)))
    assert abs(float(objective(u, np.ones(50))) - v) < 1e-12, "unit weights must not change it"
    up = u.copy()
    up[int(np.argmin(u))] = 1.0
    assert float(objective(up)) >= v - 1e-12, "raising a state's U_n must not lower the value"


def _check_context_objective(objective, problem) -> None:
    import numpy as np

    from lmplace.interfaces import objective_value
    from lmplace.uniqueness.fast import FastEngine
    from lmplace.uniqueness.reference import ReferenceEngine

    problem = problem or _coarse_problem()
    fast, ref = FastEngine(problem), ReferenceEngine(problem)
    ids = tuple(int(i) for i in problem.candidates.ids[:2])
    u = fast.evaluate(ids).u_n
    v = objective_value(objective, u, None, engine=fast, landmark_ids=ids)
    assert isinstance(v, float) and np.isfinite(v), f"expected a finite float, got {v!r}"
    assert objective_value(objective, u, None, engine=fast, landmark_ids=ids) == v, \
        "the same context must give the same value"
    fs, rs = fast.session(ids[:1]), ref.session(ids[:1])
    vf, vr = fs.candidate_values(objective), rs.candidate_values(objective)
    assert np.array_equal(np.isnan(vf), np.isnan(vr)), "placed candidates are NaN in both"
    ok = ~np.isnan(vr)
    assert ok.any(), "no candidate was scored"
    np.testing.assert_allclose(vf[ok], vr[ok], rtol=1e-6, atol=1e-9,
                               err_msg="fast and reference sessions disagree")


def _landmark_problem():
    """A uniqueness problem on :func:`make_tiny_grid` at 1 m with the reflector scanner
    (8 m range) and 2 headings: for engines of landmark-only sensors."""
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.sensing.reflector import ReflectorSensor
    from lmplace.uniqueness import build_problem

    return build_problem(OccupancyGridMap(make_tiny_grid(), 1.0),
                         ReflectorSensor(max_range_m=8.0, n_beams=36), n_theta=2)


def _coarse_problem():
    """A uniqueness problem on :func:`make_tiny_grid` at 1 m with a 9-beam sensor."""
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import build_problem

    return build_problem(OccupancyGridMap(make_tiny_grid(), 1.0),
                         LikelihoodFieldSensor(fov_deg=180.0, n_beams=9, max_range_m=4.0))


class LiteralLandmarkEngine:
    """Eq. 5 through a landmark-only sensor's public methods alone, pair by pair: the ground
    truth :func:`check_engine` holds a landmark engine to (``ideal_detections`` of each state,
    scored from every state by its ``evaluator``)."""

    name = "literal-landmark"

    def __init__(self, problem):
        self.problem = problem

    def evaluate(self, landmark_ids=()):
        import numpy as np
        from scipy.special import logsumexp

        from lmplace.uniqueness.result import UniquenessResult

        p = self.problem
        ids = p.check_landmarks(landmark_ids)
        poses = p.states.poses
        ev = p.sensor.evaluator(p.map, np.asarray(ids, dtype=np.int64), working=True)
        scans = p.sensor.ideal_detections(p.map, poses, np.asarray(ids, dtype=np.int64))
        log_u, log_un = np.empty(len(poses)), np.empty(len(poses))
        for x, scan in enumerate(scans):
            ll = np.array([ev.log_likelihood(scan, poses[y:y + 1])[0] for y in range(len(poses))])
            lse = float(logsumexp(ll))
            log_u[x], log_un[x] = -lse, ll[x] - lse
        return UniquenessResult(log_u, log_un, ids, self.name, 0.0, p.normalization, {})


def check_engine(factory, problem, *, atol_log: float = 1e-6, n_picks: int = 2,
                 seed: int = 0, reference=None, sessions: bool = True) -> None:
    """Contract test of a uniqueness engine factory ``(problem, **options) -> engine``.

    ``evaluate`` gives a :class:`~lmplace.uniqueness.result.UniquenessResult` of the right
    shapes whose ``log_u`` agrees with the reference engine (eq. 5 done literally) within
    ``atol_log``, with and without landmarks; a session that adds landmarks one at a time
    matches a fresh ``evaluate``; ``candidate_values`` (``avg``) is NaN for placed
    candidates and equals fresh evaluations for the others; ``best_candidate`` is their argmax.
    ``reference`` is the ground truth's factory (default the reference engine; for a
    landmark-only sensor's problem :class:`LiteralLandmarkEngine`). ``sessions=False`` (a
    factory declaring ``sessions = False``, e.g. the streaming engine): ``session()`` must
    refuse with one :class:`~lmplace.errors.InputError` line instead.
    """
    import numpy as np

    from lmplace.uniqueness.objectives import AverageUniqueness
    from lmplace.uniqueness.reference import ReferenceEngine
    from lmplace.uniqueness.result import UniquenessResult, argmax_lowest_id

    engine = factory(problem)
    if reference is None:
        landmark_only = getattr(problem.sensor, "observes", "beams") == "landmarks"
        reference = LiteralLandmarkEngine if landmark_only else ReferenceEngine
    reference = reference(problem)
    m = len(problem.states)
    rng = np.random.default_rng(seed)
    cand = np.asarray(problem.candidates.ids, dtype=np.int64)
    picks = [int(i) for i in rng.choice(cand, size=min(n_picks, len(cand)), replace=False)]
    for ids in ((), tuple(picks)):
        res = engine.evaluate(ids)
        assert isinstance(res, UniquenessResult), "evaluate() must return a UniquenessResult"
        assert res.log_u.shape == res.log_un.shape == (m,), "log_u, log_un: shape (M,)"
        assert np.isfinite(res.log_un).all(), "log_un must be finite"
        assert tuple(res.landmark_ids) == ids
        ref = reference.evaluate(ids)
        np.testing.assert_allclose(res.log_u, ref.log_u, rtol=0, atol=atol_log,
                                   err_msg="log U must agree with the reference engine")
    if not sessions:
        from lmplace.errors import InputError

        try:
            engine.session()
        except InputError as exc:
            assert "\n" not in str(exc), "the refusal of session() must be one line"
        else:
            raise AssertionError("an engine without sessions must refuse session() with an "
                                 "InputError")
        return
    session = engine.session()
    for k, s in enumerate(picks):
        session.add(s)
        fresh = reference.evaluate(picks[:k + 1])
        np.testing.assert_allclose(session.log_un, fresh.log_un, rtol=0, atol=atol_log,
                                   err_msg="a session must match a fresh evaluation")
    assert tuple(session.landmark_ids) == tuple(picks)
    avg = AverageUniqueness()
    values = np.asarray(session.candidate_values(avg), float)
    assert values.shape == (len(cand),)
    placed = np.isin(cand, picks)
    assert np.isnan(values[placed]).all() and np.isfinite(values[~placed]).all()
    for i in rng.choice(np.flatnonzero(~placed), size=min(3, int((~placed).sum())),
                        replace=False):
        expected = reference.evaluate([*picks, int(cand[i])]).average
        assert abs(values[i] - expected) <= 1e-6, "candidate value = fresh evaluation"
    site, value = session.best_candidate(avg)
    best_site, best_value = argmax_lowest_id(values, cand)
    assert site == best_site and abs(value - best_value) <= 1e-9, "best = argmax of values"


def check_placer(placer, problem, *, seed: int = 0) -> None:
    """Contract test of a :class:`~lmplace.interfaces.Placer` on a placement problem.

    The picks are distinct candidates, not installed ones; the trace has one value more than
    the picks (NaN allowed), ``gains`` is its difference, ``stop_count`` is within range, and the
    same seed gives the same picks.
    """
    import numpy as np

    from lmplace.types import Placement

    a = placer.place(problem, np.random.default_rng(seed))
    assert isinstance(a, Placement), "place() must return a Placement"
    picks = list(a.landmark_ids)
    assert len(set(picks)) == len(picks), "picks must be distinct"
    cand = set(np.asarray(problem.candidates.ids).tolist())
    assert set(picks) <= cand, "picks must be candidates"
    assert not set(picks) & set(problem.existing_ids), "installed landmarks are not picked"
    assert 0 <= a.stop_count <= len(picks)
    trace = np.asarray(a.objective_trace, float)
    assert trace.shape == (len(picks) + 1,), "objective_trace has len(picks) + 1 values"
    gains = np.asarray(a.gains, float)
    assert gains.shape == (len(picks),)
    np.testing.assert_allclose(gains, np.diff(trace), equal_nan=True)
    assert a.n_candidates == problem.n_candidates
    assert a.placer, "Placement.placer must name the placer"
    b = placer.place(problem, np.random.default_rng(seed))
    assert list(b.landmark_ids) == picks, "the same seed must give the same picks"


def check_localizer(localizer, map, sensor, *, n_particles: int = 200, seed: int = 0) -> None:
    """Contract test of a :class:`~lmplace.interfaces.Localizer` built on ``map`` and ``sensor``.

    Global initialization puts particles on free space with normalized weights; tracking
    initialization stays near the pose; a step with an odometry increment and a simulated scan
    keeps the weights normalized and the estimate a finite pose; the same seed reproduces it.
    """
    import numpy as np

    def run(rng_seed: int):
        rng = np.random.default_rng(rng_seed)
        localizer.init_global(n_particles, rng)
        p = np.asarray(localizer.particles, float)
        w = np.asarray(localizer.weights, float)
        assert p.shape == (n_particles, 3) and w.shape == (n_particles,)
        assert abs(w.sum() - 1.0) < 1e-9 and (w >= 0).all(), "weights must be normalized"
        assert np.asarray(map.is_free(p[:, :2])).mean() >= 0.99, "particles on free space"
        free = map.free_space()
        pose = np.array([*np.asarray(free.positions)[len(free) // 2], 0.0])
        localizer.init_tracking(pose, np.array([0.1, 0.1, 0.05]), n_particles, rng)
        p = np.asarray(localizer.particles, float)
        assert np.abs(p[:, :2] - pose[:2]).max() < 1.0, "tracking particles near the pose"
        scan = sensor.simulate(map, np.zeros(0, np.int64), pose, rng)
        localizer.step(np.array([0.0, 0.0, 0.0]), scan)
        w = np.asarray(localizer.weights, float)
        assert abs(w.sum() - 1.0) < 1e-9, "weights normalized after a step"
        est = np.asarray(localizer.estimate(), float)
        assert est.shape == (3,) and np.isfinite(est).all()
        localizer.step(None, None)
        return est

    assert np.array_equal(run(seed), run(seed)), "the same seed must give the same estimate"


# ---------------------------------------------------------------------------------------------
# Every registered plugin through the contract check of its kind
# ---------------------------------------------------------------------------------------------
#: Kinds with a contract check (commands have none: they are exercised by their own tests).
CHECKED_KINDS = ("map", "sensor", "engine", "objective", "placer", "localizer", "executor")

#: Small settings for the tiny fixtures, used for the options a plugin declares.
TINY_OPTIONS: dict[str, dict[str, Any]] = {
    "sensor": {"fov_deg": 180.0, "n_beams": 19, "max_range_m": 6.0},
    "placer": {"count": 3},
    "executor": {"workers": 2},
}


@dataclass(frozen=True)
class PluginCheck:
    """One contract check of one registered plugin: call it to run it."""

    kind: str
    name: str
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.kind}:{self.name}"

    def __call__(self) -> None:
        import tempfile
        from pathlib import Path

        registry = get_registry()
        entry = registry.get(self.kind, self.name)
        declared = entry.options
        opts = {k: v for k, v in TINY_OPTIONS.get(self.kind, {}).items() if k in declared}
        opts.update(self.options)
        missing = [o.name for o in declared if o.required and o.name not in opts]
        assert not missing, (f"{entry.label} needs options {missing} for its contract check: "
                             f"pass options={{'{self.id}': {{...}}}} to parametrize_with_checks")
        registry.check_options(self.kind, self.name, opts)
        if self.kind == "map":
            example = getattr(entry.factory, "example_file", None)
            if example is None:
                pytest.skip(f"{entry.label} has no example_file(folder) for its contract check")
            with tempfile.TemporaryDirectory() as folder:
                check_map_model(entry.factory(example(Path(folder)), **opts))
            return
        if self.kind == "executor":
            with entry.factory(**opts) as executor:
                check_executor(executor)
            return
        if self.kind == "objective":
            check_objective(entry.factory(**opts))
            return
        tiny = _tiny()
        if self.kind == "sensor":
            check_sensor_model(entry.factory(**opts), tiny.map)
        elif self.kind == "engine":
            landmark_only = getattr(entry.factory, "observes", "beams") == "landmarks"
            check_engine(lambda problem: entry.factory(problem, **opts),
                         _landmark_problem() if landmark_only else tiny.coarse,
                         sessions=getattr(entry.factory, "sessions", True))
        elif self.kind == "placer":
            check_placer(entry.factory(**opts), tiny.problem)
        elif self.kind == "localizer":
            import numpy as np

            localizer = entry.factory(tiny.map, tiny.sensor, np.zeros(0, np.int64), **opts)
            check_localizer(localizer, tiny.map, tiny.sensor)
        else:  # pragma: no cover - CHECKED_KINDS and this dispatch go together
            raise AssertionError(f"no contract check for kind {self.kind!r}")


@dataclass(frozen=True)
class _Tiny:
    map: Any
    sensor: Any
    problem: Any
    #: A coarser uniqueness problem (1 m cells, 9 beams) for engine checks against the
    #: reference engine, which scores every candidate by a full evaluation.
    coarse: Any


_TINY: list[_Tiny] = []


def _tiny() -> _Tiny:
    """The tiny map, sensor and placement problem, built once per process."""
    if not _TINY:
        from lmplace.maps.grid import OccupancyGridMap
        from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

        m = OccupancyGridMap(make_tiny_grid(), 0.5)
        sensor = LikelihoodFieldSensor(fov_deg=180.0, n_beams=19, max_range_m=6.0)
        _TINY.append(_Tiny(m, sensor, make_placement_problem(m, sensor), _coarse_problem()))
    return _TINY[0]


def plugin_checks(kinds: Iterable[str] = CHECKED_KINDS, *, names: Iterable[str] | None = None,
                  options: Mapping[str, Mapping[str, Any]] | None = None,
                  registry=None) -> list[PluginCheck]:
    """One :class:`PluginCheck` per registered plugin of ``kinds`` (optionally only ``names``);
    ``options`` maps ``"kind:name"`` to options for building that plugin."""
    registry = registry or get_registry()
    options = options or {}
    wanted = None if names is None else set(names)
    out = []
    for kind in kinds:
        if kind not in CHECKED_KINDS:
            raise ValueError(f"no contract check for kind {kind!r} (checked: "
                             f"{', '.join(CHECKED_KINDS)})")
        for name in registry.names(kind):
            if wanted is None or name in wanted:
                out.append(PluginCheck(kind, name, dict(options.get(f"{kind}:{name}", {}))))
    return out


def parametrize_with_checks(kinds: Iterable[str] = CHECKED_KINDS, *,
                            names: Iterable[str] | None = None,
                            options: Mapping[str, Mapping[str, Any]] | None = None,
                            argname: str = "plugin_check") -> Callable:
    """``pytest.mark.parametrize`` over :func:`plugin_checks`, ids ``"kind:name"``."""
    checks = plugin_checks(kinds, names=names, options=options)
    return pytest.mark.parametrize(argname, checks, ids=[c.id for c in checks])
