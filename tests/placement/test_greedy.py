"""Greedy placement: the fast incremental greedy equals literal Algorithm 1 on the reference
engine; stopping rules; masks, existing landmarks and seeds are honoured."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.placement import GreedyPlacer, MinUniquenessPlacer, build_placement_problem
from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness
from lmplace.uniqueness.result import argmax_lowest_id, argmax_min_ties, min_tie_keys

#: ``u_n`` of the reference engine per (map, landmark ids in pick order): the ``avg`` and ``min``
#: cases of a map evaluate the same sets in their first round (every candidate) and in later
#: rounds while their picks agree, so each set is evaluated once (the same values: the
#: reference engine is deterministic).
_REFERENCE_U_N: dict[tuple[str, tuple[int, ...]], np.ndarray] = {}


def literal_algorithm_1(problem, objective, epsilon, limit, cache_key=None):
    """Algorithm 1 written out: evaluate every remaining candidate with the reference engine
    (remembered per ``cache_key`` and landmark set when ``cache_key`` names the map)."""
    engine = problem.engine

    def u_n_of(ids):
        if cache_key is None:
            return engine.evaluate(np.array(ids, dtype=np.int64)).u_n
        key = (cache_key, tuple(ids))
        if key not in _REFERENCE_U_N:
            _REFERENCE_U_N[key] = engine.evaluate(np.array(ids, dtype=np.int64)).u_n
        return _REFERENCE_U_N[key]

    chosen = list(problem.existing_ids)
    trace = [objective(u_n_of(chosen))]
    remaining = sorted(int(c) for c in problem.candidates.ids)
    stop = None
    picks = []
    n = len(remaining)
    while remaining and len(picks) < limit:
        u_ns = [u_n_of(chosen + [c]) for c in remaining]
        values = [objective(u) for u in u_ns]
        # Ties (within the engines' tie tolerance) go to the lowest id; remaining is sorted.
        # min u: ties of the minimum by fewest states at it, then the mean (docs/placement.md)
        if objective.reduction == "min":
            site, _ = argmax_min_ties(np.array([min_tie_keys(u) for u in u_ns]),
                                      np.array(remaining))
        else:
            site, _ = argmax_lowest_id(np.array(values), np.array(remaining))
        best = remaining.index(site)
        if stop is None and (values[best] - trace[-1]) * n < epsilon:
            stop = len(picks)
        chosen.append(remaining.pop(best))
        picks.append(chosen[-1])
        trace.append(values[best])
    return picks, np.array(trace), len(picks) if stop is None else stop


# one xdist worker runs every case, so a map's avg and min cases share their reference sets
@pytest.mark.xdist_group("literal-algorithm-1")
@pytest.mark.parametrize("objective", [AverageUniqueness(), MinimumUniqueness()],
                         ids=["avg", "min"])
def test_fast_greedy_equals_literal_algorithm_1(small_map, small_sensor, objective, request):
    fast = build_placement_problem(small_map, small_sensor, objective=objective, engine="fast")
    ref = build_placement_problem(small_map, small_sensor, objective=objective,
                                  engine="reference")
    assert list(fast.candidates.ids) == list(ref.candidates.ids)
    limit = min(5, fast.n_candidates)
    placement = GreedyPlacer(epsilon=1.0, extend_to=limit).place(fast, None)
    picks, trace, stop = literal_algorithm_1(ref, objective, 1.0, limit,
                                             cache_key=request.node.callspec.params["small_map"])
    assert list(placement.landmark_ids) == picks
    np.testing.assert_allclose(placement.objective_trace, trace, rtol=1e-6, atol=1e-9)
    assert placement.stop_count == stop


def test_stop_rule_count_and_max_count(twin_map, small_sensor):
    problem = build_placement_problem(twin_map, small_sensor, objective=AverageUniqueness())
    auto = GreedyPlacer(epsilon=1.0).place(problem, None)
    assert 1 <= auto.stop_count == len(auto.landmark_ids) < problem.n_candidates
    # The rule: every kept pick has gain * N >= epsilon.
    assert np.all(auto.gains * problem.n_candidates >= 1.0)
    extended = GreedyPlacer(epsilon=1.0, extend_to=auto.stop_count + 3).place(problem, None)
    assert extended.stop_count == auto.stop_count
    assert extended.landmark_ids[: auto.stop_count] == auto.landmark_ids
    assert len(extended.landmark_ids) == auto.stop_count + 3
    budget = GreedyPlacer(count=3).place(problem, None)
    assert len(budget.landmark_ids) == budget.stop_count == 3
    capped = GreedyPlacer(epsilon=0.0, max_count=2).place(problem, None)
    assert len(capped.landmark_ids) == capped.stop_count == 2
    assert capped.landmark_ids == budget.landmark_ids[:2]


def test_one_landmark_breaks_the_symmetry_of_twin_rooms(twin_map, small_sensor):
    problem = build_placement_problem(twin_map, small_sensor, objective=AverageUniqueness())
    placement = GreedyPlacer(count=1).place(problem, None)
    assert placement.objective_trace[1] > placement.objective_trace[0] + 0.05


def test_min_u_uses_the_minimum(twin_map, small_sensor):
    problem = build_placement_problem(twin_map, small_sensor, objective=AverageUniqueness())
    placement = MinUniquenessPlacer(count=2).place(problem, None)
    assert placement.info["objective"] == "min"
    minimum = MinimumUniqueness()
    session = problem.engine.session(())
    values = session.candidate_values(minimum)
    assert placement.objective_trace[1] == pytest.approx(np.nanmax(values))


def test_existing_landmarks_are_kept_and_not_picked(twin_map, small_sensor):
    m = twin_map
    base = build_placement_problem(m, small_sensor, objective=AverageUniqueness())
    first = GreedyPlacer(count=1).place(base, None).landmark_ids[0]
    problem = build_placement_problem(m, small_sensor, objective=AverageUniqueness(),
                                      existing_ids=[first])
    assert first not in set(problem.candidates.ids.tolist())
    placement = GreedyPlacer(count=2).place(problem, None)
    assert placement.existing_ids == (first,)
    assert first not in placement.landmark_ids
    assert placement.selected_ids[0] == first
    with_existing = problem.engine.evaluate(np.array([first])).average
    assert placement.objective_trace[0] == pytest.approx(with_existing)


def test_allowed_sites_restrict_candidates(twin_map, small_sensor):
    m = twin_map
    full = build_placement_problem(m, small_sensor, objective=AverageUniqueness())
    allowed = full.candidates.ids[::3]
    problem = build_placement_problem(m, small_sensor, objective=AverageUniqueness(),
                                      allowed_site_ids=allowed)
    assert set(problem.candidates.ids.tolist()) == set(allowed.tolist())
    placement = GreedyPlacer(count=3).place(problem, None)
    assert set(placement.landmark_ids) <= set(allowed.tolist())


def test_bad_parameters(twin_map, small_sensor):
    with pytest.raises(InputError, match="epsilon"):
        GreedyPlacer(epsilon=-1)
    with pytest.raises(InputError, match="count"):
        GreedyPlacer(count=-2)
    problem = build_placement_problem(twin_map, small_sensor, objective=AverageUniqueness())
    with pytest.raises(InputError, match="larger than the number of candidates"):
        GreedyPlacer(count=problem.n_candidates + 1).place(problem, None)
