"""``lmplace explore`` from the command line: help, bad input (exit 2, one line), and a real
server process on an ephemeral port that answers and stops cleanly on Ctrl-C."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import urllib.request

import pytest
from explore_helpers import HANG_S, SENSOR_ARGS

from lmplace.cli import main


def test_help_lists_the_options(capsys):
    assert main(["explore", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--landmarks", "--port", "--existing", "--out", "--objective", "--epsilon",
                   "--laser-resolution-deg", "--mount-height"):
        assert option in out


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, symmetric_file):
    assert main(["explore", str(tmp_path / "missing.yaml"), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.yaml" in err
    assert main(["explore", str(symmetric_file), "--port", "70000"]) == 2
    assert "port" in capsys.readouterr().err
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["explore", str(symmetric_file), "--port", str(port)]) == 2
        err = capsys.readouterr().err.strip()
        assert f"127.0.0.1:{port}" in err and "--port" in err and len(err.splitlines()) == 1
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n-50,-50\n")
    assert main(["explore", str(symmetric_file), "--port", "0", "--landmarks", str(bad),
                 *SENSOR_ARGS]) == 2
    assert "bad.csv" in capsys.readouterr().err
    both = tmp_path / "both.csv"
    both.write_text("x,y\n0.25,0.25\n")  # a corner site, as existing and as a starting pick
    assert main(["explore", str(symmetric_file), "--port", "0", "--landmarks", str(both),
                 "--existing", str(both), *SENSOR_ARGS]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "both.csv" in err[-1] and "existing landmark" in err[-1]


def test_serves_until_ctrl_c(symmetric_file, tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lmplace", "explore", str(symmetric_file), "--port", "0",
         "--out", str(tmp_path / "out"), *SENSOR_ARGS],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("explorer at http://127.0.0.1:"), line + proc.stderr.read()
        url = line.split()[2]
        with urllib.request.urlopen(url + "api/state", timeout=HANG_S) as res:
            state = json.loads(res.read())
        assert state["landmarks"] == [] and 0 < state["average"] <= 1
        req = urllib.request.Request(url + "api/export", data=b"", method="POST")
        with urllib.request.urlopen(req, timeout=HANG_S) as res:
            assert json.loads(res.read())["files"][0] == str(tmp_path / "out" / "landmarks.yaml")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 130
        assert "stopped" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_mount_options_reach_the_page_and_export(symmetric_map, explorer_problem):
    """``--laser-resolution-deg`` and friends size the explorer's mounts as ``place``'s."""
    from lmplace.explore import ExplorerState
    from lmplace.placement.mounts import MountOptions, stripe_width_m

    problem, meta = explorer_problem
    options = MountOptions(angular_resolution_deg=0.5, detection_range_m=4.0)
    state = ExplorerState(problem, meta=meta, mount_options=options)
    site = int(problem.candidates.ids[5])
    width = state.mount(site)["mount"]["width_m"]
    assert width == pytest.approx(stripe_width_m(3, 4.0, math.radians(0.5)), rel=1e-5)
