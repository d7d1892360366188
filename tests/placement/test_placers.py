"""Baseline placers on placement problems: exact counts, seeds, registry names."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.placement import build_placement_problem
from lmplace.registry import get_registry
from lmplace.uniqueness.objectives import AverageUniqueness


@pytest.fixture
def problem(twin_map, small_sensor):
    return build_placement_problem(twin_map, small_sensor, objective=AverageUniqueness())


@pytest.mark.parametrize("name", ["contour", "space", "random"])
def test_baseline_hits_requested_count(problem, name):
    for count in (1, 3, 6):
        placement = get_registry().create("placer", name, count=count).place(
            problem, np.random.default_rng(3))
        assert len(placement.landmark_ids) == placement.stop_count == count
        assert len(set(placement.landmark_ids)) == count
        assert set(placement.landmark_ids) <= set(problem.candidates.ids.tolist())
        assert len(placement.objective_trace) == count + 1
        assert placement.info["count"] == count


@pytest.mark.parametrize("name", ["contour", "random", "greedy", "min-u", "space"])
def test_same_seed_same_result(problem, name):
    make = get_registry().create
    a = make("placer", name, count=4).place(problem, np.random.default_rng(11))
    b = make("placer", name, count=4).place(problem, np.random.default_rng(11))
    assert a.landmark_ids == b.landmark_ids
    np.testing.assert_array_equal(a.objective_trace, b.objective_trace)


def test_random_depends_on_seed(problem):
    make = get_registry().create
    layouts = {make("placer", "random", count=3).place(problem, np.random.default_rng(s))
               .landmark_ids for s in range(6)}
    assert len(layouts) > 1


def test_baseline_count_above_candidates_is_an_error(problem):
    placer = get_registry().create("placer", "contour", count=problem.n_candidates + 1)
    with pytest.raises(InputError, match="larger than the number of candidates"):
        placer.place(problem, np.random.default_rng(0))


def test_baseline_needs_count_or_parameter():
    with pytest.raises(InputError, match="count"):
        get_registry().create("placer", "random")
    with pytest.raises(InputError, match="radius_m"):
        get_registry().create("placer", "random", radius_m=-1.0)


def test_baseline_with_explicit_radius(problem):
    placement = get_registry().create("placer", "random", radius_m=1.0).place(
        problem, np.random.default_rng(0))
    xy = problem.positions(placement.landmark_ids)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    assert np.all(d[~np.eye(len(xy), dtype=bool)] > 1.0)
