"""Built-in plugin: the greedy placer, *min u*, and the paper's baselines."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl
from lmplace.placement.baselines import ContourPlacer, RandomPlacer, SpacePlacer
from lmplace.placement.greedy import GreedyPlacer, MinUniquenessPlacer


@hookimpl
def lmplace_register_placers(register):
    register("greedy", GreedyPlacer,
             summary="Algorithm 1: add the best candidate until the normalized gradient < epsilon")
    register("min-u", MinUniquenessPlacer, summary="greedy on the minimum uniqueness (min u)")
    register("contour", ContourPlacer,
             summary="uniform contour sampling: nearest next candidate, radius exclusion")
    register("space", SpacePlacer,
             summary="uniform space sampling: candidate nearest each square region's centre")
    register("random", RandomPlacer, summary="random candidates with radius exclusion")
