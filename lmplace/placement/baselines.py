"""The paper's baseline placers (Meyer-Delius et al., ICRA 2011, section VI-A).

- ``contour``: a random first candidate, then repeatedly the remaining candidate nearest to the
  previous pick; after each pick every candidate within ``radius_m`` of it is removed.
- ``space``: the map is cut into square regions of side ``region_m``; in each region that holds
  candidates, the candidate nearest the region's centre is picked.
- ``random``: random picks, with the same radius exclusion as ``contour``.

For comparisons at equal count (``count=K``), the radius or region size is searched so that the
baseline yields exactly ``K``. The count is a step function of the radius that is not always
monotone, so the search brackets by bisection and then scans the bracket; where no radius gives
exactly ``K`` the nearest larger layout is cut to ``K`` in pick order, and ``info["exact"]`` says
so. A count above the number of candidates is an error.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from lmplace.errors import InputError
from lmplace.interfaces import Placer
from lmplace.types import Placement


def contour_sampling(positions: np.ndarray, radius_m: float, first: int) -> list[int]:
    """Indices picked by uniform contour sampling from candidate ``first``."""
    n = len(positions)
    alive = np.ones(n, dtype=bool)
    tree = cKDTree(positions)
    picks = []
    current = first
    while True:
        picks.append(current)
        alive[tree.query_ball_point(positions[current], radius_m)] = False
        alive[current] = False
        if not alive.any():
            return picks
        remaining = np.flatnonzero(alive)
        d2 = np.sum((positions[remaining] - positions[current]) ** 2, axis=1)
        current = int(remaining[np.argmin(d2)])  # ties: lowest index


def random_sampling(positions: np.ndarray, radius_m: float, order: np.ndarray) -> list[int]:
    """Indices picked at random (in the fixed random ``order``) with radius exclusion."""
    alive = np.ones(len(positions), dtype=bool)
    tree = cKDTree(positions)
    picks = []
    for i in order:
        if alive[i]:
            picks.append(int(i))
            alive[tree.query_ball_point(positions[i], radius_m)] = False
    return picks


def space_sampling(positions: np.ndarray, region_m: float,
                   bounds: tuple[float, float, float, float]) -> list[int]:
    """Indices picked by uniform space sampling with square regions of side ``region_m``."""
    x0, y0 = bounds[0], bounds[1]
    cell = np.floor((positions - (x0, y0)) / region_m).astype(np.int64)
    centres = (cell + 0.5) * region_m + (x0, y0)
    d2 = np.sum((positions - centres) ** 2, axis=1)
    key = cell[:, 0] * (1 << 31) + cell[:, 1]
    # Per region: nearest to the centre, ties to the lowest index.
    order = np.lexsort((np.arange(len(positions)), d2, key))
    first = np.ones(len(order), dtype=bool)
    first[1:] = key[order][1:] != key[order][:-1]
    return sorted(order[first].tolist())


def search_count(sample: Callable[[float], list[int]], count: int, lo: float,
                 hi: float, *, decreasing: bool = True,
                 iterations: int = 60) -> tuple[list[int], float, bool]:
    """Find a parameter whose sample has ``count`` picks; count falls as the parameter grows.

    Returns ``(picks, parameter, exact)``.
    """
    best: tuple[int, float, list[int]] | None = None  # smallest surplus above count

    def consider(p: float) -> list[int]:
        nonlocal best
        picks = sample(p)
        if len(picks) >= count and (best is None or len(picks) - count < best[0]):
            best = (len(picks) - count, p, picks)
        return picks

    a, b = lo, hi
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        n = len(consider(mid))
        if n == count:
            return best[2], mid, True
        if (n > count) == decreasing:
            a = mid
        else:
            b = mid
        if b - a < 1e-9 * max(1.0, hi):
            break
    for p in np.linspace(lo, hi, 257)[1:-1]:  # the count is not always monotone: scan
        if len(consider(float(p))) == count:
            return best[2], float(p), True
    if best is None:
        picks = sample(lo)
        return picks[:count], lo, len(picks) == count
    return best[2][:count], best[1], best[0] == 0


class _BaselinePlacer(Placer):
    """Shared logic: equal-count search, trace of the objective, the Placement record."""

    parameter = "radius_m"

    def __init__(self, *, count: int | None = None, radius_m: float | None = None,
                 region_m: float | None = None, **_ignored):
        if count is not None and (isinstance(count, bool) or int(count) != count or count < 1):
            raise InputError(f"expected a whole number >= 1, got {count!r}", field="count")
        value = radius_m if self.parameter == "radius_m" else region_m
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"expected a number > 0, got {value!r}", field=self.parameter)
        if count is None and value is None:
            raise InputError(f"give count (equal-count comparison) or {self.parameter}",
                             field="count")
        self.count = None if count is None else int(count)
        self.value = value

    def _sampler(self, positions, rng, bounds) -> Callable[[float], list[int]]:
        raise NotImplementedError

    def place(self, problem, rng: np.random.Generator) -> Placement:
        start = time.perf_counter()
        positions = problem.candidates.positions
        n = len(positions)
        if self.count is not None and self.count > n:
            from lmplace.placement.problem import count_error

            raise count_error(self.count, problem)
        if n == 0:
            raise InputError("no candidates to place landmarks on", field="candidates")
        xmin, ymin, xmax, ymax = problem.map.bounds
        sample = self._sampler(positions, rng, (xmin, ymin, xmax, ymax))
        exact = True
        if self.count is None:
            picks, value = sample(self.value), self.value
        else:
            diag = math.hypot(xmax - xmin, ymax - ymin) * 2 + 1.0
            picks, value, exact = search_count(sample, self.count, 1e-6, diag)
        site_ids = tuple(int(problem.candidates.ids[i]) for i in picks)
        trace = problem.trace(site_ids)
        return Placement(
            landmark_ids=site_ids, existing_ids=tuple(problem.existing_ids),
            objective_trace=trace, gains=np.diff(trace), stop_count=len(site_ids),
            n_candidates=n, placer=self.name,
            info={self.parameter: value, "exact": exact, "count": self.count,
                  "seconds": time.perf_counter() - start},
        )


class ContourPlacer(_BaselinePlacer):
    """Uniform contour sampling (``contour``)."""

    name = "contour"

    def _sampler(self, positions, rng, bounds):
        first = int(rng.integers(len(positions)))
        return lambda r: contour_sampling(positions, r, first)


class RandomPlacer(_BaselinePlacer):
    """Random sampling with radius exclusion (``random``)."""

    name = "random"

    def _sampler(self, positions, rng, bounds):
        order = rng.permutation(len(positions))
        return lambda r: random_sampling(positions, r, order)


class SpacePlacer(_BaselinePlacer):
    """Uniform space sampling over square regions (``space``)."""

    name = "space"
    parameter = "region_m"
    #: The regions are a fixed grid: the layout never draws from the generator, so a study
    #: places it once (:func:`lmplace.study.runner.is_deterministic`).
    deterministic = True

    def _sampler(self, positions, rng, bounds):
        return lambda s: space_sampling(positions, s, bounds)
