"""The :class:`lmplace.interfaces.Engine` base: ``evaluate`` and ``evaluate_rows`` default to
each other, so an engine writes one of them (the reference and landmark engines write rows)."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, odd_room

from lmplace.interfaces import Engine
from lmplace.uniqueness import FastEngine, ReferenceEngine, build_problem
from lmplace.uniqueness.reference import ReferenceSession


@pytest.fixture
def problem(small_sensor):
    return build_problem(grid_map(odd_room()), small_sensor)


class RowsOnly(Engine):
    """Rows from the reference engine; ``evaluate`` from the base."""

    name = "rows-only"

    def __init__(self, problem):
        self.problem = problem
        self._reference = ReferenceEngine(problem)

    def evaluate_rows(self, landmark_ids, rows):
        return self._reference.evaluate_rows(landmark_ids, rows)

    @property
    def bound_constant(self):
        return self._reference.bound_constant

    def session(self, landmark_ids=()):
        return ReferenceSession(self, landmark_ids)


class Neither(Engine):
    name = "neither"

    def __init__(self, problem):
        self.problem = problem

    bound_constant = 0.0

    def session(self, landmark_ids=()):
        raise AssertionError("not called")


def test_evaluate_from_rows_is_the_reference_engines(problem):
    ids = [int(problem.candidates.ids[0]), int(problem.candidates.ids[-1])]
    ours, ref = RowsOnly(problem).evaluate(ids), ReferenceEngine(problem).evaluate(ids)
    np.testing.assert_array_equal(ours.log_u, ref.log_u)
    np.testing.assert_array_equal(ours.log_un, ref.log_un)
    assert ours.landmark_ids == ref.landmark_ids == tuple(ids)
    assert ours.engine == "rows-only"
    assert ours.info == {"pairs": len(problem.states) ** 2}


def test_rows_from_evaluate_are_its_rows(problem):
    """The fast engine writes ``evaluate`` only; its rows come from the base."""
    engine = FastEngine(problem)
    ids = [int(problem.candidates.ids[1])]
    rows = [3, 0, len(problem.states) - 1]
    log_u, log_un = engine.evaluate_rows(ids, rows)
    whole = engine.evaluate(ids)
    np.testing.assert_array_equal(log_u, whole.log_u[rows])
    np.testing.assert_array_equal(log_un, whole.log_un[rows])


def test_an_engine_with_neither_says_so(problem):
    engine = Neither(problem)
    with pytest.raises(NotImplementedError, match="neither evaluate nor evaluate_rows"):
        engine.evaluate(())
    with pytest.raises(NotImplementedError, match="neither evaluate nor evaluate_rows"):
        engine.evaluate_rows((), [0])
