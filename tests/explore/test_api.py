"""The explorer's HTTP API: routes, and bad requests answered with one line of JSON (never a
crash): unknown candidates, malformed JSON, huge bodies, wrong methods, unknown paths."""

from __future__ import annotations

import base64
import http.client
import json
import socket

import numpy as np
import pytest
from explore_helpers import HANG_S

from lmplace.explore.server import MAX_BODY_BYTES


def _one_line_error(raw: bytes) -> str:
    text = raw.decode()
    assert "\n" not in text.strip()
    doc = json.loads(text)
    assert list(doc) == ["error"] and doc["error"]
    return doc["error"]


def _raw(server, payload: bytes) -> bytes:
    """Send raw bytes, return the whole response (the server closes the connection)."""
    with socket.create_connection(("127.0.0.1", server.server_address[1]), timeout=HANG_S) as s:
        s.sendall(payload)
        chunks = []
        while True:
            part = s.recv(65536)
            if not part:
                break
            chunks.append(part)
    return b"".join(chunks)


def test_routes_add_remove_undo_suggest_export(client, explorer):
    status, mp = client.json("GET", "/api/map")
    assert status == 200 and mp["n_states"] == explorer.problem.uniqueness.n_states
    assert len(mp["candidates"]) == len(mp["candidate_cells"]) == explorer.problem.n_candidates
    _, s0 = client.json("GET", "/api/state")
    site = mp["candidates"][12]
    status, s1 = client.json("POST", "/api/landmarks", {"site": site})
    assert status == 200 and [lm["site"] for lm in s1["landmarks"]] == [site]
    assert s1["average"] == float(np.mean(explorer.session.u_n)) != s0["average"]
    un = np.frombuffer(base64.b64decode(s1["u_n"]), "<f8")
    assert np.array_equal(un, explorer.session.u_n)
    status, s2 = client.json("DELETE", f"/api/landmarks/{site}")
    assert status == 200 and s2["average"] == s0["average"] and s2["landmarks"] == []
    assert client.json("POST", "/api/undo")[1]["average"] == s1["average"]
    assert client.json("POST", "/api/redo")[1]["average"] == s0["average"]
    status, sug = client.json("POST", "/api/suggest")
    assert status == 200 and len(sug["candidates"]) == 5
    status, conf = client.json("GET", "/api/confusions?state=7")
    assert status == 200 and conf["state"] == 7
    status, exp = client.json("POST", "/api/export")
    assert status == 200 and exp["files"][0].endswith("landmarks.yaml")
    assert client.json("GET", "/api/version")[1]["version"] == explorer.version
    for path, ctype in (("/", "text/html"), ("/explore.js", "text/javascript"),
                        ("/explore.css", "text/css")):
        status, headers, body = client.request("GET", path)
        assert status == 200 and headers["Content-Type"].startswith(ctype) and body


@pytest.mark.parametrize(("method", "path", "body", "status", "match"), [
    ("POST", "/api/landmarks", {"site": -5}, 400, "not a candidate"),
    ("POST", "/api/landmarks", {"site": 10**15}, 400, "not a candidate"),
    ("POST", "/api/landmarks", {"site": "12"}, 400, "integer site id"),
    ("POST", "/api/landmarks", {"site": 1.5}, 400, "integer site id"),
    ("POST", "/api/landmarks", {"site": True}, 400, "integer site id"),
    ("POST", "/api/landmarks", {"where": 3}, 400, "key 'site'"),
    ("POST", "/api/landmarks", [1, 2], 400, "JSON object"),
    ("POST", "/api/landmarks", b'{"site": 12', 400, "malformed JSON"),
    ("POST", "/api/landmarks", b"\xff\xfe{}", 400, "malformed JSON"),
    ("POST", "/api/landmarks", None, 400, "key 'site'"),
    ("DELETE", "/api/landmarks/12", None, 400, "holds no landmark"),
    ("DELETE", "/api/landmarks/abc", None, 404, "no such path"),
    ("POST", "/api/undo", None, 400, "nothing to undo"),
    ("GET", "/api/confusions", None, 400, "state=<integer>"),
    ("GET", "/api/confusions?state=x", None, 400, "integer"),
    ("GET", "/api/confusions?state=-1", None, 400, "state index"),
    ("GET", "/api/confusions?state=99999999", None, 400, "state index"),
    ("GET", "/nothing/here", None, 404, "no such path"),
    ("GET", "/api/landmarks", None, 405, "not allowed"),
    ("PUT", "/api/state", None, 405, "not allowed"),
    ("PATCH", "/api/undo", None, 405, "not allowed"),
    ("DELETE", "/api/state", None, 405, "not allowed"),
    ("POST", "/", None, 405, "not allowed"),
])
def test_bad_requests_get_one_line_errors(client, method, path, body, status, match):
    got, headers, raw = client.request(method, path, body)
    assert got == status
    assert match in _one_line_error(raw)
    if status == 405:
        assert headers["Allow"]
    assert client.request("GET", "/api/state")[0] == 200  # still serving


