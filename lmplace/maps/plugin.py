"""Built-in plugin: the occupancy-grid map."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_maps(register):
    pass
