"""``lmplace maps make`` and ``lmplace maps show``, including bad input through the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.maps import read_ros_map
from lmplace.maps.synthetic import make_environment


def test_make_writes_map(tmp_path, capsys):
    assert main(["maps", "make", "office", "--out", str(tmp_path / "o")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert read_ros_map(tmp_path / "o" / "map.yaml") == make_environment("office")
    assert (tmp_path / "o" / "map.pgm").is_file()


def test_make_unknown_kind(tmp_path, capsys):
    assert main(["maps", "make", "castle", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "castle" in err[0] and "symmetric, office, irregular, corridor" in err[0]


def test_show(tmp_path, capsys):
    main(["maps", "make", "symmetric", "--out", str(tmp_path)])
    capsys.readouterr()
    out = tmp_path / "fig" / "map.png"
    assert main(["maps", "show", str(tmp_path / "map.yaml"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "native: 610 x 240 cells at 0.05 m" in text
    assert "working: 61 x 24 cells at 0.5 m" in text
    assert "free working cells: 1146" in text
    assert "states at 4 headings: 4584" in text
    assert "occupied working cells (sites): 318" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_show_resolution_and_kind(tmp_path, capsys):
    main(["maps", "make", "corridor", "--out", str(tmp_path)])
    capsys.readouterr()
    assert main(["maps", "show", str(tmp_path / "map.yaml"), "--map-kind", "occupancy-grid",
                 "--resolution", "1.0", "--out", str(tmp_path / "m.png")]) == 0
    assert "working: 80 x 5 cells at 1 m" in capsys.readouterr().out


def _map(tmp_path, **fields):
    pixels = np.zeros((4, 5), np.uint8)
    (tmp_path / "img.pgm").write_bytes(b"P5\n5 4\n255\n" + pixels.tobytes())
    doc = {"image": "img.pgm", "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(fields)
    doc = {k: v for k, v in doc.items() if v is not None}
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _show_error(tmp_path, capsys, path, *args):
    capsys.readouterr()
    status = main(["maps", "show", str(path), "--out", str(tmp_path / "x.png"), *args])
    captured = capsys.readouterr()
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err + captured.out
    return lines[0]


def test_cli_missing_image_file(tmp_path, capsys):
    path = _map(tmp_path)
    (tmp_path / "img.pgm").unlink()
    line = _show_error(tmp_path, capsys, path)
    assert str(path) in line and "image" in line and "not found" in line


def test_cli_yaml_not_a_mapping(tmp_path, capsys):
    path = tmp_path / "m.yaml"
    path.write_text("42\n")
    line = _show_error(tmp_path, capsys, path)
    assert str(path) in line and "mapping" in line


def test_cli_missing_resolution(tmp_path, capsys):
    path = _map(tmp_path, resolution=None)
    line = _show_error(tmp_path, capsys, path)
    assert str(path) in line and "resolution" in line


def test_cli_negative_resolution(tmp_path, capsys):
    path = _map(tmp_path, resolution=-1)
    line = _show_error(tmp_path, capsys, path)
    assert str(path) in line and "resolution" in line and "> 0" in line


def test_cli_threshold_outside_unit_interval(tmp_path, capsys):
    path = _map(tmp_path, occupied_thresh=2)
    line = _show_error(tmp_path, capsys, path)
    assert str(path) in line and "occupied_thresh" in line


def test_cli_free_not_below_occupied(tmp_path, capsys):
    path = _map(tmp_path, free_thresh=0.9)
    line = _show_error(tmp_path, capsys, path)
    assert str(path) in line and "free_thresh" in line


def test_cli_image_not_an_image(tmp_path, capsys):
    path = _map(tmp_path, image="img.png")
    (tmp_path / "img.png").write_bytes(b"\x00\x01 nothing to see")
    line = _show_error(tmp_path, capsys, path)
    assert str(tmp_path / "img.png") in line and "image" in line


def test_cli_truncated_pgm(tmp_path, capsys):
    path = _map(tmp_path)
    image = tmp_path / "img.pgm"
    image.write_bytes(image.read_bytes()[:-1])
    line = _show_error(tmp_path, capsys, path)
    assert str(image) in line and "image" in line and "truncated" in line


def test_cli_unknown_map_kind(tmp_path, capsys):
    path = _map(tmp_path)
    line = _show_error(tmp_path, capsys, path, "--map-kind", "voxels")
    assert "map kind" in line and "voxels" in line and "occupancy-grid" in line


@pytest.mark.parametrize("value", ["0", "-0.5"])
def test_cli_bad_working_resolution(tmp_path, capsys, value):
    path = _map(tmp_path)
    line = _show_error(tmp_path, capsys, path, "--resolution", value)
    assert "working_resolution_m" in line
