"""A minimal lmplace plugin: the ``farthest-point`` placer."""

from lmplace_example.placer import FarthestPointPlacer

__all__ = ["FarthestPointPlacer"]
__version__ = "0.1.0"
