"""Objectives without an incremental reduction get a context (docs/design.md, section 5): here
the robust objective "expected average U_n when each landmark is missing with probability p"."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lmplace.interfaces import Objective, ObjectiveContext
from lmplace.maps.grid import OccupancyGridMap
from lmplace.placement.greedy import GreedyPlacer
from lmplace.placement.problem import build_placement_problem
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.testing import check_objective, make_tiny_grid


class RobustAverage(Objective):
    """Expected weighted mean U_n when each landmark fails independently with probability p
    (exact: every subset of the landmarks, weighted by its probability)."""

    name = "robust-avg"
    reduction = None

    def __init__(self, p_missing: float = 0.2):
        self.p = float(p_missing)

    def __call__(self, u_n, weights=None, *, context: ObjectiveContext | None = None) -> float:
        assert context is not None, "an objective without reduction is called with a context"
        w = np.ones(len(u_n)) if weights is None else np.asarray(weights, float)
        ids = context.landmark_ids
        total = 0.0
        for keep in itertools.product((True, False), repeat=len(ids)):
            subset = [i for i, k in zip(ids, keep, strict=True) if k]
            prob = np.prod([1 - self.p if k else self.p for k in keep])
            u = u_n if len(subset) == len(ids) else context.u_n(subset)
            total += prob * float(np.dot(w, u) / w.sum())
        return total


@pytest.fixture(scope="module")
def coarse():
    m = OccupancyGridMap(make_tiny_grid(), 1.0)
    return m, LikelihoodFieldSensor(fov_deg=180.0, n_beams=9, max_range_m=4.0)


def test_the_robust_objective_meets_the_contract():
    check_objective(RobustAverage(0.3))


def test_context_carries_states_weights_landmarks_and_engine(coarse):
    seen = []

    class Probe(Objective):
        name = "probe"
        reduction = None

        def __call__(self, u_n, weights=None, *, context=None):
            seen.append(context)
            return float(np.mean(u_n))

    problem = build_placement_problem(*coarse, objective=Probe(), engine="fast")
    weights = np.linspace(1.0, 2.0, len(problem.uniqueness.states))
    session = problem.engine.session()
    first = int(problem.candidates.ids[0])
    session.add(first)
    session.candidate_values(Probe(), weights)
    ctx = seen[-1]
    assert ctx.problem is problem.uniqueness and ctx.states.poses.shape == (len(weights), 3)
    assert np.array_equal(ctx.weights, weights)
    assert ctx.landmark_ids[0] == first and len(ctx.landmark_ids) == 2
    np.testing.assert_allclose(ctx.u_n([first]), session.u_n, rtol=0, atol=1e-10)


@pytest.mark.parametrize("p", [0.0, 0.3])
def test_greedy_with_the_robust_objective_matches_brute_force(coarse, p):
    objective = RobustAverage(p)
    picks = {}
    for engine in ("fast", "reference"):
        problem = build_placement_problem(*coarse, objective=objective, engine=engine)
        placement = GreedyPlacer(count=2).place(problem)
        picks[engine] = placement.landmark_ids
        # brute force: the first pick maximizes the objective over every single candidate
        ref = problem.engine
        values = {}
        for c in problem.candidates.ids:
            ctx = ObjectiveContext(ref, (int(c),))
            values[int(c)] = objective(ref.evaluate([int(c)]).u_n, context=ctx)
        best = max(values.values())
        assert values[placement.landmark_ids[0]] == pytest.approx(best, abs=1e-9)
        assert placement.objective_trace[1] == pytest.approx(best, abs=1e-9)
    assert picks["fast"] == picks["reference"]
    if p == 0.0:  # no failures: the plain average
        from lmplace.uniqueness.objectives import AverageUniqueness

        problem = build_placement_problem(*coarse, objective=AverageUniqueness(), engine="fast")
        assert GreedyPlacer(count=2).place(problem).landmark_ids == picks["fast"]
