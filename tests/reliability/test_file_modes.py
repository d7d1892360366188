"""Outputs honour the umask (docs/reliability.md, "Interrupts and processes"): 0644 under
umask 022, as a plain open() gives, not mkstemp's 0600."""

from __future__ import annotations

import os
import stat

import pytest
from reliability_helpers import run_cli

from lmplace._io import current_umask, write_text_atomic


@pytest.fixture
def umask():
    def set_to(mask):
        os.umask(mask)
    old = os.umask(0o022)
    yield set_to
    os.umask(old)


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_follow_the_umask(tmp_path, umask, mask, expected):
    umask(mask)
    assert current_umask() == mask
    assert _mode(write_text_atomic(tmp_path / "f.txt", "x")) == expected


def test_maps_make_and_place_outputs_are_0644_under_umask_022(capsys, tmp_path, umask):
    umask(0o022)
    status, _, err = run_cli(capsys, "maps", "make", "symmetric", "--out", tmp_path / "m")
    assert status == 0, err
    for name in ("map.yaml", "map.pgm"):
        assert _mode(tmp_path / "m" / name) == 0o644, name
    status, _, err = run_cli(capsys, "place", tmp_path / "m" / "map.yaml", "--out",
                             tmp_path / "p", "--count", "1", "--resolution", "1.0",
                             "--headings", "2", "--beams", "8")
    assert status == 0, err
    files = [p for p in (tmp_path / "p").iterdir() if p.is_file()]
    assert files and {p.name: _mode(p) for p in files} == {p.name: 0o644 for p in files}
