"""Sizes a file sets are estimated before they are allocated (docs/reliability.md, "Memory"):
AMCL's max_particles, a CARMEN log's scans (checked as each is read). Bags:
tests/reliability/test_bag_files.py."""

from __future__ import annotations

import tracemalloc

import pytest
from reliability_helpers import one_error_line, run_cli

from lmplace.errors import ResourceError
from lmplace.maps.carmen import read_carmen_log


def test_amcl_max_particles_is_checked_like_particles(capsys, tmp_path, box_map, monkeypatch):
    amcl = tmp_path / "amcl.yaml"
    amcl.write_text("min_particles: 500\nmax_particles: 100000000\n")
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "300")
    status, _, err = run_cli(capsys, "localize", box_map, "--out", tmp_path / "l",
                             "--amcl-params", amcl, "--trajectories", "1", "--steps", "2")
    line = one_error_line(err)
    assert status == 2 and "100,000,000 particles" in line and "max_particles" in line


def test_a_carmen_log_is_checked_as_it_is_read(tmp_path, monkeypatch):
    log = tmp_path / "big.log"
    beams = 2000
    line = f"FLASER {beams} {' '.join(['1.5'] * beams)} 0 0 0 0 0 0 1.0 host 1.0\n"
    with log.open("w") as fh:
        fh.writelines([line] * 300)  # 600,000 readings: about 58 MB at 96 bytes each
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "5")
    tracemalloc.start()
    with pytest.raises(ResourceError, match="scans so far"):
        read_carmen_log(log)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6  # refused long before 300 scans (the old check waited for 4096)
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "500")
    assert read_carmen_log(log).ranges.shape == (300, beams)
