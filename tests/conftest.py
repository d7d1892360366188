"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

import resource
import time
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


# --cpu-durations=N: the N tests that cost the most CPU seconds (this process's threads, numba's
# included, plus the children it waited for: subprocess CLI runs, spawned pool workers). Unlike
# --durations' wall seconds this ranking holds on a busy shared machine. Each xdist worker
# measures its own tests and sends the figure in the report's user_properties.
CPU_KEY = "cpu_s"


def pytest_addoption(parser):
    parser.addoption("--cpu-durations", type=int, default=None, metavar="N",
                     help="list the N tests with the most CPU seconds (0: all)")


def _cpu_s() -> float:
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    start = _cpu_s()
    yield
    if item.config.getoption("cpu_durations") is not None:
        item.user_properties.append((CPU_KEY, _cpu_s() - start))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    start = _cpu_s()
    yield
    if item.config.getoption("cpu_durations") is not None:
        item.user_properties.append((CPU_KEY, _cpu_s() - start))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    start = _cpu_s()
    yield
    if item.config.getoption("cpu_durations") is not None:
        item.user_properties.append((CPU_KEY, _cpu_s() - start))


def pytest_runtest_logreport(report):
    if report.when == "teardown":
        cpu = sum(v for k, v in report.user_properties if k == CPU_KEY)
        if cpu:
            _CPU_BY_TEST[report.nodeid] = cpu


_CPU_BY_TEST: dict[str, float] = {}


def pytest_terminal_summary(terminalreporter, config):
    n = config.getoption("cpu_durations")
    if n is None or not _CPU_BY_TEST:
        return
    ranked = sorted(_CPU_BY_TEST.items(), key=lambda kv: -kv[1])
    total = sum(_CPU_BY_TEST.values())
    terminalreporter.write_sep("=", f"CPU seconds per test (total {total:.1f})")
    for nodeid, cpu in ranked[:n] if n else ranked:
        terminalreporter.write_line(f"{cpu:8.2f}s  {nodeid}")
