"""A minimal lmplace plugin: the ``farthest-point`` placer and the ``ray-beam`` sensor."""

from lmplace_example.beam_sensor import BeamModelSensor
from lmplace_example.placer import FarthestPointPlacer

__all__ = ["BeamModelSensor", "FarthestPointPlacer"]
__version__ = "0.1.0"
