"""Farthest-point sampling over the candidate sites.

References
----------
T. F. Gonzalez, "Clustering to minimize the maximum intercluster distance", Theoretical
Computer Science 38, 1985 (the greedy farthest-first traversal, a 2-approximation of k-center).
"""

from __future__ import annotations

import time

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Placer
from lmplace.types import Placement


class FarthestPointPlacer(Placer):
    """Spread ``count`` landmarks out: each pick is the candidate farthest from all picks so far.

    Parameters
    ----------
    count : int
        Landmarks to place (required, ``1 <= count <= candidates``).
    evaluate : bool, default True
        Compute the problem's objective after every pick (``Placement.objective_trace``);
        False leaves it NaN (faster).

    Notes
    -----
    The first pick is ``rng``'s choice among the candidates, unless landmarks are installed:
    then it is the candidate farthest from them. Distances are Euclidean between site positions;
    ties go to the lowest site id.
    """

    name = "farthest-point"

    def __init__(self, *, count: int | None = None, evaluate: bool = True, **_ignored):
        if count is None:
            raise InputError("the farthest-point placer needs a count", field="count")
        if isinstance(count, bool) or int(count) != count or count < 1:
            raise InputError(f"expected a whole number >= 1, got {count!r}", field="count")
        self.count = int(count)
        self.evaluate = bool(evaluate)

    def place(self, problem, rng: np.random.Generator) -> Placement:
        start = time.perf_counter()
        ids = np.asarray(problem.candidates.ids, dtype=np.int64)
        pos = np.asarray(problem.candidates.positions, dtype=np.float64)
        if self.count > len(ids):
            raise InputError(f"count {self.count} is larger than the number of candidates "
                             f"({len(ids)})", field="count")
        order = np.argsort(ids, kind="stable")  # argmax on this order: ties -> lowest id
        ids, pos = ids[order], pos[order]
        nearest = np.full(len(ids), np.inf)
        if problem.existing_ids:
            existing = problem.positions(problem.existing_ids)
            nearest = np.linalg.norm(pos[:, None] - existing[None], axis=2).min(axis=1)
            first = int(np.argmax(nearest))
        else:
            first = int(rng.integers(len(ids)))
        picks = [first]
        nearest = np.minimum(nearest, np.linalg.norm(pos - pos[first], axis=1))
        while len(picks) < self.count:
            nxt = int(np.argmax(nearest))
            picks.append(nxt)
            nearest = np.minimum(nearest, np.linalg.norm(pos - pos[nxt], axis=1))
        chosen = tuple(int(ids[i]) for i in picks)
        if self.evaluate:
            trace = np.asarray(problem.trace(chosen), dtype=np.float64)
        else:
            trace = np.full(len(chosen) + 1, np.nan)
        return Placement(landmark_ids=chosen, existing_ids=tuple(problem.existing_ids),
                         objective_trace=trace, gains=np.diff(trace), stop_count=len(chosen),
                         n_candidates=len(ids), placer=self.name,
                         info={"count": self.count, "seconds": time.perf_counter() - start})
