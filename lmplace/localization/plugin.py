"""Built-in plugin: the mcl localizer."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_localizers(register):
    pass
