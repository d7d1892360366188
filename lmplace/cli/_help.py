"""Typer's help page without the imports it does not need: two rich modules and pydantic.

``typer.rich_utils`` (imported the first time a help page or a usage error is drawn) imports
``rich.markdown`` (which imports markdown-it, ~60 ms) and ``rich.traceback`` (rich.pretty and
attrs, ~40 ms) at module level. lmplace's help uses Typer's ``"rich"`` markup mode, which never
builds a ``Markdown``, and pretty exceptions are off, so no ``Traceback`` is built either:
:func:`load_rich_utils` imports ``typer.rich_utils`` with both names bound to stand-ins that
import the real class on first use, so the help page is the same text, drawn ~0.1 s sooner
(docs/design.md, section 7, start-up).

Typer converts every option value through a pydantic ``TypeAdapter`` (imported on first use,
~0.15 s), except a bool flag's bool. A group's help flag that is not given has the value
``None``, so ``lmplace place -h`` imported pydantic to convert the root's unused ``--help``;
:func:`group_class` gives that flag the default ``False``.
"""

from __future__ import annotations

import importlib
import sys
import types

#: The module and class name of each stand-in.
_DEFERRED = {"rich.markdown": "Markdown", "rich.traceback": "Traceback"}


class _DeferredClass(type):
    """Metaclass of a stand-in: attribute reads (``Traceback.from_exception``) go to the real
    class, imported then."""

    def __getattr__(cls, attr: str):
        return getattr(cls._lmplace_real(), attr)


def _stand_in(module: str, name: str) -> type:
    """A class named ``name`` whose instances and attributes are ``module.name``'s."""

    def real() -> type:
        return getattr(importlib.import_module(module), name)

    def new(cls, *args, **kwargs):
        return real()(*args, **kwargs)

    return _DeferredClass(name, (), {"__new__": new, "__module__": module,
                                     "_lmplace_real": staticmethod(real)})


def load_rich_utils() -> None:
    """Import ``typer.rich_utils`` with ``rich.markdown`` and ``rich.traceback`` deferred.

    A no-op when it is imported already, or when either rich module is (then there is
    nothing to save). The stand-in modules are in ``sys.modules`` only during the import, so
    any later ``import rich.markdown`` loads the real module.
    """
    if "typer.rich_utils" in sys.modules or any(m in sys.modules for m in _DEFERRED):
        return
    import rich

    stand_ins = {}
    for module, name in _DEFERRED.items():
        stand_in = types.ModuleType(module)
        setattr(stand_in, name, _stand_in(module, name))
        stand_ins[module] = stand_in
    sys.modules.update(stand_ins)
    try:
        importlib.import_module("typer.rich_utils")
    finally:
        for module, stand_in in stand_ins.items():
            if sys.modules.get(module) is stand_in:
                del sys.modules[module]
            short = module.rpartition(".")[2]
            if getattr(rich, short, None) is stand_in:
                delattr(rich, short)


def group_class() -> type:
    """The click group class of the root app and its groups (``maps``, ``study``): Typer's,
    with a help flag that defaults to ``False`` (a bool, which Typer passes through without
    pydantic)."""
    from typer.core import TyperGroup

    class Group(TyperGroup):
        def get_help_option(self, ctx):
            option = super().get_help_option(ctx)
            if option is not None and option.default is None:
                option.default = False
            return option

    return Group


def hide_flag_types() -> None:
    """Help lists on/off flags (``--resume``) without a ``<bool>`` type, which reads as if the
    flag took a value: typer's rich help shows every option's type, flags included. Called
    by the root app's builder (every page) and by :mod:`lmplace.cli._common`."""
    from typer.core import TyperOption

    shown = TyperOption.display_type_rich
    if getattr(shown, "_lmplace_flags_hidden", False):
        return

    def display_type_rich(self, ctx):
        if getattr(self, "is_flag", False) and not getattr(self, "count", False):
            return None
        return shown(self, ctx)

    display_type_rich._lmplace_flags_hidden = True
    TyperOption.display_type_rich = display_type_rich
