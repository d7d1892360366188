"""One path rule for output names derived from inputs (docs/reliability.md, "Output names").

A map named ``...yaml`` has the stem ``..``; ``..yaml`` has ``.``: neither may write into the
parent of ``--out`` or beside ``summary.csv``.
"""

from __future__ import annotations

import shutil

import pytest
from hypothesis import given
from hypothesis import strategies as st
from reliability_helpers import run_cli

from lmplace._io import safe_file_name
from lmplace.errors import InputError
from lmplace.placement.place import map_folder_names


@given(st.text(max_size=300))
def test_safe_file_name_is_one_plain_component(name):
    safe = safe_file_name(name)
    assert safe not in ("", ".", "..")
    assert "/" not in safe and "\x00" not in safe and not safe.startswith((".", "-"))
    assert len(safe) <= 100
    assert safe_file_name(safe) == safe


def test_dot_stems_stay_inside_out(tmp_path):
    names = map_folder_names([tmp_path / "...yaml", tmp_path / "..yaml", tmp_path / "a.yaml"])
    assert all(n not in (".", "..") and "/" not in n for n in names)
    assert len(set(names)) == 3
    for name in names:
        assert (tmp_path / "out" / name).resolve().parent == (tmp_path / "out").resolve()


def test_collisions_after_reduction_and_reserved_names_are_refused(tmp_path):
    with pytest.raises(InputError, match="same output name 'a_b'"):
        map_folder_names([tmp_path / "a b.yaml", tmp_path / "a_b.yaml"])
    with pytest.raises(InputError, match="reserved"):
        map_folder_names([tmp_path / "summary.csv.yaml", tmp_path / "x.yaml"])
    # identical stems keep the documented disambiguation
    assert map_folder_names([tmp_path / "a" / "f.yaml", tmp_path / "b" / "f.yaml"]) == \
        ["a-f", "b-f"]


def test_place_with_a_dot_dot_map_writes_nothing_outside_out(capsys, tmp_path, box_map):
    maps = tmp_path / "maps"
    maps.mkdir()
    for stem in ("..", "."):
        text = box_map.read_text().replace("image: map.pgm", f"image: {box_map.parent}/map.pgm")
        (maps / f"{stem}.yaml").write_text(text)
    shutil.copy(box_map, maps / "ok.yaml")
    shutil.copy(box_map.parent / "map.pgm", maps / "map.pgm")
    out = tmp_path / "run" / "out"
    status, _, err = run_cli(capsys, "place", maps / "...yaml", maps / "..yaml", maps / "ok.yaml",
                             "--out", out, "--count", "1", "--resolution", "0.5",
                             "--headings", "2", "--beams", "8")
    assert status == 0, err
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["out"]
    top = sorted(p.name for p in out.iterdir())
    assert "landmarks.yaml" not in top and "checkpoint.json" not in top
    assert len([p for p in out.iterdir() if p.is_dir()]) == 3


def test_study_environment_names_from_stems_are_reduced(tmp_path, box_map):
    from lmplace.study.spec import load_spec

    odd = box_map.parent / "...yaml"
    odd.write_text(box_map.read_text())
    spec = tmp_path / "s.toml"
    spec.write_text(f'[[environments]]\nmap = "{odd}"\n')
    env = load_spec(spec).environments[0]
    assert env.name not in (".", "..") and "/" not in env.name
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[[environments]]\nmap = "{odd}"\nname = ".."\n')
    with pytest.raises(InputError, match="plain name"):
        load_spec(bad)
