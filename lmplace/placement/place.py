"""``place()``: the library call behind ``lmplace place``."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from lmplace.interfaces import MapModel, Placer, SensorModel
from lmplace.placement.masks import allowed_sites
from lmplace.placement.problem import PlacementProblem, build_placement_problem
from lmplace.types import Placement


@dataclass
class PlacementResult:
    """A placement with the uniqueness before and after it."""

    problem: PlacementProblem
    placement: Placement
    before: Any  # UniquenessResult with the existing landmarks only
    after: Any  # UniquenessResult with the selected landmarks
    seconds: float

    @property
    def selected_ids(self) -> tuple[int, ...]:
        return self.placement.selected_ids


def place(map: MapModel, *, placer: str | Placer = "greedy", objective: str = "avg",
          sensor: SensorModel | None = None, engine: str = "fast", n_theta: int = 4,
          normalization: str = "self", forbidden=None, mountable=None, existing_ids=(),
          weights=None, seed: int | None = 0, placer_options: dict[str, Any] | None = None,
          registry=None, candidates: str = "visible") -> PlacementResult:
    """Place landmarks on ``map``.

    Parameters
    ----------
    map : MapModel
    placer : str or Placer
        A registered placer name (built with ``placer_options``) or a placer object.
    objective : str
        A registered objective name.
    sensor : SensorModel, optional
        Default: ``likelihood-field`` with its defaults.
    engine : {"fast", "reference"}
    forbidden, mountable : OccupancyGrid, optional
        Masks read with :func:`lmplace.placement.masks.read_mask`.
    existing_ids : sequence of int
        Installed landmarks (site ids) to keep and add to.
    seed : int
        Seeds the placer's random choices (baselines).
    placer_options : dict
        Passed to the placer's factory (``epsilon``, ``count``, ``max_count``, ...).
    candidates : {"visible", "occupied"}
        The candidate set (:data:`lmplace.uniqueness.problem.CANDIDATE_SETS`).
    """
    from lmplace.registry import get_registry

    registry = registry or get_registry()
    start = time.perf_counter()
    sensor = sensor or registry.create("sensor", "likelihood-field")
    objective_obj = registry.create("objective", objective)
    placer_obj = placer if isinstance(placer, Placer) else registry.create(
        "placer", placer, **(placer_options or {}))
    allowed = None
    if forbidden is not None or mountable is not None:
        allowed = allowed_sites(map, forbidden=forbidden, mountable=mountable)
    problem = build_placement_problem(map, sensor, objective=objective_obj, engine=engine,
                                      n_theta=n_theta, normalization=normalization,
                                      allowed_site_ids=allowed, existing_ids=existing_ids,
                                      weights=weights, candidates=candidates)
    placement = placer_obj.place(problem, np.random.default_rng(seed))
    before = problem.engine.evaluate(np.asarray(problem.existing_ids, dtype=np.int64))
    after = problem.engine.evaluate(np.asarray(placement.selected_ids, dtype=np.int64))
    return PlacementResult(problem, placement, before, after, time.perf_counter() - start)
