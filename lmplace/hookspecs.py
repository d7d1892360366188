"""Pluggy hook specifications for lmplace.

Every kind of implementation has one registration hook that receives a ``register`` callable::

    @lmplace.hookimpl
    def lmplace_register_placers(register):
        register("farthest-point", FarthestPointPlacer, summary="spread landmarks out")

``register(name, factory, *, summary="")`` adds ``factory`` under ``name``; calling the factory
with keyword options returns an object implementing the interface of that kind
(:mod:`lmplace.interfaces`). A hook implementation may accept fewer arguments than its
specification, so specifications can grow new arguments without breaking plugins.
"""

from __future__ import annotations

import pluggy

PROJECT_NAME = "lmplace"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)

#: Plugin kinds, each with its hook ``lmplace_register_<plural>``.
KINDS: dict[str, str] = {
    "map": "lmplace_register_maps",
    "sensor": "lmplace_register_sensors",
    "objective": "lmplace_register_objectives",
    "placer": "lmplace_register_placers",
    "localizer": "lmplace_register_localizers",
    "executor": "lmplace_register_executors",
    "command": "lmplace_register_commands",
}


@hookspec
def lmplace_register_maps(register):
    """Register map kinds: factories ``(path, **options) -> MapModel``."""


@hookspec
def lmplace_register_sensors(register):
    """Register sensor models: factories ``(**options) -> SensorModel``."""


@hookspec
def lmplace_register_objectives(register):
    """Register objectives: factories ``(**options) -> Objective``."""


@hookspec
def lmplace_register_placers(register):
    """Register placers: factories ``(**options) -> Placer``."""


@hookspec
def lmplace_register_localizers(register):
    """Register localizers: factories ``(map, sensor, **options) -> Localizer``."""


@hookspec
def lmplace_register_executors(register):
    """Register executors: factories ``(**options) -> Executor``."""


@hookspec
def lmplace_register_commands(register):
    """Register CLI command groups: ``register(name, typer_app, summary=...)``."""
