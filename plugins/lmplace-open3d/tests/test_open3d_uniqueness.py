"""Uniqueness and greedy placement on the cloud and mesh forms of the symmetric building agree
with the occupancy-grid version (fast engine, Algorithm 1)."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.placement.greedy import GreedyPlacer
from lmplace.placement.problem import build_placement_problem
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.uniqueness.objectives import AverageUniqueness

N_PICKS = 8


@pytest.fixture(scope="module")
def placements(symmetric_maps):
    sensor = LikelihoodFieldSensor()
    out = {}
    for name, m in symmetric_maps.items():
        problem = build_placement_problem(m, sensor, objective=AverageUniqueness())
        base = problem.engine.evaluate(())
        placement = GreedyPlacer(count=N_PICKS).place(problem, np.random.default_rng(0))
        out[name] = (problem, base, placement, problem.positions(placement.landmark_ids))
    return out


@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_average_uniqueness_agrees_with_the_grid(placements, kind):
    _, g_base, g_pl, _ = placements["grid"]
    problem, base, pl, _ = placements[kind]
    assert len(problem.uniqueness.states) == len(placements["grid"][0].uniqueness.states)
    assert abs(base.average - g_base.average) <= 0.05 * g_base.average
    # the whole greedy curve, not just the start
    np.testing.assert_allclose(pl.objective_trace, g_pl.objective_trace, rtol=0.05)


@pytest.mark.parametrize("kind", ["points", "mesh"])
def test_greedy_picks_the_same_places(placements, kind, record_property):
    """Pick k lands within one working cell (0.5 m, centre to surface centroid: <= 0.75 m)
    of the grid's pick k; the share is recorded (measured: 1.0 for both kinds)."""
    g_pos = placements["grid"][3]
    pos = placements[kind][3]
    share = float(np.mean(np.linalg.norm(pos - g_pos, axis=1) <= 0.75))
    record_property(f"same_place_share_{kind}", share)
    assert share >= 0.75
