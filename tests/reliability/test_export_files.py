"""Exports hold only finite numbers and are valid JSON for a strict parser; hostile mount
fields and sheet arguments are one line (docs/reliability.md, "Exports")."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from reliability_helpers import one_error_line, run_cli

from lmplace.placement.exports import geojson, marker_array, write_geojson, write_marker_array
from lmplace.placement.mounts import MountPoint

ROOT = Path(__file__).resolve().parents[2]
FAST = ("--headings", "2", "--beams", "16")


def strict_json(path):
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    return json.loads(Path(path).read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def placed(tmp_path_factory):
    from lmplace.cli import main

    root = tmp_path_factory.mktemp("sheet")
    assert main(["maps", "make", "office", "--out", str(root / "m"), "-q"]) == 0
    assert main(["place", str(root / "m" / "map.yaml"), "--out", str(root / "p"),
                 "--count", "2", *FAST, "-q"]) == 0
    return root / "m" / "map.yaml", root / "p" / "landmarks.yaml"


def _edited(tmp_path, layout, **mount):
    doc = yaml.safe_load(layout.read_text())
    for key, value in mount.items():
        if value is None:
            doc["landmarks"][0]["mount"].pop(key)
        else:
            doc["landmarks"][0]["mount"][key] = value
    path = tmp_path / "edited.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_the_writers_write_strict_json_even_from_non_finite_values(tmp_path):
    m = MountPoint(3, 1.0, 2.0, 0.0, 1.0, 0.3, 0.25, 0.1, 12, math.nan, math.inf)
    write_geojson(geojson([m]), tmp_path / "l.geojson")
    write_marker_array(marker_array([m]), tmp_path / "m.json")
    props = strict_json(tmp_path / "l.geojson")["features"][0]["properties"]
    assert props["range_m"] == [None, None]
    strict_json(tmp_path / "m.json")


def test_a_real_layout_without_range_m_exports_valid_json(capsys, tmp_path, placed):
    map_yaml, layout = placed
    edited = _edited(tmp_path, layout, range_m=None)
    status, _, err = run_cli(capsys, "sheet", edited, "--map", map_yaml, "--out",
                             tmp_path / "s", *FAST)
    assert status == 0, err
    strict_json(tmp_path / "s" / "markers.json")
    collection = strict_json(tmp_path / "s" / "landmarks.geojson")
    assert collection["features"][0]["properties"]["range_m"] == [None, None]


@pytest.mark.parametrize("field, value, match", [
    ("width_m", ".nan", r"mount\.width_m: expected metres"),
    ("height_m", ".inf", r"mount\.height_m: expected metres"),
    ("stripe_height_m", "-.inf", r"mount\.stripe_height_m: expected metres"),
    ("width_m", "1.0e+6", r"mount\.width_m: expected metres in \(0, 100\]"),
    ("beams", "1.0e+300", r"mount\.beams: expected a whole number in 0\.\.2147483647"),
    ("beams", "-3", r"mount\.beams"),
    ("range_m", "[.nan, 3.0]", r"mount\.range_m: expected metres >= 0"),
    ("x", "1.0e+300", r"more than 10 m from its landmark"),
])
def test_hostile_mount_fields_are_one_line(capsys, tmp_path, placed, field, value, match):
    map_yaml, layout = placed
    text = layout.read_text()
    doc = yaml.safe_load(text)
    doc["landmarks"][0]["mount"][field] = "__V__"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc).replace("__V__", value).replace("'", ""))
    status, _, err = run_cli(capsys, "sheet", path, "--map", map_yaml, "--out",
                             tmp_path / "s", *FAST)
    line = one_error_line(err)
    assert status == 2 and re.search(match, line), line
    assert len(line) < 300  # no 300-digit number


def test_sheet_arguments(capsys, tmp_path, placed):
    map_yaml, layout = placed
    for target, words in ((layout.parent, "got a folder"), ("/dev/zero", "not a regular file")):
        status, _, err = run_cli(capsys, "sheet", target, "--map", map_yaml, "--out",
                                 tmp_path / "s")
        line = one_error_line(err)
        assert status == 2 and words in line and "not found" not in line, line
    for radius in ("nan", "-1", "inf"):
        status, _, err = run_cli(capsys, "sheet", layout, "--map", map_yaml, "--out",
                                 tmp_path / "s", "--mask-radius", radius)
        assert status == 2 and "--mask-radius" in one_error_line(err)


def test_extreme_but_valid_mounts_give_no_raw_warnings(tmp_path, placed):
    map_yaml, layout = placed
    edited = _edited(tmp_path, layout, width_m=100.0, height_m=100.0, stripe_height_m=100.0)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-W", "always", "-m", "lmplace", "sheet",
                           str(edited), "--map", str(map_yaml), "--out", str(tmp_path / "s"),
                           *FAST], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "Warning" not in proc.stderr, proc.stderr
    strict_json(tmp_path / "s" / "markers.json")
    strict_json(tmp_path / "s" / "landmarks.geojson")
