"""Pytest plugin for lmplace and for plugin authors (entry point ``pytest11``).

Fixtures
--------
lmplace_registry
    The process registry; plugins registered through :func:`register_plugin` during a test are
    removed afterwards.
"""

from __future__ import annotations

import pytest

from lmplace.registry import get_registry


@pytest.fixture
def lmplace_registry():
    """The registry, with runtime-registered plugins removed after the test."""
    registry = get_registry()
    before = {registry.pm.get_name(p) for p in registry.pm.get_plugins()}
    yield registry
    for plugin in list(registry.pm.get_plugins()):
        name = registry.pm.get_name(plugin)
        if name not in before:
            registry.remove_plugin(name)
