"""Hook implementations of lmplace-example (entry point ``example`` in the ``lmplace`` group)."""

from __future__ import annotations

from lmplace import hookimpl


@hookimpl
def lmplace_register_placers(register):
    from lmplace_example.placer import FarthestPointPlacer

    register("farthest-point", FarthestPointPlacer,
             summary="farthest-point sampling over candidates (example plugin)")


@hookimpl
def lmplace_register_sensors(register):
    from lmplace_example.beam_sensor import BeamModelSensor

    register("ray-beam", BeamModelSensor,
             summary="ray-cast beam model with landmark detection (example plugin)")
