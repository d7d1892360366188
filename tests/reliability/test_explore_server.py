"""The explorer's HTTP layer under hostile clients (docs/reliability.md, "The explorer
server"): deep JSON is a 400, a client that disconnects or idles is dropped quietly, an export
the folder refuses is a 4xx, and SIGINT/SIGTERM end the server with status 130. Loopback
only."""

from __future__ import annotations

import http.client
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from reliability_helpers import box_grid

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def explorer_problem():
    from lmplace.explore import build_explorer
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    state = build_explorer(OccupancyGridMap(box_grid(20, 0.1), 0.5),
                           LikelihoodFieldSensor(n_beams=8, max_range_m=3.0), n_theta=2)
    return state.problem, state.meta


class Served:
    """A server on 127.0.0.1 with an event per finished connection."""

    def __init__(self, explorer_problem, out_dir, **options):
        from lmplace.explore import ExplorerState, make_server

        problem, meta = explorer_problem
        self.server = make_server(ExplorerState(problem, meta=meta), out_dir, port=0, **options)
        self.finished = threading.Semaphore(0)
        original = self.server.shutdown_request

        def shutdown_request(request):
            original(request)
            self.finished.release()

        self.server.shutdown_request = shutdown_request
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever,
                                       kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def post(self, path, body: bytes, ctype="application/json"):
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=600)
        conn.request("POST", path, body=body, headers={"Content-Type": ctype})
        res = conn.getresponse()
        out = res.status, json.loads(res.read())
        conn.close()
        return out

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def served(explorer_problem, tmp_path):
    s = Served(explorer_problem, tmp_path / "export")
    yield s
    s.close()


def test_deeply_nested_and_huge_json_is_400(served, capfd):
    for body in (b"[" * 10_000, b"[" * 7000 + b"]" * 7000,
                 b'{"site": ' + b"[" * 40 + b"]" * 40 + b"}", b'{"site": ' + b"9" * 5000 + b"}"):
        status, doc = served.post("/api/landmarks", body)
        assert status == 400 and "\n" not in doc["error"], doc
    assert "Traceback" not in capfd.readouterr().err


def test_disconnecting_clients_are_dropped_quietly(served, capfd):
    for partial in (b"POST /api/landmarks HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n"
                    b"Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{",
                    b"GET /api/sta"):
        sock = socket.create_connection(("127.0.0.1", served.port))
        sock.sendall(partial.replace(b"%d", str(served.port).encode()))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.close()  # a reset, mid-request
        assert served.finished.acquire(timeout=600)
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception occurred" not in err, err


def test_an_idle_connection_is_closed_by_the_server(explorer_problem, tmp_path):
    s = Served(explorer_problem, tmp_path / "e", connection_timeout_s=0.3)
    try:
        sock = socket.create_connection(("127.0.0.1", s.port))
        sock.settimeout(60)
        assert sock.recv(1024) == b""  # the server closed it; the client sent nothing
        sock.close()
        assert s.finished.acquire(timeout=600)
    finally:
        s.close()


def test_an_export_the_folder_refuses_is_a_4xx(explorer_problem, tmp_path):
    if os.geteuid() == 0:
        folder = Path("/sys/kernel")  # read-only for root too
    else:
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o555)
    s = Served(explorer_problem, folder)
    try:
        status, doc = s.post("/api/export", b"")
        assert status == 403 and "cannot write into the export folder" in doc["error"], doc
    finally:
        s.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_end_the_server_with_130(tmp_path, sig):
    from lmplace.maps.ros import write_ros_map

    map_yaml = write_ros_map(box_grid(20, 0.1), tmp_path / "m" / "map.yaml")
    env = {**os.environ, "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lmplace", "explore", str(map_yaml), "--port", "0", "--out",
         str(tmp_path / "out"), "--beams", "8", "--headings", "2", "--max-range", "3"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("explorer at http://127.0.0.1:"), line + proc.stderr.read()
        proc.send_signal(sig)
        assert proc.wait(60) == 130
        err = [x for x in proc.stderr.read().splitlines() if x.strip()]
        assert len(err) == 1 and "stopped" in err[0], err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
