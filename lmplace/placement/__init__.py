"""Landmark placement: greedy Algorithm 1, *min u*, the paper's baselines, masks and layouts."""

from lmplace.placement.baselines import ContourPlacer, RandomPlacer, SpacePlacer
from lmplace.placement.greedy import GreedyPlacer, MinUniquenessPlacer
from lmplace.placement.landmarks import read_landmarks, write_landmarks
from lmplace.placement.masks import allowed_sites, read_mask
from lmplace.placement.place import PlacementResult, place
from lmplace.placement.problem import PlacementProblem, build_placement_problem

__all__ = [
    "ContourPlacer",
    "GreedyPlacer",
    "MinUniquenessPlacer",
    "PlacementProblem",
    "PlacementResult",
    "RandomPlacer",
    "SpacePlacer",
    "allowed_sites",
    "build_placement_problem",
    "place",
    "read_landmarks",
    "read_mask",
    "write_landmarks",
]
