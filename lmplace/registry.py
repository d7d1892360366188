"""Plugin manager factory and the registry of implementations by kind and name.

The plugin manager is built on first use by :func:`get_registry`, never at import time:

1. add the hook specifications (:mod:`lmplace.hookspecs`);
2. block the entry-point names listed in ``LMPLACE_DISABLE_PLUGINS`` (comma separated);
3. load every module of the ``lmplace`` entry-point group (built-ins included);
4. ``check_pending()`` so a misspelt hook implementation fails loudly.

Each plugin's registration hooks are then called one plugin at a time with a ``register``
callable that knows the plugin's distribution, so a duplicate name is reported with both
distributions. ``register(name, factory, *, summary="", options=None)`` also records the
options the factory takes (:mod:`lmplace.options`); :meth:`Registry.check_options` validates a
dict of options for a (kind, name) before the factory is called (docs/design.md, section 5).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import pluggy

from lmplace import hookspecs
from lmplace.errors import DuplicatePluginError, LmplaceError, UnknownPluginError
from lmplace.options import OptionSet, declare

DISABLE_ENV = "LMPLACE_DISABLE_PLUGINS"
RUNTIME_DISTRIBUTION = "(registered at runtime)"


@dataclass(frozen=True)
class Entry:
    """One registered implementation."""

    kind: str
    name: str
    factory: Callable[..., Any]
    summary: str
    plugin: str
    distribution: str
    version: str
    #: What ``register(..., options=...)`` was given (see :func:`lmplace.options.declare`).
    declared_options: Any = field(default=None, repr=False, compare=False)

    @cached_property
    def options(self) -> OptionSet:
        """The keyword options the factory takes (resolved on first use: a signature may need
        an import)."""
        skip = len(hookspecs.HOST_ARGUMENTS.get(self.kind, ()))
        try:
            return declare(self.declared_options, self.factory, skip=skip)
        except (ImportError, AttributeError) as exc:
            raise LmplaceError(f"{self.label} of {self.distribution} (plugin {self.plugin}): "
                               f"cannot read its options from {self.declared_options!r} "
                               f"({exc})") from None

    @property
    def label(self) -> str:
        """``"sensor 'likelihood-field'"``, for messages."""
        return f"{self.kind} {self.name!r}"


def make_plugin_manager(*, load_entry_points: bool = True) -> pluggy.PluginManager:
    """Build a plugin manager with lmplace's hook specifications and installed plugins."""
    pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    pm.add_hookspecs(hookspecs)
    for name in _disabled_names():
        pm.set_blocked(name)
    if load_entry_points:
        pm.load_setuptools_entrypoints(hookspecs.PROJECT_NAME)
    pm.check_pending()
    return pm


def _disabled_names() -> list[str]:
    return [n.strip() for n in os.environ.get(DISABLE_ENV, "").split(",") if n.strip()]


