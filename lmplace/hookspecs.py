"""Pluggy hook specifications for lmplace.

Every kind of implementation has one registration hook that receives a ``register`` callable::

    @lmplace.hookimpl
    def lmplace_register_placers(register):
        register("farthest-point", FarthestPointPlacer, summary="spread landmarks out")

``register(name, factory, *, summary="", options=None)`` adds ``factory`` under ``name``;
calling the factory with the host's arguments (:data:`HOST_ARGUMENTS`) and keyword options
returns an object implementing the interface of that kind (:mod:`lmplace.interfaces`).
``options`` declares those keyword options (:mod:`lmplace.options`): ``None`` reads them from
the factory's signature; a class, a callable or ``"module:attribute"`` reads that signature
instead (for a wrapper that forwards ``**options``); or a list of
:class:`~lmplace.options.Option`. Options are validated against the declaration before a
factory is called from the CLI or a study spec (docs/design.md, section 5).

A hook implementation may accept fewer arguments than its specification, so specifications can
grow new arguments without breaking plugins.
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
    "engine": "lmplace_register_engines",
    "objective": "lmplace_register_objectives",
    "placer": "lmplace_register_placers",
    "localizer": "lmplace_register_localizers",
    "executor": "lmplace_register_executors",
    "command": "lmplace_register_commands",
}

#: Positional arguments the host passes a factory of each kind before the keyword options
#: (not options themselves).
HOST_ARGUMENTS: dict[str, tuple[str, ...]] = {
    "map": ("path",),
    "engine": ("problem",),
    "localizer": ("map", "sensor", "landmark_ids"),
}


@hookspec
def lmplace_register_maps(register):
    """Register map kinds: factories ``(path, **options) -> MapModel``."""


@hookspec
def lmplace_register_sensors(register):
    """Register sensor models: factories ``(**options) -> SensorModel``."""


@hookspec
def lmplace_register_engines(register):
    """Register uniqueness engines: factories ``(problem, **options) -> Engine`` over a
    :class:`~lmplace.uniqueness.problem.UniquenessProblem` (``evaluate``, ``session``)."""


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
    """Register CLI commands.

    ``register("name", typer_app)`` adds a command group ``lmplace name`` (a zero-argument
    factory returning the app works too); ``register("group name", function)`` adds the
    command function ``lmplace group name`` to a core group (``maps``, ``study``), the way
    lmplace-open3d adds ``lmplace maps convert``.
    """
