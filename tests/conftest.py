"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def sensors_made(monkeypatch) -> list[dict]:
    """The options of every sensor the plugin registry builds in the test, in order (a spy
    on ``get_registry().create``: the real sensors are still built)."""
    from lmplace.registry import get_registry

    made: list[dict] = []
    real_create = get_registry().create

    def spy(kind, name, *args, **options):
        if kind == "sensor":
            made.append(options)
        return real_create(kind, name, *args, **options)

    monkeypatch.setattr(get_registry(), "create", spy)
    return made


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the project, or skip the test."""
    if not (SHARED_DATA / "maps").is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA} (see ../shared/data/README.md)")
    return SHARED_DATA


def pytest_collection_modifyitems(config, items):
    """Tests that share a module- or class-scoped fixture go to one xdist worker
    (``xdist_group``, honoured by ``make test``'s ``--dist loadgroup``), so that fixture (a
    placement run, a dask cluster, a problem with the reference engine) is built once rather
    than once per worker; every other test is spread freely."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        for name in info.names_closure:
            defs = info.name2fixturedefs.get(name)
            if defs and defs[-1].scope in ("module", "class"):
                item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
                break
