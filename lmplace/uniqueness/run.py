"""One call from a map and a sensor to per-state uniqueness (what ``lmplace uniqueness`` runs)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lmplace.errors import InputError, UnknownPluginError
from lmplace.interfaces import MapModel, SensorModel
from lmplace.uniqueness.problem import UniquenessProblem, build_problem
from lmplace.uniqueness.result import UniquenessResult

__all__ = ["UniquenessRun", "check_candidates", "uniqueness_map"]


@dataclass(frozen=True, eq=False)
class UniquenessRun:
    """Problem, engine and result of :func:`uniqueness_map`, with wall times (seconds)."""

    problem: UniquenessProblem
    engine: Any
    result: UniquenessResult
    seconds: dict[str, float] = field(default_factory=dict)


def check_candidates(problem: UniquenessProblem, landmark_ids: Iterable[int], *,
                     source=None) -> tuple[int, ...]:
    """Landmark ids that are all candidates of ``problem`` (else one clear InputError)."""
    ids = tuple(int(i) for i in landmark_ids)
    cand = set(problem.candidates.ids.tolist())
    bad = [i for i in ids if i not in cand]
    if bad:
        pos = problem.map.candidates()
        lookup = {int(s): p for s, p in zip(pos.ids, pos.positions, strict=True)}
        where = ", ".join(f"{i} at ({lookup[i][0]:.2f}, {lookup[i][1]:.2f})" if i in lookup
                          else str(i) for i in bad[:5])
        raise InputError(f"landmarks {where} are not candidates (no ideal beam of any state "
                         "hits them)", source=source, field="landmarks")
    return ids


def uniqueness_map(map: MapModel, sensor: SensorModel, *, n_theta: int = 4,
                   normalization: str = "self", engine: str = "fast",
                   landmark_ids: Iterable[int] = (), landmarks_source=None,
                   engine_options: dict | None = None, memory_limit_mb: float | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   candidates: str = "visible") -> UniquenessRun:
    """Build the problem, the engine, and evaluate uniqueness with ``landmark_ids``
    (``candidates``: the candidate set, :data:`lmplace.uniqueness.problem.CANDIDATE_SETS`).

    ``engine`` names an ``engine`` plugin; ``engine_options`` are checked against its declared
    options before anything is computed. ``progress(done, total)`` goes to engines that take a
    ``progress`` option.
    """
    from lmplace.registry import get_registry
    from lmplace.uniqueness import make_engine

    registry = get_registry()
    try:
        entry = registry.get("engine", engine)
    except UnknownPluginError as exc:
        raise InputError(str(exc), field="engine") from None
    options = dict(engine_options or {})
    registry.check_options("engine", engine, options)
    t0 = time.perf_counter()
    problem = build_problem(map, sensor, n_theta=n_theta, normalization=normalization,
                            memory_limit_mb=memory_limit_mb, candidates=candidates)
    ids = check_candidates(problem, np.asarray(list(landmark_ids), dtype=np.int64).tolist(),
                           source=landmarks_source)
    t1 = time.perf_counter()
    if progress is not None and "progress" in entry.options:
        options.setdefault("progress", progress)
    eng = make_engine(engine, problem, **options)
    t2 = time.perf_counter()
    result = eng.evaluate(ids)
    t3 = time.perf_counter()
    return UniquenessRun(problem, eng, result,
                         {"problem": t1 - t0, "engine": t2 - t1, "evaluate": t3 - t2,
                          "total": t3 - t0})
