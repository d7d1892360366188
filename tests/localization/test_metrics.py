"""Localization metrics."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.localization.metrics import (
    convergence_step,
    fraction_within,
    pose_error,
    position_errors,
    rmse,
)


def test_fraction_within():
    p = np.array([[0, 0, 0], [1.0, 0, 0], [1.6, 0, 0], [0, -1.5, 0]], dtype=float)
    assert fraction_within(p, np.zeros(3)) == 0.75  # radius 1.5 inclusive
    assert fraction_within(p, np.zeros(3), 1.0) == 0.5
    assert fraction_within(p, np.zeros(3), weights=np.array([1, 1, 6, 0.0])) == 0.25


def test_pose_error_wraps_heading():
    pos, head = pose_error(np.array([3.0, 4.0, np.pi - 0.1]), np.array([0.0, 0.0, -np.pi + 0.1]))
    assert pos == pytest.approx(5.0) and head == pytest.approx(0.2)
    np.testing.assert_allclose(position_errors(np.array([[3.0, 4.0]]), np.zeros((1, 2))), [5.0])
    assert rmse(np.array([3.0, 4.0])) == pytest.approx(np.sqrt(12.5))


@pytest.mark.parametrize("values, expect", [
    ([5.0, 3.0, 0.5, 0.2, 0.1], 3),
    ([0.1, 0.2], 1),
    ([0.1, 2.0, 0.3], 3),
    ([0.1, 0.2, 2.0], None),
    ([], None),
])
def test_convergence_step_below(values, expect):
    assert convergence_step(np.array(values), 1.0) == expect


def test_convergence_step_above():
    assert convergence_step(np.array([0.0, 0.6, 0.4, 0.7, 0.9]), 0.5, above=True) == 4
