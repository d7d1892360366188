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


def executor_probe(item: tuple[int, int]) -> list[float]:
    """A seeded trial for executor contract tests: ``(seed, n) -> n random numbers``.

    Module-level so every executor (process pools, Dask workers) can import it.
    """
    import numpy as np

    seed, n = item
    return np.random.default_rng(seed).standard_normal(n).tolist()


def check_executor(executor, n_items: int = 6) -> None:
    """Contract test: ``executor.map_unordered`` runs every item once and returns the same
    results as a plain loop, whatever the completion order."""
    items = [(1000 + i, 3 + i) for i in range(n_items)]
    expected = [executor_probe(item) for item in items]
    got: dict[int, list[float]] = {}
    for index, result in executor.map_unordered(executor_probe, items):
        assert index not in got, f"item {index} returned twice"
        got[index] = result
    assert sorted(got) == list(range(n_items)), "every item must be run exactly once"
    assert [got[i] for i in range(n_items)] == expected
