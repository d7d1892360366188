"""Hook implementations of lmplace-example (entry point ``example`` in the ``lmplace`` group)."""

from __future__ import annotations

from lmplace import hookimpl


@hookimpl
def lmplace_register_placers(register):
    from lmplace_example.placer import FarthestPointPlacer

    register("farthest-point", FarthestPointPlacer,
             summary="farthest-point sampling over candidates (example plugin)")
