"""Lazy re-exports for package ``__init__`` modules (PEP 562).

A package lists its public names by submodule; a name's submodule is imported on first access,
so importing the package (as the plugin loader does at every start-up, ``lmplace -h``) does
not import numba, scipy or matplotlib. Each ``__init__`` also imports the same names under
``if TYPE_CHECKING:``, so type checkers and the layering test (tests/test_layers.py) see the
edges (docs/design.md, section 6).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, Iterable[str]],
                 namespace: dict[str, Any]) -> tuple[Callable[[str], Any], Callable[[], list]]:
    """``(__getattr__, __dir__)`` for ``package``, whose public names live in submodules.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : mapping of str to iterable of str
        Submodule (absolute name) to the names it defines that the package re-exports.
    namespace : dict
        The package's ``globals()``: a name, once imported, is stored there, so later
        accesses are ordinary attribute reads.
    """
    where = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *where})

    return __getattr__, __dir__
