"""Outputs honour the umask (docs/reliability.md, "Interrupts and processes"): 0644 under
umask 022, as a plain open() gives, not mkstemp's 0600."""

from __future__ import annotations

import os
import stat
from pathlib import Path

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


def test_sheet_and_explorer_exports_are_0644_under_umask_022(capsys, tmp_path, umask):
    """The installer sheet's files (``mount_mask.pgm`` among them, read by a map_server running
    as another user) and the explorer's Export honour the umask too."""
    umask(0o022)
    status, _, err = run_cli(capsys, "maps", "make", "symmetric", "--out", tmp_path / "m")
    assert status == 0, err
    args = ("--resolution", "1.0", "--headings", "2", "--beams", "8")
    status, _, err = run_cli(capsys, "place", tmp_path / "m" / "map.yaml", "--out",
                             tmp_path / "p", "--count", "1", *args)
    assert status == 0, err
    status, _, err = run_cli(capsys, "sheet", tmp_path / "p" / "landmarks.yaml", "--map",
                             tmp_path / "m" / "map.yaml", "--out", tmp_path / "s", "--beams", "8")
    assert status == 0, err
    files = [p for p in (tmp_path / "s").rglob("*") if p.is_file()]
    assert any(p.name == "mount_mask.pgm" for p in files)
    assert {str(p): _mode(p) for p in files} == {str(p): 0o644 for p in files}
    from lmplace.explore import build_explorer
    from lmplace.maps import load_map
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    state = build_explorer(load_map(tmp_path / "m" / "map.yaml", working_resolution_m=1.0),
                           LikelihoodFieldSensor(n_beams=8), n_theta=2)
    state.add(int(state.problem.candidates.ids[0]))
    written = state.export(tmp_path / "e")["files"]
    assert written and {f: _mode(Path(f)) for f in written} == {f: 0o644 for f in written}