def test_wrong_content_type_and_foreign_host(client):
    status, _, raw = client.request("POST", "/api/landmarks", b"site=3",
                                    content_type="application/x-www-form-urlencoded")
    assert status == 415 and "application/json" in _one_line_error(raw)
    status, _, raw = client.request("GET", "/api/state", headers={"Host": "evil.example:80"})
    assert status == 403 and "Host" in _one_line_error(raw)


def test_huge_bodies_are_refused_unread(server, client):
    port = server.server_address[1]
    # announced but never sent: the server answers 413 without waiting for the body
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=HANG_S)
    conn.putrequest("POST", "/api/landmarks")
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Content-Length", str(50 * 1024 * 1024))
    conn.endheaders()
    res = conn.getresponse()
    assert res.status == 413 and "larger than the limit" in _one_line_error(res.read())
    conn.close()
    # a real body just over the limit
    big = json.dumps({"site": 1, "pad": "x" * MAX_BODY_BYTES}).encode()
    status, _, raw = client.request("POST", "/api/landmarks", big)
    assert status == 413
    # chunked: refused (411), negative or bogus length: 400
    out = _raw(server, b"POST /api/landmarks HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n"
               b"Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
               b"5\r\n{}   \r\n0\r\n\r\n" % port)
    assert out.startswith(b"HTTP/1.1 411")
    out = _raw(server, b"POST /api/landmarks HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n"
               b"Content-Length: -4\r\n\r\n" % port)
    assert out.startswith(b"HTTP/1.1 400")
    assert client.request("GET", "/api/state")[0] == 200


def test_garbage_request_lines_do_not_crash_the_server(server, client):
    out = _raw(server, b"GET / HTTP/9z\r\nHost: x\r\n\r\n")
    assert out.split(b"\r\n", 1)[0].split()[1] == b"400"
    assert "version" in _one_line_error(out.split(b"\r\n\r\n", 1)[1])
    out = _raw(server, b"THIS IS NOT HTTP\r\n\r\n")
    assert out.split(b"\r\n", 1)[0].split()[1] == b"400"
    assert "Bad request" in _one_line_error(out.split(b"\r\n\r\n", 1)[1])
    out = _raw(server, b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n")
    assert out.split(b"\r\n", 1)[0].split()[1] == b"414"
    assert client.request("GET", "/api/state")[0] == 200


def test_busy_while_auto_runs(client, explorer):
    status, job = client.json("POST", "/api/auto")
    assert status == 202 and job["running"]
    status, raw = client.json("POST", "/api/landmarks",
                              {"site": int(explorer.problem.candidates.ids[3])})
    assert status == 409 and "Auto" in raw["error"]
    assert client.json("GET", "/api/auto")[0] == 200  # progress is always readable
    assert client.json("POST", "/api/auto/stop")[0] == 200
    explorer.wait_auto(120)
    status, job = client.json("GET", "/api/auto")
    assert not job["running"] and job["stopped_by"] == "user" and job["picks"] >= 1
    assert len(client.json("GET", "/api/state")[1]["landmarks"]) == job["picks"]


def test_mount_route(client, explorer):
    site = int(explorer.problem.candidates.ids[5])
    status, doc = client.json("GET", f"/api/mount?site={site}")
    assert status == 200 and doc["site"] == site and doc["mount"]["width_m"] > 0
    assert doc == explorer.mount(site)
    status, raw_doc = client.json("GET", "/api/mount?site=abc")
    assert status == 400 and "site" in raw_doc["error"]
