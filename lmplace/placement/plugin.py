"""Built-in plugin: the greedy and baseline placers."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_placers(register):
    pass
