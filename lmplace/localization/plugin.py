"""Built-in plugin: the mcl localizer."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_localizers(register):
    from lmplace.localization.mcl import make_mcl

    register("mcl", make_mcl,
             summary="Monte Carlo localization, likelihood field with landmark beams")
