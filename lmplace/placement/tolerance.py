"""Per-landmark tolerance: how far a landmark may move along its wall (docs/placement.md).

For each placed landmark, the neighbouring candidate sites along its wall are tried one by one
in both directions, with the engine's incremental session: remove the landmark, add the
neighbour, read the objective, take the neighbour away again (the landmark is restored after
its walk). A direction's tolerance is the distance to the farthest site reached before the
objective falls below ``(1 - TOLERANCE_DROP)`` times its value for the layout, or before the
wall ends (no candidate site: a corner, an opening, a site no beam hits) or another landmark is
in the way. Sites are ``working_resolution_m`` apart, so tolerances are multiples of it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from lmplace.interfaces import objective_value
from lmplace.placement.landmarks import LandmarkRecord

__all__ = ["TOLERANCE_DROP", "Tolerance", "landmark_tolerances", "with_tolerances",
           "wall_tangent"]

#: Relative drop of the objective that ends a landmark's walk along its wall (1 %).
TOLERANCE_DROP = 0.01


def wall_tangent(record: LandmarkRecord) -> tuple[float, float]:
    """Unit step along the landmark's wall, to the right of a person facing it: from the
    mount's normal, snapped to the grid axes (sites are working cells). Without a mount
    (hand-written layouts) the x axis."""
    if record.mount is None:
        return (1.0, 0.0)
    nx, ny = record.mount.normal_x, record.mount.normal_y
    tx, ty = -ny, nx  # as lmplace.placement.exports: right of a person facing the wall
    return (math.copysign(1.0, tx), 0.0) if abs(tx) >= abs(ty) else (0.0, math.copysign(1.0, ty))


class Tolerance(tuple):
    """``(left_m, right_m)``: how far the landmark may move each way along its wall."""

    @property
    def left_m(self) -> float:
        return self[0]

    @property
    def right_m(self) -> float:
        return self[1]


def landmark_tolerances(problem, records, *, drop: float = TOLERANCE_DROP,
                        max_steps: int = 50) -> dict[int, Tolerance]:
    """Tolerance of every placed landmark (``order >= 1``) of ``records``.

    Parameters
    ----------
    problem : PlacementProblem
        The placement's problem (engine, objective, weights, candidates).
    records : sequence of LandmarkRecord
        The layout (existing landmarks, ``order == 0``, stay and get no tolerance).
    drop : float
        Relative drop of the objective that ends a walk.
    max_steps : int
        Sites tried per direction at most.

    Returns
    -------
    dict
        Site id -> :class:`Tolerance` (metres).
    """
    engine, objective, weights = problem.engine, problem.objective, problem.weights
    ids = [r.id for r in records]
    session = engine.session(ids)

    def value() -> float:
        return float(objective_value(objective, session.u_n, weights, engine=engine,
                                     landmark_ids=session.landmark_ids))

    base = value()
    floor = base - drop * abs(base)
    cands = np.asarray(problem.uniqueness.candidates.ids, dtype=np.int64)
    positions = np.asarray(problem.uniqueness.candidates.positions, dtype=np.float64)
    tree = cKDTree(positions)
    step_m = float(problem.uniqueness.map.working_resolution_m)
    out: dict[int, Tolerance] = {}
    for r in records:
        if r.order < 1:
            continue
        i = int(np.flatnonzero(cands == r.id)[0])
        tx, ty = wall_tangent(r)
        session.remove(r.id)
        reach = []
        for sign in (-1.0, 1.0):
            far = 0.0
            for k in range(1, max_steps + 1):
                target = positions[i] + sign * k * step_m * np.array([tx, ty])
                dist, j = tree.query(target)
                site = int(cands[j])
                if dist > 0.25 * step_m or site in session.landmark_ids:
                    break  # the wall ends here, or another landmark is in the way
                session.add(site)
                ok = value() >= floor
                session.remove(site)
                if not ok:
                    break
                far = k * step_m
            reach.append(far)
        session.add(r.id)
        out[r.id] = Tolerance(reach)
    return out


def with_tolerances(records, problem, **options) -> list[LandmarkRecord]:
    """``records`` with ``tolerance_m`` (the smaller of the two directions, so ``±`` holds),
    ``tolerance_left_m`` and ``tolerance_right_m`` (facing the wall) in their ``extra``."""
    tolerances = landmark_tolerances(problem, records, **options)
    out = []
    for r in records:
        t = tolerances.get(r.id)
        if t is None:
            out.append(r)
            continue
        out.append(replace(r, extra={**r.extra, "tolerance_m": min(t),
                                     "tolerance_left_m": t.left_m,
                                     "tolerance_right_m": t.right_m}))
    return out