class Registry:
    """Implementations by kind and name, gathered from a plugin manager.

    Tables are built lazily, one kind on its first use, and again whenever plugins are added
    or removed, so tests can register a plugin at runtime (:meth:`add_plugin`) and remove it
    afterwards (:meth:`remove_plugin`).
    """

    def __init__(self, pm: pluggy.PluginManager):
        self.pm = pm
        self._tables: dict[str, dict[str, Entry]] | None = None

    # -- plugins -------------------------------------------------------------------------
    def add_plugin(self, plugin: object, name: str | None = None) -> str:
        """Register a plugin object (a module or an instance with hook implementations)."""
        registered = self.pm.register(plugin, name=name)
        if registered is None:
            raise UnknownPluginError(f"plugin {name!r} is blocked by {DISABLE_ENV}")
        self.pm.check_pending()
        self._tables = None
        return registered

    def remove_plugin(self, name: str) -> None:
        """Unregister a plugin by the name it was registered under."""
        self.pm.unregister(name=name)
        self._tables = None

    # -- lookup --------------------------------------------------------------------------
    def names(self, kind: str) -> list[str]:
        """Sorted names registered for ``kind``."""
        return sorted(self._table(kind))

    def entries(self, kind: str | None = None) -> list[Entry]:
        """All entries, or those of one kind, sorted by kind then name."""
        kinds = [kind] if kind else list(hookspecs.KINDS)
        return [self._table(k)[n] for k in kinds for n in sorted(self._table(k))]

    def get(self, kind: str, name: str) -> Entry:
        """The entry registered as ``name`` for ``kind``.

        Raises
        ------
        UnknownPluginError
            With the known names (and a close one, "did you mean"), when none matches.
        """
        table = self._table(kind)
        try:
            return table[name]
        except KeyError:
            known = ", ".join(sorted(table)) or "none installed"
            close = difflib.get_close_matches(name, sorted(table), n=1, cutoff=0.6) \
                if isinstance(name, str) else []
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UnknownPluginError(f"unknown {kind} {name!r}{hint} (known: {known})") from None

    def create(self, kind: str, name: str, /, *args: Any, **options: Any) -> Any:
        """Call the factory registered as ``name`` for ``kind``."""
        return self.get(kind, name).factory(*args, **options)

    def options(self, kind: str, name: str) -> OptionSet:
        """The declared options of the plugin ``name`` of ``kind``."""
        return self.get(kind, name).options

    def check_options(self, kind: str, name: str, options: dict[str, Any], *, source=None,
                      prefix: str = "", labels: dict[str, str] | None = None) -> dict[str, Any]:
        """Validate keyword options for the plugin ``name`` of ``kind``; returns them.

        Raises
        ------
        UnknownPluginError
            When no plugin of that name is registered.
        lmplace.options.OptionError
            In one line: an unknown key (naming the key, the plugin, a close match and the
            known keys) or a value of the wrong type (naming the key and the expected type).
            ``source``, ``prefix`` and ``labels`` say where the options came from
            (:meth:`lmplace.options.OptionSet.check`).
        """
        entry = self.get(kind, name)
        return entry.options.check(options, owner=entry.label, source=source, prefix=prefix,
                                   labels=labels)

    def __iter__(self) -> Iterator[Entry]:
        return iter(self.entries())

    # -- building --------------------------------------------------------------------------
    def _table(self, kind: str) -> dict[str, Entry]:
        if kind not in hookspecs.KINDS:
            known = ", ".join(hookspecs.KINDS)
            raise UnknownPluginError(f"unknown plugin kind {kind!r} (known: {known})")
        if self._tables is None:
            self._tables = {}
        if kind not in self._tables:
            # One kind at a time: `lmplace -h` collects the commands only, so the factories
            # of the other kinds (and the libraries they import) stay unloaded.
            self._tables[kind] = self._collect(kind)
        return self._tables[kind]

    def _collect(self, kind: str) -> dict[str, Entry]:
        dists = {id(plugin): dist for plugin, dist in self.pm.list_plugin_distinfo()}
        table: dict[str, Entry] = {}
        caller = getattr(self.pm.hook, hookspecs.KINDS[kind])
        # pluggy calls the last registered first; reverse for registration order.
        for impl in reversed(caller.get_hookimpls()):
            plugin_name = self.pm.get_name(impl.plugin) or repr(impl.plugin)
            dist = dists.get(id(impl.plugin))
            dist_name = dist.project_name if dist is not None else RUNTIME_DISTRIBUTION
            version = dist.version if dist is not None else ""
            register = self._register_callable(table, kind, plugin_name, dist_name, version)
            kwargs = {"register": register} if "register" in impl.argnames else {}
            impl.function(**kwargs)
        return table

    @staticmethod
    def _register_callable(table: dict[str, Entry], kind: str, plugin: str,
                           distribution: str, version: str) -> Callable[..., None]:
        def register(name: str, factory: Callable[..., Any], *, summary: str = "",
                     options: Any = None) -> None:
            if not isinstance(name, str) or not name:
                raise ValueError(f"plugin {plugin!r} registered a {kind} with an empty name")
            if name in table:
                other = table[name]
                raise DuplicatePluginError(
                    f"{kind} {name!r} is registered twice: by {other.distribution} "
                    f"(plugin {other.plugin}) and by {distribution} (plugin {plugin})"
                )
            if not callable(factory):
                raise TypeError(f"plugin {plugin!r} registered {kind} {name!r} with a "
                                f"factory that is not callable: {factory!r}")
            if isinstance(options, list | tuple):
                declare(options, factory)  # a malformed list fails at registration
            table[name] = Entry(kind, name, factory, summary, plugin, distribution, version,
                                options)

        return register


_REGISTRY: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry, built on first call."""
    global _REGISTRY
    if _REGISTRY is None:
        _REGISTRY = Registry(make_plugin_manager())
    return _REGISTRY


def reset_registry() -> None:
    """Forget the process-wide registry (the next :func:`get_registry` rebuilds it)."""
    global _REGISTRY
    _REGISTRY = None
