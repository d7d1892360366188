"""Built-in plugin: the ``avg`` and ``min`` objectives."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl
from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness


@hookimpl
def lmplace_register_objectives(register):
    register("avg", AverageUniqueness,
             summary="mean normalized uniqueness over states (paper eq. 6), optional weights")
    register("min", MinimumUniqueness,
             summary="minimum normalized uniqueness over states (the paper's min u)")
