"""Greedy placement (Algorithm 1, gradient stop ε = 1, objective avg): fast vs literal.

Per map (0.5 m working grid, 4 headings, default sensor: 61 beams, 180°, 10 m): states M,
candidates N, picks until the gradient rule stops, picks as a percentage of N, the fast greedy
time (``GreedyPlacer.place`` on the fast engine, engine build excluded, numba compiled), and
the time of literal Algorithm 1: every step evaluates every remaining candidate with a full
``ReferenceEngine.evaluate``. On the tiny map literal Algorithm 1 runs in full (and must give
the same picks). Elsewhere it is extrapolated: one reference evaluation is timed on a random
subset of rows (its cost is linear in the rows) and a full literal run costs
``sum over steps s = 0..picks of (N - s)`` such evaluations (the last step finds the pick that
fails the rule); ``literal_step_s`` is the extrapolated first step, next to the fast engine's
measured first step (``fast_step_s``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

TITLE = "greedy placement (fast vs literal Algorithm 1)"

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps"

#: Two identical rooms joined by a door (the placement tests' twin map), for the full literal run.
TINY = [
    "###########",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
]


def _tiny_map():
    from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
    from lmplace.types import Raster

    code = {"#": 1, ".": 0, " ": -1}
    cells = np.array([[code[c] for c in row] for row in reversed(TINY)], dtype=np.int8)
    return OccupancyGridMap(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.5, *cells.shape)), 0.5)


def _maps(quick: bool):
    from lmplace.maps import make_environment
    from lmplace.maps.grid import OccupancyGridMap

    yield "tiny (twin rooms)", _tiny_map(), True
    for kind in ("symmetric", "office", "corridor"):
        yield kind, OccupancyGridMap(make_environment(kind), 0.5), False
        if quick:
            return
    path = DATA / "intel" / "intel_res0.05.yaml"
    if path.is_file():
        yield "intel", OccupancyGridMap.from_yaml(path, 0.5), False


def _literal(problem, objective, epsilon):
    """Literal Algorithm 1 on the reference engine (ties to the lowest id), gradient stop."""
    from lmplace.uniqueness.result import argmax_lowest_id

    engine = problem.engine
    chosen: list[int] = []
    current = objective(engine.evaluate(np.array(chosen, dtype=np.int64)).u_n)
    remaining = sorted(int(c) for c in problem.candidates.ids)
    n = len(remaining)
    while remaining:
        values = [objective(engine.evaluate(np.array(chosen + [c], dtype=np.int64)).u_n)
                  for c in remaining]
        site, value = argmax_lowest_id(np.array(values), np.array(remaining))
        if (value - current) * n < epsilon:
            break
        remaining.remove(site)
        chosen.append(site)
        current = value
    return chosen


def run(quick: bool = False) -> list[dict]:
    from lmplace.placement import GreedyPlacer, build_placement_problem
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import ReferenceEngine
    from lmplace.uniqueness.objectives import AverageUniqueness

    sensor = LikelihoodFieldSensor()
    objective = AverageUniqueness()
    rng = np.random.default_rng(0)
    rows = []
    warm = False
    for name, m, full_literal in _maps(quick):
        problem = build_placement_problem(m, sensor, objective=objective)
        if not warm:  # numba compilation (or cache load) outside the timings
            GreedyPlacer(count=1).place(problem, None)
            warm = True
        session = problem.engine.session(())
        t = time.perf_counter()
        session.best_candidate(objective)
        fast_step = time.perf_counter() - t
        t = time.perf_counter()
        placement = GreedyPlacer(epsilon=1.0).place(problem, None)
        greedy_s = time.perf_counter() - t
        picks, n = placement.stop_count, problem.n_candidates
        n_states = len(problem.uniqueness.states)
        evaluations = sum(n - s for s in range(min(picks + 1, n)))
        ref_problem = build_placement_problem(m, sensor, objective=objective,
                                              engine="reference")
        if full_literal:
            t = time.perf_counter()
            chosen = _literal(ref_problem, objective, 1.0)
            literal_s = time.perf_counter() - t
            assert chosen == list(placement.landmark_ids), "literal Algorithm 1 disagrees"
            literal_step = literal_s / max(1, picks + 1)
            note = ""
        else:
            ref = ReferenceEngine(ref_problem.uniqueness)
            sample = rng.choice(n_states, size=min(n_states, 20 if quick else 40),
                                replace=False)
            landmarks = tuple(int(i) for i in placement.landmark_ids[:1])
            t = time.perf_counter()
            ref.evaluate_rows(landmarks, sample)
            per_eval = (time.perf_counter() - t) / len(sample) * n_states
            literal_step = n * per_eval
            literal_s = evaluations * per_eval
            note = ("literal Algorithm 1 is extrapolated except on the tiny map: one "
                    "ReferenceEngine.evaluate timed on a random subset of rows, times "
                    "sum_{s=0..picks} (N - s) evaluations (literal_step_s: its first step)")
        rows.append({"map": name, "M": n_states, "N": n, "picks": picks,
                     "percent_of_candidates": 100.0 * picks / n, "greedy_s": greedy_s,
                     "fast_step_s": fast_step, "literal_step_s": literal_step,
                     "literal_s": literal_s, "speedup": literal_s / greedy_s,
                     "note": note})
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
