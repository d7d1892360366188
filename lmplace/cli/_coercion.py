"""Typer's value conversion without pydantic for the values that are already of their type.

Typer 0.29 converts every parameter value through a pydantic ``TypeAdapter`` built on first
use (``typer._coercion.build_runtime_param``): the first conversion imports pydantic and each
adapter costs its schema, about 0.15-0.2 s CPU for a command run such as ``lmplace uniqueness
MAP -o DIR``, although almost every value there is a default of its own type (``0.5`` for a
``float``), a string for a ``str`` or unset (``None``), which the adapters return unchanged.
:func:`command_class` gives Typer's command class a conversion that returns such a value as it
is (``None`` as Typer's own rule does; exact type ``str``, ``int`` or ``float`` without parser,
bounds or clamping) and hands every other value to Typer's own conversion, built then; so the
values, and the messages for bad ones, are Typer's (tests/cli/test_startup.py compares both on
four commands, good and bad values). On a Typer without this conversion layer
(``_runtime_param``) nothing changes (docs/design.md, section 7, start-up).
"""

from __future__ import annotations

from typing import Any

#: Annotations whose values of exactly that type Typer's adapters return unchanged.
_PLAIN = (str, int, float)


class _AsIs:
    """A parameter's runtime conversion: ``value`` itself when it is already of the
    parameter's plain type, else Typer's conversion (built on first need)."""

    __slots__ = ("_param", "_typer")

    def __init__(self, param):
        self._param = param
        self._typer = None

    def coerce(self, value: Any, param, ctx) -> Any:
        multiple = param.multiple or param.nargs == -1
        if value is None:  # Typer's rule for a missing value, before any conversion
            return () if multiple else None
        if not multiple and type(value) is param.type_descriptor.annotation \
                and _plain(param):
            return value
        if self._typer is None:
            from typer._coercion import build_runtime_param

            self._typer = build_runtime_param(param.type_descriptor)
        return self._typer.coerce(value, param=param, ctx=ctx)


def _plain(param) -> bool:
    """Whether ``param`` converts a plain value (no parser, bounds, clamping or file)."""
    descriptor = getattr(param, "type_descriptor", None)
    if descriptor is None or descriptor.annotation not in _PLAIN:
        return False
    info = descriptor.parameter_info
    return all(getattr(info, name, None) in (None, False)
               for name in ("parser", "min", "max", "clamp", "click_type"))


def install(params) -> None:
    """Give each parameter of ``params`` the as-is conversion (Typer 0.29's layer; a no-op on
    Typers without ``_runtime_param``)."""
    for param in params:
        if getattr(param, "_runtime_param", False) is None \
                and getattr(param, "type_descriptor", None) is not None:
            param._runtime_param = _AsIs(param)


_classes: dict[str, type] = {}


def command_class() -> type:
    """Typer's command class whose plain parameters convert as-is values without pydantic."""
    if "command" not in _classes:
        from typer.core import TyperCommand

        class Command(TyperCommand):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                install(self.params)

            def get_help_option(self, ctx):
                option = super().get_help_option(ctx)
                if option is not None:
                    install([option])  # unset: None, returned without conversion
                return option

        _classes["command"] = Command
    return _classes["command"]
