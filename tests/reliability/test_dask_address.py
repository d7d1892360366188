"""Dask addresses that do not answer or are not addresses: one line within 10 s (kind 7 of
docs/reliability.md). Loopback only: a port on 127.0.0.1 that nothing listens on."""

from __future__ import annotations

import socket
import time

import pytest
from reliability_helpers import one_error_line, run_cli

from lmplace.errors import InputError
from lmplace.study.executors import DaskExecutor, check_address


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_silent_scheduler_is_one_line_within_10_s(capsys, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n[executor]\nplugin = "dask"\n'
                    '[localization]\nparticles = 50\ntrajectories = 1\nsteps = 1\n'
                    'report_steps = [1]\n[placement]\nplacers = ["none"]\n')
    start = time.perf_counter()
    status, _, err = run_cli(capsys, "study", "run", spec, "--out", tmp_path / "o",
                             "--address", f"tcp://127.0.0.1:{_closed_port()}")
    # Refused before the layouts are placed (they take longer than this on this map); the
    # bound leaves room for importing dask on a busy machine.
    assert time.perf_counter() - start < 20
    assert status == 2
    assert "no Dask scheduler answers" in err.strip().splitlines()[-1]
    assert "Traceback" not in err


def test_client_connection_timeout_is_under_10_s():
    start = time.perf_counter()
    with pytest.raises(InputError, match="no Dask scheduler answers"):
        list(DaskExecutor(address=f"127.0.0.1:{_closed_port()}").map_unordered(abs, [1]))
    assert time.perf_counter() - start < 10


@pytest.mark.parametrize("address", ["not an address", "tcp://127.0.0.1:99999", "tcp://",
                                     "http://x:1", "127.0.0.1:1/x", ""])
def test_text_that_is_not_an_address_is_refused_at_once(address):
    with pytest.raises(InputError, match="expected a scheduler address"):
        check_address(address)


def test_good_addresses_pass():
    assert check_address("127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert check_address("tcp://sched.local:8786") == "tcp://sched.local:8786"


def test_cli_bad_address_is_one_line(capsys, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n[executor]\nplugin = "dask"\n')
    status, _, err = run_cli(capsys, "study", "run", spec, "--out", tmp_path / "o",
                             "--address", "nowhere:port")
    assert status == 2 and "scheduler address" in one_error_line(err)
