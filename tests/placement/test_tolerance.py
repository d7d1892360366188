"""Per-landmark tolerance along the wall (lmplace.placement.tolerance)."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.maps.grid import OccupancyGridMap
from lmplace.placement.landmarks import layout_records
from lmplace.placement.mounts import mount_points
from lmplace.placement.problem import build_placement_problem
from lmplace.placement.tolerance import landmark_tolerances, wall_tangent, with_tolerances
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.testing import make_tiny_grid
from lmplace.uniqueness.objectives import AverageUniqueness


@pytest.fixture(scope="module")
def problem():
    m = OccupancyGridMap(make_tiny_grid(), 0.5)
    sensor = LikelihoodFieldSensor(fov_deg=180.0, n_beams=9, max_range_m=4.0)
    return build_placement_problem(m, sensor, objective=AverageUniqueness(), engine="fast")


def _records(problem, ids):
    ids = list(ids)
    return layout_records(ids, problem.positions(ids),
                          mounts=mount_points(problem.uniqueness, ids, strict=False))


def _walk(problem, records, i, sign, drop):
    """The tolerance by hand: evaluate each neighbour's layout from scratch."""
    e, cands = problem.engine, problem.uniqueness.candidates
    pos = {tuple(np.round(p, 6)): int(s) for s, p in zip(cands.ids, cands.positions,
                                                          strict=True)}
    ids = [r.id for r in records]
    base = float(np.mean(e.evaluate(ids).u_n))
    step = problem.uniqueness.map.working_resolution_m
    t = np.array(wall_tangent(records[i]))
    far = 0.0
    for k in range(1, 100):
        xy = np.array([records[i].x, records[i].y]) + sign * k * step * t
        site = pos.get(tuple(np.round(xy, 6)))
        if site is None or site in ids:
            return far
        moved = [site if j == i else x for j, x in enumerate(ids)]
        if float(np.mean(e.evaluate(moved).u_n)) < base * (1 - drop):
            return far
        far = k * step
    return far


@pytest.mark.parametrize("drop", [0.01, 0.05, 1.0])
def test_tolerance_equals_a_walk_evaluated_from_scratch(problem, drop):
    ids = [int(problem.candidates.ids[3]), int(problem.candidates.ids[-4])]
    records = _records(problem, ids)
    tol = landmark_tolerances(problem, records, drop=drop)
    for i, r in enumerate(records):
        assert tol[r.id] == (_walk(problem, records, i, -1, drop),
                             _walk(problem, records, i, 1, drop))
    if drop == 1.0:  # no drop is too large: the walk ends at the wall's end
        assert max(max(t) for t in tol.values()) > 0


def test_hand_checked_wall_end(problem):
    """A landmark on the bottom wall (normal +y, tangent -x... facing the wall from the room
    the right hand points to -x): with any drop allowed it may slide to the wall's ends."""
    cands = problem.uniqueness.candidates
    xy = np.asarray(cands.positions)
    bottom = np.flatnonzero(np.isclose(xy[:, 1], xy[:, 1].min()))
    xs = np.sort(xy[bottom, 0])
    assert np.allclose(np.diff(xs), 0.5)  # one straight run of sites along the bottom wall
    middle = int(cands.ids[bottom[np.argsort(xy[bottom, 0])][len(bottom) // 2]])
    records = _records(problem, [middle])
    assert wall_tangent(records[0]) in ((1.0, 0.0), (-1.0, 0.0))
    t = landmark_tolerances(problem, records, drop=1.0)[middle]
    x = records[0].x
    assert sorted(t) == sorted([x - xs.min(), xs.max() - x])


def test_with_tolerances_fills_extra(problem):
    ids = [int(problem.candidates.ids[5])]
    out = with_tolerances(_records(problem, ids), problem)
    e = out[0].extra
    assert e["tolerance_m"] == min(e["tolerance_left_m"], e["tolerance_right_m"])
