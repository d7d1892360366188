"""A Dask scheduler lost mid-study is one line and status 2, and the same command resumes
(docs/reliability.md, "Dask"). Loopback only: a scheduler and a worker on 127.0.0.1."""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from reliability_helpers import box_grid

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
#: With placers = ["none"] no layout is used, but the study still runs the greedy curve of
#: Fig. 2 in the main process: an epsilon no gain reaches stops it at the first pick (4/5 of
#: these runs' CPU before), and explicit counts keep the spec valid. The trials compared here
#: do not depend on it (the same results.csv rows with and without).
NO_CURVE = 'counts = [1]\nepsilon = 1e9\n'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]), "PYTHONUNBUFFERED": "1"}


def _wait_for(predicate, what, proc=None, limit_s=900):
    # waits on an observable event (a port answering, a journal line), bounded only to fail
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"{what}: the process ended first ({proc.returncode})")
        time.sleep(0.05)
    pytest.fail(f"{what} did not happen")


def _answers(port) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
        return True
    except OSError:
        return False


@pytest.fixture
def spec(tmp_path):
    map_yaml = write_ros_map(box_grid(30, 0.1), tmp_path / "maps" / "box.yaml")
    path = tmp_path / "s.toml"
    path.write_text(f'name = "dask-fault"\nseed = 1\n[[environments]]\nmap = "{map_yaml}"\n'
                    '[sensor]\nn_beams = 11\nmax_range_m = 4.0\n'
                    f'[placement]\nplacers = ["none"]\n{NO_CURVE}'
                    '[localization]\nparticles = 200\ntrajectories = 12\nsteps = 6\n'
                    'report_steps = [6]\n')
    return path


def _rows(folder):
    with (folder / "results.csv").open() as fh:
        return sorted(tuple(r.values()) for r in csv.DictReader(fh))


def test_a_lost_scheduler_is_one_line_exit_2_and_the_study_resumes(tmp_path, spec):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        scheduler = subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port",
                                      str(port), "--no-dashboard"], env=_env(),
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True)
        procs.append(scheduler)
        _wait_for(lambda: _answers(port), "the scheduler listening", scheduler)
        worker = subprocess.Popen([str(DASK), "worker", address, "--nthreads", "1",
                                   "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                  env=_env(), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, start_new_session=True)
        procs.append(worker)
        out = tmp_path / "out"
        run = subprocess.Popen([sys.executable, "-m", "lmplace", "-q", "study", "run", str(spec),
                                "--out", str(out), "--executor", "dask", "--address", address],
                               env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
        procs.append(run)
        journal = out / "trials.jsonl"
        _wait_for(lambda: journal.exists() and journal.read_text().count("\n") >= 1,
                  "a first finished trial", run)
        os.killpg(scheduler.pid, signal.SIGKILL)
        _, err = run.communicate(timeout=300)
        lines = [x for x in err.splitlines() if x.strip()]
        assert run.returncode == 2, err
        assert len(lines) == 1 and "Dask scheduler at" in lines[0] and "lost" in lines[0], err
        assert "Traceback" not in err and "WARNING" not in err
        done = journal.read_text().count("\n")
        assert 1 <= done < 12
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL) if p is not run else p.kill()
                except ProcessLookupError:
                    pass
                p.wait()
    # the resume and the reference are not about a process of their own: run in this one
    assert main(["-q", "study", "run", str(spec), "--out", str(out), "--executor",
                 "serial"]) == 0
    assert journal.read_text().count("\n") == 12
    reference = tmp_path / "reference"
    assert main(["-q", "study", "run", str(spec), "--out", str(reference), "--executor",
                 "serial"]) == 0
    assert _rows(out) == _rows(reference)


def test_dask_results_equal_serial_bit_for_bit(tmp_path):
    """30,000 particles: long enough that BLAS would split a dot product across threads in
    this process but not in dask's single-threaded workers (the ~1e-13 of the old estimate)."""
    spec = tmp_path / "big.toml"
    spec.write_text('name = "bits"\nseed = 1\n[[environments]]\nsynthetic = "symmetric"\n'
                    f'[sensor]\nn_beams = 11\nmax_range_m = 4.0\n[placement]\nplacers = ["none"]\n'
                    f'{NO_CURVE}[localization]\nparticles = 30000\ntrajectories = 1\nsteps = 3\n'
                    'report_steps = [3]\n')
    rows = {}
    for executor, extra in (("serial", []), ("dask", ["--workers", "1"])):
        proc = subprocess.run([sys.executable, "-m", "lmplace", "-q", "study", "run", str(spec),
                               "--out", str(tmp_path / executor), "--executor", executor,
                               *extra], env=_env(), capture_output=True, text=True,
                              timeout=900)
        assert proc.returncode == 0, proc.stderr
        with (tmp_path / executor / "results.csv").open() as fh:
            rows[executor] = sorted(tuple(v for k, v in r.items() if k != "seconds")
                                    for r in csv.DictReader(fh))
    assert rows["serial"] == rows["dask"]  # every digit of error_m, heading error, n_eff
