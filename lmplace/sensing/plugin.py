"""Built-in plugin: the likelihood-field sensor."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_sensors(register):
    pass
