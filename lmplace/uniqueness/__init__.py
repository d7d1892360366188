"""Pose uniqueness (paper section IV, eq. 5) and the engines that compute it.

``build_problem(map, sensor)`` makes the state space, ideal scans and candidate sites;
``ENGINES[name](problem, **options)`` computes uniqueness (``evaluate``) and runs incremental
sessions for greedy placement (``session``). ``reference`` is eq. 5 done literally; ``fast``
screens pairs and updates incrementally (DESIGN section 4).
"""

from __future__ import annotations

from lmplace.uniqueness.fast import FastEngine, FastSession, pruning_bound
from lmplace.uniqueness.problem import NORMALIZATIONS, UniquenessProblem, build_problem
from lmplace.uniqueness.reference import ReferenceEngine, ReferenceSession
from lmplace.uniqueness.result import Session, UniquenessResult, argmax_lowest_id

#: Engines by name: ``ENGINES[name](problem, **options)``.
ENGINES = {"reference": ReferenceEngine, "fast": FastEngine}

__all__ = [
    "ENGINES",
    "NORMALIZATIONS",
    "FastEngine",
    "FastSession",
    "ReferenceEngine",
    "ReferenceSession",
    "Session",
    "UniquenessProblem",
    "UniquenessResult",
    "argmax_lowest_id",
    "build_problem",
    "pruning_bound",
]
