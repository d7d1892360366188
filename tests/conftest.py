"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

import os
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


# Numba's kernels are compiled on first use and kept in __pycache__ (cache=True). In a fresh
# clone's parallel run both xdist workers would compile the same kernels at the same time (each
# starts on the same areas): about 130 CPU s each, the same wall seconds twice over. So before its
# tests each of two workers compiles one share on the tiny fixtures of lmplace.testing (the
# argument types the suite's common paths use) and later loads the other's from the cache:
# gw0 the fast engine's build, then the greedy's sessions; gw1 the filter step and, once gw0 has
# built the tiny problem (a file in the run's base temporary folder: an event, not a delay),
# the reflector's and the min-u greedy's; then both the rest of the engine's contract check.
# With a warm cache a share costs imports and cache loads (about 2 CPU s).
# LMPLACE_TEST_WARMUP=0 turns it off; -n 0 and other worker counts skip it.
WARMUP_TIMEOUT_S = 900  # a hang guard only: gw1 goes on with its tests if gw0 never builds


def _warmup_share(index: int, built: Path) -> None:
    import numpy as np

    from lmplace import testing
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.registry import get_registry

    def check(check_id: str) -> None:
        kind, name = check_id.split(":")
        (plugin_check,) = testing.plugin_checks((kind,), names=(name,))
        plugin_check()

    if index == 0:
        testing._tiny()  # the fast engine's build (screening) kernels
        built.touch()
        check("placer:greedy")  # candidate values, bounds and commits
        check("engine:fast")
        return
    # gw1: nothing here builds a problem of the fast engine before gw0 has
    registry = get_registry()
    tiny_map = OccupancyGridMap(testing.make_tiny_grid(), 0.5)
    sensor = registry.create("sensor", "likelihood-field", fov_deg=180.0, n_beams=19,
                             max_range_m=6.0)
    localizer = registry.create("localizer", "mcl", tiny_map, sensor, np.zeros(0, np.int64))
    testing.check_localizer(localizer, tiny_map, sensor)
    deadline = time.monotonic() + WARMUP_TIMEOUT_S
    while not built.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    # the reflector's check builds with the fast engine's screening too: after gw0 has
    testing.check_sensor_model(registry.create("sensor", "reflector"), tiny_map)
    check("placer:min-u")  # the min-u keys
    check("engine:fast")  # removals and the rest of the sessions, whichever worker is first


def pytest_sessionstart(session):
    workerinput = getattr(session.config, "workerinput", None)
    if (workerinput is None or int(workerinput.get("workercount", 0)) != 2
            or os.environ.get("LMPLACE_TEST_WARMUP", "1") == "0"):
        return
    basetemp = session.config.option.basetemp
    if not basetemp:
        return
    folder = Path(basetemp).parent  # the controller's base folder, one per run
    index = int(str(workerinput["workerid"]).removeprefix("gw"))
    try:
        _warmup_share(index, folder / "numba-warmup-built")
    except (Exception, pytest.skip.Exception):
        pass  # only a warm-up: the tests of what failed here report it
    finally:
        if index == 0:
            (folder / "numba-warmup-built").touch()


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
