"""Landmark placement: greedy Algorithm 1, *min u*, the paper's baselines, masks and layouts."""

import sys
import types
from typing import TYPE_CHECKING

from lmplace._lazy import lazy_exports

if TYPE_CHECKING:
    from lmplace.placement.baselines import ContourPlacer, RandomPlacer, SpacePlacer
    from lmplace.placement.greedy import GreedyPlacer, MinUniquenessPlacer
    from lmplace.placement.landmarks import read_landmarks, write_landmarks
    from lmplace.placement.masks import allowed_sites, read_mask
    from lmplace.placement.place import PlacementResult, place
    from lmplace.placement.problem import PlacementProblem, build_placement_problem



class _Package(types.ModuleType):
    """The package's module type: the function ``place`` shares its name with its submodule,
    and importing the submodule binds the module as the package's attribute; the function is
    kept instead (what ``from lmplace.placement.place import place`` here did when eager)."""

    def __setattr__(self, name: str, value) -> None:
        if name == "place" and isinstance(value, types.ModuleType):
            value = value.place
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

# Imported on first access: the plugin loader imports this package at every start-up.
__getattr__, __dir__ = lazy_exports(__name__, {
    "lmplace.placement.place": ["PlacementResult", "place"],
    "lmplace.placement.baselines": ["ContourPlacer", "RandomPlacer", "SpacePlacer"],
    "lmplace.placement.greedy": ["GreedyPlacer", "MinUniquenessPlacer"],
    "lmplace.placement.landmarks": ["read_landmarks", "write_landmarks"],
    "lmplace.placement.masks": ["allowed_sites", "read_mask"],
    "lmplace.placement.problem": ["PlacementProblem", "build_placement_problem"],
}, globals())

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
