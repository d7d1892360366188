"""Built-in plugin: the serial, process and dask executors."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_executors(register):
    pass
