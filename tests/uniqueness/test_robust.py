"""Robust objectives (lmplace.uniqueness.robust) against brute force on a tiny map."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.interfaces import ObjectiveContext
from lmplace.maps.grid import OccupancyGridMap
from lmplace.placement.greedy import GreedyPlacer
from lmplace.placement.problem import build_placement_problem
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.testing import check_objective, make_tiny_grid
from lmplace.uniqueness.objectives import AverageUniqueness
from lmplace.uniqueness.robust import (
    RobustAverage,
    WorstOneUniqueness,
    expected_average_bruteforce,
    worst_one_bruteforce,
)


@pytest.fixture(scope="module")
def problems():
    m = OccupancyGridMap(make_tiny_grid(), 1.0)
    sensor = LikelihoodFieldSensor(fov_deg=180.0, n_beams=9, max_range_m=4.0)
    return {engine: build_placement_problem(m, sensor, objective=AverageUniqueness(),
                                            engine=engine)
            for engine in ("fast", "reference")}


def _layouts(problem, n=3, k=6):
    rng = np.random.default_rng(3)
    ids = problem.candidates.ids
    return [tuple(int(i) for i in rng.choice(ids, size=min(k, len(ids)), replace=False))
            for _ in range(n)]


def test_contracts():
    check_objective(RobustAverage(0.2))
    check_objective(WorstOneUniqueness())


@pytest.mark.parametrize("engine", ["fast", "reference"])
@pytest.mark.parametrize("p", [0.1, 0.5])
def test_robust_average_equals_brute_force(problems, engine, p):
    problem = problems[engine]
    e = problem.engine
    weights = np.linspace(0.5, 2.0, problem.uniqueness.n_states)
    for ids in [*_layouts(problem), (int(problem.candidates.ids[0]),), ()]:
        ctx = ObjectiveContext(e, ids, weights)
        expected = expected_average_bruteforce(e, ids, p, weights)  # 2^|ids| evaluations
        for delta in (0.0, 1e-12):
            objective = RobustAverage(p, negligible_pair=delta)
            value = objective(e.evaluate(ids).u_n, weights, context=ctx)
            assert value == pytest.approx(expected, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_worst_one_equals_brute_force(problems, engine):
    problem = problems[engine]
    e = problem.engine
    for ids in [*_layouts(problem), (int(problem.candidates.ids[2]),), ()]:
        value = WorstOneUniqueness()(e.evaluate(ids).u_n, context=ObjectiveContext(e, ids))
        assert value == pytest.approx(worst_one_bruteforce(e, ids), rel=1e-9, abs=1e-12)


def test_rows_without_landmark_beams_do_not_depend_on_landmarks(problems):
    e = problems["fast"].engine
    ids = _layouts(problems["fast"])[0]
    objective = RobustAverage(0.3)
    deps = objective._cache.get(e).dependencies(ids)
    free = np.setdiff1d(np.arange(e.problem.n_states), list(deps))
    np.testing.assert_allclose(e.evaluate(ids).u_n[free], e.evaluate(()).u_n[free],
                               rtol=1e-12)


def test_miss_rate_zero_is_the_average(problems):
    problem = problems["fast"]
    u = problem.engine.evaluate((1, 3)).u_n
    assert RobustAverage(0.0)(u) == pytest.approx(AverageUniqueness()(u))


@pytest.mark.parametrize("bad", [1.0, -0.1, "x"])
def test_bad_miss_rate(bad):
    from lmplace.errors import InputError

    with pytest.raises(InputError, match="miss_rate"):
        RobustAverage(bad)


def _greedy(problem, objective, count):
    return GreedyPlacer(count=count).place(problem)


def _problem(problems, engine, objective):
    base = problems[engine]
    return build_placement_problem(base.uniqueness.map, base.uniqueness.sensor,
                                   objective=objective, engine=engine)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_greedy_robust_average_is_brute_force_greedy(problems, engine):
    p = 0.3
    problem = _problem(problems, engine, RobustAverage(p))
    first = GreedyPlacer(count=2).place(problem)
    again = GreedyPlacer(count=2).place(_problem(problems, engine, RobustAverage(p)))
    assert first.landmark_ids == again.landmark_ids  # deterministic
    e = problem.engine
    chosen: list[int] = []
    for _ in range(2):  # literal greedy on the brute-force objective, ties to the lowest id
        best, best_id = -np.inf, None
        for c in problem.candidates.ids:
            if int(c) in chosen:
                continue
            v = expected_average_bruteforce(e, (*chosen, int(c)), p)
            if v > best + 1e-12:
                best, best_id = v, int(c)
        chosen.append(best_id)
    assert list(first.landmark_ids) == chosen


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_greedy_worst_one_is_brute_force_greedy(problems, engine):
    problem = _problem(problems, engine, WorstOneUniqueness())
    placement = GreedyPlacer(count=3).place(problem)
    again = GreedyPlacer(count=3).place(_problem(problems, engine, WorstOneUniqueness()))
    assert placement.landmark_ids == again.landmark_ids
    e = problem.engine
    chosen: list[int] = []
    for step in range(3):
        keys = []
        for c in problem.candidates.ids:
            if int(c) in chosen:
                continue
            ids = (*chosen, int(c))
            keys.append((round(worst_one_bruteforce(e, ids), 10),
                         round(float(np.mean(e.evaluate(ids).u_n)), 10), -int(c)))
        best = max(keys)
        chosen.append(-best[2])
        assert placement.objective_trace[step + 1] == pytest.approx(best[0], abs=1e-9)
    assert list(placement.landmark_ids) == chosen


def test_sampled_robust_average_greedy_matches_its_estimate(problems):
    objective = RobustAverage(0.3, samples=8, seed=5)
    problem = _problem(problems, "fast", objective)
    placement = GreedyPlacer(count=3).place(problem)
    e = problem.engine
    chosen: list[int] = []
    for step in range(3):
        values = {int(c): objective(e.evaluate((*chosen, int(c))).u_n, context=ObjectiveContext(
            e, (*chosen, int(c)))) for c in problem.candidates.ids if int(c) not in chosen}
        best = max(values.values())
        pick = min(c for c, v in values.items() if v >= best - 1e-12)
        chosen.append(pick)
        assert placement.objective_trace[step + 1] == pytest.approx(best, abs=1e-9)
    assert list(placement.landmark_ids) == chosen
    assert objective.standard_error(e, chosen) >= 0.0
