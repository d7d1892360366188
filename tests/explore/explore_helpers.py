"""Helpers of the explorer tests: the small sensor, a JSON client, the layout comparison."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path

import pytest

#: Sensor options of every explorer test (small, so the engine builds in a second or two).
SENSOR_ARGS = ["--beams", "21", "--max-range", "6"]

#: Seconds before a request to the test server counts as hung. A guard, not a timing: on a
#: loaded machine (load 30+) a request that builds an engine or compiles kernels for the
#: first time has taken over a minute.
HANG_S = 900


def small_sensor():
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    return LikelihoodFieldSensor(n_beams=21, max_range_m=6.0)


class Client:
    """Minimal JSON client of a running explorer server."""

    def __init__(self, server):
        self.server = server
        self.base = server.url.rstrip("/")

    def request(self, method: str, path: str, body=None, *, content_type="application/json",
                headers=None):
        data = body if isinstance(body, bytes) or body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", content_type)
        for k, v in (headers or {}).items():
            req.add_header(k, v)
        try:
            with urllib.request.urlopen(req, timeout=HANG_S) as res:
                return res.status, res.headers, res.read()
        except urllib.error.HTTPError as exc:
            return exc.code, exc.headers, exc.read()

    def json(self, method: str, path: str, body=None, **kw):
        status, _, raw = self.request(method, path, body, **kw)
        return status, json.loads(raw)



def assert_same_layout_format(explored: Path, placed: Path) -> None:
    """The explorer's landmarks.yaml/.csv equal ``lmplace place``'s in format and content:
    same keys in the same order, same ids, positions and order numbers, gains and objective
    values equal to rounding (place takes them from the greedy step, the explorer from a
    trace); only ``placer`` differs."""
    import csv

    import numpy as np
    import yaml

    a = yaml.safe_load((explored / "landmarks.yaml").read_text())
    b = yaml.safe_load((placed / "landmarks.yaml").read_text())
    assert list(a) == list(b)
    assert (explored / "landmarks.yaml").read_text().splitlines()[0] == \
        (placed / "landmarks.yaml").read_text().splitlines()[0]
    for key in a:
        if key == "landmarks":
            continue
        if key == "placer":
            assert (a[key], b[key]) == ("explore", "greedy")
        elif isinstance(b[key], float):
            assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12)
        else:
            assert a[key] == b[key], key
    assert len(a["landmarks"]) == len(b["landmarks"])
    for ea, eb in zip(a["landmarks"], b["landmarks"], strict=True):
        assert list(ea) == list(eb)
        assert {k: ea[k] for k in ("id", "x", "y", "order")} == \
            {k: eb[k] for k in ("id", "x", "y", "order")}
        assert ea["gain"] == pytest.approx(eb["gain"], rel=1e-9, abs=1e-12)
    with (explored / "landmarks.csv").open() as fa, (placed / "landmarks.csv").open() as fb:
        ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
    assert ra[0] == rb[0]
    assert len(ra) == len(rb)
    for x, y in zip(ra[1:], rb[1:], strict=True):
        assert x[:4] == y[:4]
        assert np.isclose(float(x[4]), float(y[4]), rtol=1e-8)


#: Debian's Chromium, driven headless by Playwright (never `playwright install`: no network).
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def launch_chromium(playwright):
    """Chromium from Debian (``apt-get install chromium``, Makefile ``system-deps``)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
