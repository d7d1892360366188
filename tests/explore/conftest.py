"""Explorer fixtures: the synthetic ``symmetric`` map with a small sensor, one shared problem
(fresh explorer states on it per test), a server on 127.0.0.1 with an ephemeral port, and one
``lmplace place`` run to compare exported layouts with."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from explore_helpers import SENSOR_ARGS, Client, small_sensor

from lmplace.cli import main


@pytest.fixture(scope="session")
def symmetric_file(tmp_path_factory) -> Path:
    """``map.yaml`` of the synthetic symmetric environment (written by ``lmplace maps make``)."""
    out = tmp_path_factory.mktemp("symmetric")
    assert main(["maps", "make", "symmetric", "--out", str(out)]) == 0
    return out / "map.yaml"


@pytest.fixture(scope="session")
def symmetric_map(symmetric_file):
    from lmplace.maps import load_map

    return load_map(symmetric_file, working_resolution_m=0.5)


@pytest.fixture(scope="session")
def explorer_problem(symmetric_map, symmetric_file):
    """One explorer's placement problem (fast engine), shared; tests build fresh states."""
    from lmplace.explore import build_explorer

    state = build_explorer(symmetric_map, small_sensor(),
                           meta={"map": str(symmetric_file), "working_resolution_m": 0.5})
    return state.problem, state.meta


@pytest.fixture
def explorer(explorer_problem):
    """A fresh explorer state (empty layout) on the shared problem."""
    from lmplace.explore import ExplorerState

    problem, meta = explorer_problem
    return ExplorerState(problem, meta=meta)


@pytest.fixture
def server(explorer, tmp_path):
    """A server on 127.0.0.1, ephemeral port, serving ``explorer``; exports into tmp/export."""
    from lmplace.explore import make_server

    srv = make_server(explorer, tmp_path / "export", port=0)
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        yield srv
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(10)


@pytest.fixture
def client(server) -> Client:
    return Client(server)


@pytest.fixture(scope="session")
def place_output(symmetric_file, tmp_path_factory) -> Path:
    """``lmplace place --count 2`` on the symmetric map with the tests' sensor."""
    out = tmp_path_factory.mktemp("place")
    assert main(["place", str(symmetric_file), "--count", "2", "--out", str(out),
                 *SENSOR_ARGS]) == 0
    return out
