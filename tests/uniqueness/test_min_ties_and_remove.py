"""The *min u* tie rule (fast == literal reference, and no run of lowest ids on the synthetic
buildings) and removing landmarks from incremental sessions."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, odd_room, room, symmetric_room

from lmplace.errors import InputError
from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.synthetic import make_environment
from lmplace.placement import MinUniquenessPlacer, build_placement_problem
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.uniqueness import FastEngine, ReferenceEngine, build_problem
from lmplace.uniqueness.fast import MERGE_LAYERS, pruning_bound
from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness
from lmplace.uniqueness.result import argmax_min_ties, min_tie_keys


def test_min_tie_keys_and_rule():
    u = np.array([0.2, 0.1, 0.1 * (1 + 1e-9), 0.5])
    assert min_tie_keys(u) == (0.1, 2, pytest.approx(0.225))
    w = np.array([1.0, 0.0, 1.0, 1.0])
    low, count, mean = min_tie_keys(u, w)
    assert (low, count) == (0.1 * (1 + 1e-9), 1) and mean == pytest.approx(0.8 / 3 + 1e-10 / 3)
    keys = np.array([[0.1, 2, 0.3], [0.1, 1, 0.2], [0.1 - 1e-15, 1, 0.25], [0.05, 1, 0.9],
                     [np.nan] * 3])
    assert argmax_min_ties(keys, [7, 8, 9, 3, 1]) == (9, pytest.approx(0.1))  # fewest, mean
    assert argmax_min_ties(keys[[0, 1]], [5, 4])[0] == 4
    keys[2, 2] = 0.2
    assert argmax_min_ties(keys, [7, 8, 9, 3, 1])[0] == 8  # full tie: lowest id
    assert argmax_min_ties(np.full((2, 3), np.nan), [1, 2]) == (None, pytest.approx(np.nan,
                                                                                   nan_ok=True))


@pytest.mark.parametrize("normalization", ["self", "bound"])
@pytest.mark.parametrize("cells", [symmetric_room, odd_room], ids=["symmetric", "odd"])
def test_min_keys_fast_equal_reference(small_sensor, cells, normalization):
    p = build_problem(grid_map(cells()), small_sensor, normalization=normalization)
    fast = FastEngine(p).session()
    ref = ReferenceEngine(p).session()
    weights = np.random.default_rng(1).random(len(p.states))
    weights[::5] = 0.0
    for _ in range(3):
        for w in (None, weights):
            kf, kr = fast.candidate_min_keys(w), ref.candidate_min_keys(w)
            np.testing.assert_allclose(kf[:, 0], kr[:, 0], rtol=1e-8)
            np.testing.assert_array_equal(kf[:, 1], kr[:, 1])
            np.testing.assert_allclose(kf[:, 2], kr[:, 2], rtol=1e-8)
            assert fast.best_candidate(MinimumUniqueness(), w) == pytest.approx(
                ref.best_candidate(MinimumUniqueness(), w), rel=1e-8)
        site = fast.best_candidate(MinimumUniqueness())[0]
        fast.add(site)
        ref.add(site)


@pytest.mark.parametrize("kind", ["symmetric", "office", "irregular"])
def test_min_u_picks_are_not_a_run_of_lowest_ids(kind):
    # Before the tie rule every candidate tied on the mirror-pair minimum and the picks were
    # sites 0, 1, 2, ... along the bottom wall.
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=31, max_range_m=8.0)
    problem = build_placement_problem(OccupancyGridMap(make_environment(kind), 0.5), sensor,
                                      objective=MinimumUniqueness())
    picks = MinUniquenessPlacer(count=3).place(problem, None).landmark_ids
    ids = sorted(int(i) for i in problem.candidates.ids)
    assert list(picks) != ids[:3]
    assert not np.all(np.diff(sorted(picks)) == 1)


def hall() -> np.ndarray:
    c = room(12, 16)
    c[4:6, 5] = 1
    c[7, 9:12] = 1
    return c


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_fast_remove_equals_fresh_session(small_sensor, normalization):
    p = build_problem(grid_map(hall()), small_sensor, normalization=normalization)
    engine = FastEngine(p)
    rng = np.random.default_rng(4)
    picks = [int(i) for i in rng.choice(p.candidates.ids, size=MERGE_LAYERS + 4, replace=False)]
    session = engine.session(picks[:2])
    for s in picks[2:]:
        session.add(s)
    tol = pruning_bound(len(p.states), engine.tau) + 1e-10
    current = list(picks)
    for gone in (picks[3], picks[0], picks[-1]):
        session.remove(gone)
        current.remove(gone)
        assert session.landmark_ids == tuple(current)
        fresh = engine.session(current)
        np.testing.assert_allclose(session.log_un, fresh.log_un, rtol=0, atol=1e-10)
        np.testing.assert_allclose(session.log_un, engine.evaluate(current).log_un, rtol=0,
                                   atol=1e-10)
        for objective in (AverageUniqueness(), MinimumUniqueness()):
            np.testing.assert_allclose(session.candidate_values(objective),
                                       fresh.candidate_values(objective), rtol=1e-10)
            assert session.best_candidate(objective) == pytest.approx(
                fresh.best_candidate(objective), rel=1e-10)
        ref = ReferenceEngine(p).evaluate(current)
        assert np.max(np.abs(session.log_un - ref.log_un)) <= tol
    # the session goes on after removals: add (also a removed site again) and compare
    for s in (picks[3], session.best_candidate(AverageUniqueness())[0]):
        session.add(s)
        current.append(s)
        np.testing.assert_allclose(session.log_un, engine.evaluate(current).log_un, rtol=0,
                                   atol=1e-10)
    session.remove(current[0])
    np.testing.assert_allclose(session.log_un, engine.evaluate(current[1:]).log_un, rtol=0,
                               atol=1e-10)


def test_reference_remove_and_bad_removals(small_sensor):
    p = build_problem(grid_map(odd_room()), small_sensor)
    ids = [int(i) for i in p.candidates.ids[[0, 3, 5]]]
    engine = ReferenceEngine(p)
    session = engine.session(ids)
    session.remove(ids[1])
    assert session.landmark_ids == (ids[0], ids[2])
    np.testing.assert_array_equal(session.log_un, engine.evaluate([ids[0], ids[2]]).log_un)
    fast = FastEngine(p).session(ids)
    for s in (session, fast):
        with pytest.raises(InputError, match="holds no landmark"):
            s.remove(ids[1] if s is session else int(p.candidates.ids[1]))
        with pytest.raises(InputError, match="integer"):
            s.remove(1.5)
