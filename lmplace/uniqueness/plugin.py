"""Built-in plugin: the avg and min objectives."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_objectives(register):
    pass
