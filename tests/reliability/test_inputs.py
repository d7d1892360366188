"""Inputs that would exhaust memory or time, duplicate keys, and silently wrong maps.

Kinds 2, 9 and 10 of docs/reliability.md: each is refused (or warned about) in one line, and
the refusal comes before the large arrays exist (a tight memory limit proves it).
"""

from __future__ import annotations

import struct
import time
import warnings
import zlib

import numpy as np
import pytest
from reliability_helpers import box_grid, one_error_line, run_cli

from lmplace._io import MAX_YAML_ALIASES, load_yaml
from lmplace.errors import InputError, LmplaceWarning, ResourceError
from lmplace.maps.ros import read_image, read_ros_map, write_ros_map

BOMB = "\n".join([
    'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
    *(f"{c}: &{c} [{','.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi",
                                                                  strict=True)),
    "image: *i", "resolution: 0.05", "origin: [0, 0, 0]", ""])


def test_alias_bomb_is_refused_quickly_in_map_and_mask_yaml(capsys, tmp_path, box_map):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(BOMB)
    start = time.perf_counter()
    with pytest.raises(InputError, match="aliases"):
        read_ros_map(bomb)
    status, _, err = run_cli(capsys, "place", box_map, "--out", tmp_path / "p",
                             "--mask-forbidden", bomb)
    assert time.perf_counter() - start < 10
    assert status == 2 and "alias" in one_error_line(err)


def test_a_few_aliases_are_fine():
    doc = load_yaml("a: &x [1, 2]\n" + "".join(f"k{i}: *x\n" for i in range(MAX_YAML_ALIASES)))
    assert doc["k0"] == [1, 2]


def test_duplicate_keys_are_refused_naming_the_key_and_line(tmp_path, box_map):
    text = box_map.read_text().replace("resolution: 0.1", "resolution: 0.1\nresolution: 0.2")
    dup = box_map.parent / "dup.yaml"
    dup.write_text(text)
    with pytest.raises(InputError, match=r"dup.yaml: resolution: duplicate key at line \d"):
        read_ros_map(dup)
    layout = tmp_path / "landmarks.yaml"
    layout.write_text("landmarks:\n- {x: 1, y: 1, x: 2}\n")
    from lmplace.placement.landmarks import read_positions

    with pytest.raises(InputError, match="duplicate key"):
        read_positions(layout)


def test_devices_and_folders_are_refused_before_reading(tmp_path, box_map):
    yaml_text = box_map.read_text()
    for target in ("/dev/zero", str(tmp_path)):
        doc = tmp_path / "dev.yaml"
        doc.write_text(yaml_text.replace("image: map.pgm", f"image: {target}"))
        with pytest.raises(InputError) as info:
            read_ros_map(doc)
        assert "not found" not in str(info.value)
        with pytest.raises(InputError, match="folder|regular file"):
            read_ros_map(target)


def _png_header_claiming(width: int, height: int) -> bytes:
    """A grey PNG whose IHDR claims ``width x height`` (its data is one short row)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\x00" * 16)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("kind", ["png", "pgm"])
def test_huge_image_is_refused_from_its_header(tmp_path, monkeypatch, kind):
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "300")
    path = tmp_path / f"big.{kind}"
    if kind == "png":
        path.write_bytes(_png_header_claiming(12_000, 12_000))
    else:
        path.write_bytes(b"P5\n12000 12000\n255\n" + b"\0" * 100)
    with pytest.raises(ResourceError, match=r"12000x12000 image .* needs about"):
        read_image(path)


def test_decompression_bomb_is_one_resource_error(tmp_path):
    path = tmp_path / "bomb.png"
    path.write_bytes(_png_header_claiming(30_000, 30_000))  # 900 M pixels
    with pytest.raises(ResourceError, match="decompression-bomb|needs about"):
        read_image(path)


def test_map_larger_than_the_memory_limit_is_refused_before_the_model_is_built(
        capsys, tmp_path):
    grid = box_grid(600, 0.05)
    path = write_ros_map(grid, tmp_path / "m" / "map.yaml")
    status, _, err = run_cli(capsys, "uniqueness", path, "--out", tmp_path / "u",
                             "--resolution", "0.05", "--memory-limit-mb", "20")
    line = one_error_line(err)
    assert status == 2 and "needs about" in line and "memory limit 20.0 MB" in line


def test_headings_and_particles_beyond_the_budget_are_refused_with_the_estimate(
        capsys, tmp_path, box_map, monkeypatch):
    status, _, err = run_cli(capsys, "uniqueness", box_map, "--out", tmp_path / "u",
                             "--headings", "2000", "--memory-limit-mb", "50")
    assert status == 2 and "states" in one_error_line(err) and "--headings" in err
    monkeypatch.setenv("LMPLACE_MEMORY_LIMIT_MB", "50")
    status, _, err = run_cli(capsys, "localize", box_map, "--out", tmp_path / "l",
                             "--particles", "5000000")
    line = one_error_line(err)
    assert status == 2 and "5,000,000 particles" in line and "fewer particles" in line


def test_mis_thresholded_map_warns_naming_the_thresholds(tmp_path):
    grid = box_grid(60, 0.1)
    path = write_ros_map(grid, tmp_path / "m" / "map.yaml")
    pixels = np.full((60, 60), 254, np.uint8)
    pixels[0, :] = pixels[-1, :] = pixels[:, 0] = pixels[:, -1] = 120  # grey walls
    (tmp_path / "m" / "map.pgm").write_bytes(b"P5\n60 60\n255\n" + pixels.tobytes())
    with pytest.warns(LmplaceWarning, match=r"mis-thresholded.*occupied_thresh \(0.65\)"):
        read_ros_map(path)
    write_ros_map(grid, path)  # a proper trinary map: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", LmplaceWarning)
        read_ros_map(path)


def test_warning_reaches_the_cli_as_one_line(capsys, tmp_path):
    grid = box_grid(60, 0.1)
    path = write_ros_map(grid, tmp_path / "m" / "map.yaml")
    pixels = np.full((60, 60), 254, np.uint8)
    pixels[0, :] = pixels[-1, :] = pixels[:, 0] = pixels[:, -1] = 120
    (tmp_path / "m" / "map.pgm").write_bytes(b"P5\n60 60\n255\n" + pixels.tobytes())
    status, _, err = run_cli(capsys, "maps", "show", path, "--out", tmp_path / "x.png")
    assert status == 0
    assert err.strip().startswith("warning: ") and err.strip().count("\n") == 0


def test_negative_log_ranges_are_warned_and_read_as_no_return(tmp_path):
    from lmplace.maps.carmen import read_carmen_log

    log = tmp_path / "l.log"
    log.write_text("FLASER 3 1.0 -2.0 3.0 0 0 0 0 0 0 1.0 host 1.0\n"
                   "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 2.0 host 2.0\n")
    with pytest.warns(LmplaceWarning, match="1 negative range"):
        parsed = read_carmen_log(log)
    assert np.isinf(parsed.ranges[0, 1])


def test_absurd_numbers_in_an_image_header_are_one_line(tmp_path):
    path = tmp_path / "x.pgm"
    path.write_bytes(b"P5\n" + b"9" * 500 + b" 10\n255\n" + b"\0" * 10)
    with pytest.raises(InputError, match="width has 500 digits"):
        read_image(path)
