"""ROS map_server I/O: real maps, exact round trips, modes, and bad input."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from PIL import Image

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from lmplace.maps.ros import read_ros_map, write_ros_map
from lmplace.types import Raster

REAL = [  # folder, yaml, (cols, rows), resolution, origin, occupied_thresh, free_thresh
    ("intel", "intel_res0.05.yaml", (579, 581), 0.05, (0.0, 0.0, 0.0), 0.2, 0.05),
    ("tb3-world", "map.yaml", (384, 384), 0.05, (-10.0, -10.0, 0.0), 0.65, 0.196),
    ("nav2-depot", "depot.yaml", (604, 307), 0.05, (0.0, 0.0, 0.0), 0.65, 0.25),
]


@pytest.mark.parametrize("folder,name,size,res,origin,occ_t,free_t", REAL)
def test_real_maps(shared_data, folder, name, size, res, origin, occ_t, free_t):
    path = shared_data / "maps" / folder / name
    doc = yaml.safe_load(path.read_text())
    assert (doc["occupied_thresh"], doc["free_thresh"]) == (occ_t, free_t)
    g = read_ros_map(path)
    r = g.raster
    assert (r.cols, r.rows) == size
    assert r.resolution_m == res
    assert (r.origin_x_m, r.origin_y_m, r.yaw_rad) == origin
    # independent: raw pixels with Pillow, map_server's p = (255 - v) / 255, thresholds
    raw = np.asarray(Image.open(path.parent / doc["image"]), dtype=np.float64)
    p = (255.0 - raw) / 255.0
    occupied, free = p > occ_t, p < free_t
    assert g.occupied.sum() == occupied.sum() > 0
    assert g.free.sum() == free.sum() > 0
    assert g.unknown.sum() == raw.size - occupied.sum() - free.sum()
    # row 0 is the bottom of the image
    np.testing.assert_array_equal(g.occupied, occupied[::-1])
    np.testing.assert_array_equal(g.free, free[::-1])


def _random_grid(cells, res, ox, oy, yaw):
    return OccupancyGrid(cells, Raster(ox, oy, yaw, res, *cells.shape))


@settings(max_examples=60, deadline=None)
@given(cells=st.tuples(st.integers(1, 31), st.integers(1, 31)).flatmap(
           lambda s: arrays(np.int8, s, elements=st.sampled_from([-1, 0, 1]))),
       res=st.floats(1e-4, 10.0), ox=st.floats(-1e4, 1e4), oy=st.floats(-1e4, 1e4),
       yaw=st.floats(-math.pi, math.pi))
def test_round_trip_exact(cells, res, ox, oy, yaw):
    g = _random_grid(cells, res, ox, oy, yaw)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_ros_map(g, Path(tmp) / "sub" / "m.yaml")
        assert path == Path(tmp) / "sub" / "m.yaml"
        assert (path.parent / "m.pgm").is_file()
        back = read_ros_map(path)
    assert back == g
    assert back.raster.yaw_rad == yaw and back.raster.resolution_m == res


def test_writer_pixels_and_yaml(tmp_path):
    cells = np.array([[OCCUPIED, FREE], [UNKNOWN, FREE]], np.int8)
    g = _random_grid(cells, 0.1, 1.0, 2.0, 0.5)
    path = write_ros_map(g, tmp_path / "a.yaml", image_name="img.pgm")
    doc = yaml.safe_load(path.read_text())
    assert doc == {"image": "img.pgm", "mode": "trinary", "resolution": 0.1,
                   "origin": [1.0, 2.0, 0.5], "negate": 0, "occupied_thresh": 0.65,
                   "free_thresh": 0.196}
    pixels = np.asarray(Image.open(tmp_path / "img.pgm"))
    np.testing.assert_array_equal(pixels, [[205, 254], [0, 254]])


def _write(tmp_path, pixels, *, suffix=".pgm", pil_mode=None, **fields):
    image = tmp_path / f"img{suffix}"
    if suffix == ".pgm" and pil_mode is None:
        h, w = pixels.shape
        image.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes())
    else:
        Image.fromarray(pixels.astype(np.uint8), mode=pil_mode).save(image)
    doc = {"image": image.name, "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(fields)
    doc = {k: v for k, v in doc.items() if v is not None}
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_trinary_thresholds_and_negate(tmp_path):
    # p = (255 - v) / 255: v=89 -> 0.6510 occupied; v=90 -> 0.647 unknown; v=205 -> 0.19608
    # unknown (not < 0.196); v=206 -> 0.192 free
    pixels = np.array([[89, 90, 205, 206, 0, 255]])
    g = read_ros_map(_write(tmp_path, pixels))
    np.testing.assert_array_equal(g.cells, [[1, -1, -1, 0, 1, 0]])
    g = read_ros_map(_write(tmp_path, pixels, negate=1))  # occ = v / 255
    np.testing.assert_array_equal(g.cells, [[-1, -1, 1, 1, 0, 1]])


def test_ascii_pgm_and_comments(tmp_path):
    image = tmp_path / "img.pgm"
    image.write_text("P2\n# a comment\n3 2 # inline\n255\n0 254 205\n# mid\n254 254 0\n")
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "img.pgm", "resolution": 0.1,
                                    "origin": [0, 0, 0]}))
    g = read_ros_map(path)  # negate and thresholds default to 0 / 0.65 / 0.196
    np.testing.assert_array_equal(g.cells, [[0, 0, 1], [1, 0, -1]])


def test_sixteen_bit_pgm(tmp_path):
    image = tmp_path / "img.pgm"
    values = np.array([[0, 65535, 40000]], dtype=">u2")
    image.write_bytes(b"P5 3 1 65535\n" + values.tobytes())
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "img.pgm", "resolution": 0.1,
                                    "origin": [0, 0, 0]}))
    np.testing.assert_array_equal(read_ros_map(path).cells, [[1, 0, -1]])


def test_png_grey_rgb_and_alpha(tmp_path):
    grey = np.array([[0, 254, 205]])
    g = read_ros_map(_write(tmp_path, grey, suffix=".png", pil_mode="L"))
    np.testing.assert_array_equal(g.cells, [[1, 0, -1]])
    # RGB averaged: (0 + 0 + 255) / 3 = 85 -> p = 0.667 occupied
    rgb = np.array([[[0, 0, 255], [254, 254, 254], [255, 255, 100]]])
    g = read_ros_map(_write(tmp_path, rgb, suffix=".png", pil_mode="RGB"))
    np.testing.assert_array_equal(g.cells, [[1, 0, -1]])
    # RGBA, trinary: alpha is averaged in; white with alpha 0 -> shade 0.75 -> unknown
    rgba = np.array([[[255, 255, 255, 255], [255, 255, 255, 0], [0, 0, 0, 255]]])
    g = read_ros_map(_write(tmp_path, rgba, suffix=".png", pil_mode="RGBA"))
    np.testing.assert_array_equal(g.cells, [[0, -1, 1]])
    # scale mode: any transparency is unknown; opaque pixels thresholded
    rgba = np.array([[[255, 255, 255, 255], [255, 255, 255, 254], [0, 0, 0, 255]]])
    g = read_ros_map(_write(tmp_path, rgba, suffix=".png", pil_mode="RGBA", mode="scale"))
    np.testing.assert_array_equal(g.cells, [[0, -1, 1]])


def test_scale_mode_intermediate_values(tmp_path):
    # occupied 0.65, free 0.196: occ in between maps to rint((occ-f)/(o-f)*100); 0 -> free,
    # 100 -> occupied, else unknown. v=205: occ=0.196078 -> 0.017 -> 0 -> free (not in trinary)
    pixels = np.array([[205, 150, 90, 89]])
    g = read_ros_map(_write(tmp_path, pixels, mode="scale"))
    # v=90: occ=0.647 -> rint(99.4) = 99 -> unknown; v=89 -> occupied
    np.testing.assert_array_equal(g.cells, [[0, -1, -1, 1]])


def test_raw_mode(tmp_path):
    pixels = np.array([[0, 100, 50, 255, 101]])
    g = read_ros_map(_write(tmp_path, pixels, mode="raw", negate=1))
    np.testing.assert_array_equal(g.cells, [[0, 1, -1, -1, -1]])


def test_origin_yaw_and_absolute_image(tmp_path):
    path = _write(tmp_path, np.array([[0, 254]]), origin=[1.5, -2.0, 0.25])
    doc = yaml.safe_load(path.read_text())
    doc["image"] = str((tmp_path / "img.pgm").resolve())
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "m.yaml").write_text(yaml.safe_dump(doc))
    g = read_ros_map(other / "m.yaml")
    assert (g.raster.origin_x_m, g.raster.origin_y_m, g.raster.yaw_rad) == (1.5, -2.0, 0.25)


# -- bad input: one test each ---------------------------------------------------------------
def _error(path) -> InputError:
    with pytest.raises(InputError) as info:
        read_ros_map(path)
    message = str(info.value)
    assert "\n" not in message
    return info.value


def test_bad_missing_yaml(tmp_path):
    e = _error(tmp_path / "nope.yaml")
    assert "nope.yaml" in str(e) and "not found" in str(e)


def test_bad_missing_image_file(tmp_path):
    path = _write(tmp_path, np.zeros((2, 2)))
    (tmp_path / "img.pgm").unlink()
    e = _error(path)
    assert e.source == str(path) and e.field == "image" and "not found" in e.detail


def test_bad_yaml_not_a_mapping(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("- just\n- a list\n")
    e = _error(path)
    assert e.source == str(path) and "mapping" in e.detail


def test_bad_yaml_syntax(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("image: [unclosed\n")
    e = _error(path)
    assert e.source == str(path) and "YAML" in e.detail


def test_bad_missing_resolution(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), resolution=None))
    assert e.field == "resolution" and "missing" in e.detail


def test_bad_negative_resolution(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), resolution=-0.05))
    assert e.field == "resolution" and "> 0" in e.detail


def test_bad_non_numeric_resolution(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), resolution="fine"))
    assert e.field == "resolution" and "number" in e.detail


def test_bad_origin(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), origin=[0.0, 1.0]))
    assert e.field == "origin"


def test_bad_threshold_outside_unit_interval(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), occupied_thresh=1.5))
    assert e.field == "occupied_thresh" and "[0, 1]" in e.detail
    e = _error(_write(tmp_path, np.zeros((2, 2)), free_thresh=-0.1))
    assert e.field == "free_thresh"


def test_bad_free_not_below_occupied(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), occupied_thresh=0.3, free_thresh=0.3))
    assert e.field == "free_thresh" and "less than occupied_thresh" in e.detail


def test_bad_mode(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), mode="fancy"))
    assert e.field == "mode" and "trinary" in e.detail


def test_bad_negate(tmp_path):
    e = _error(_write(tmp_path, np.zeros((2, 2)), negate="yes please"))
    assert e.field == "negate"


def test_bad_image_not_an_image(tmp_path):
    path = _write(tmp_path, np.zeros((2, 2)), image="img.png")
    (tmp_path / "img.png").write_text("this is not a picture\n")
    e = _error(path)
    assert e.source == str(tmp_path / "img.png") and e.field == "image"
    assert "not an image" in e.detail


def test_bad_truncated_pgm(tmp_path):
    path = _write(tmp_path, np.zeros((4, 5)))
    image = tmp_path / "img.pgm"
    data = image.read_bytes()
    image.write_bytes(data[:-3])
    e = _error(path)
    assert e.source == str(image) and e.field == "image"
    assert "truncated PGM" in e.detail and "20 bytes" in e.detail and "found 17" in e.detail


def test_bad_truncated_ascii_pgm(tmp_path):
    image = tmp_path / "img.pgm"
    image.write_text("P2\n3 2\n255\n0 0 0 0\n")
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "img.pgm", "resolution": 0.1,
                                    "origin": [0, 0, 0]}))
    e = _error(path)
    assert "truncated PGM" in e.detail and "found 4 values" in e.detail


def test_bad_pgm_header(tmp_path):
    image = tmp_path / "img.pgm"
    image.write_bytes(b"P5\n3 \n")
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "img.pgm", "resolution": 0.1,
                                    "origin": [0, 0, 0]}))
    e = _error(path)
    assert "header" in e.detail and "height" in e.detail


# -- PGM through Pillow -----------------------------------------------------------------------
def _pgm_bytes(values: np.ndarray, maxval: int, ascii: bool, comment: bool) -> bytes:
    """A PGM written the obvious way (the reference the reader is checked against)."""
    h, w = values.shape
    note = b"# a comment\n" if comment else b""
    header = b"P2\n" if ascii else b"P5\n"
    header += note + f"{w} {h}\n".encode() + note + f"{maxval}\n".encode()
    if ascii:
        rows = [" ".join(str(int(v)) for v in row) for row in values]
        return header + ("\n".join(rows) + "\n").encode()
    dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
    return header + values.astype(dtype).tobytes()


@st.composite
def pgm_images(draw):
    maxval = draw(st.sampled_from([1, 2, 15, 100, 254, 255, 256, 1000, 4095, 65534, 65535]))
    h, w = draw(st.integers(1, 6)), draw(st.integers(1, 6))
    values = draw(arrays(np.int64, (h, w), elements=st.integers(0, maxval)))
    return values, maxval, draw(st.booleans()), draw(st.booleans())


@settings(max_examples=120, deadline=None)
@given(pgm_images())
def test_pgm_values_are_value_over_maxval_exactly(image):
    from lmplace.maps.ros import read_image

    values, maxval, ascii, comment = image
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "img.pgm"
        path.write_bytes(_pgm_bytes(values, maxval, ascii, comment))
        rgb, alpha = read_image(path)
    assert alpha is None and rgb.shape == (*values.shape, 3)
    for channel in range(3):
        np.testing.assert_array_equal(rgb[:, :, channel], values / maxval)


@pytest.mark.parametrize("ascii", [False, True])
def test_pgm_values_above_the_maximum_are_refused(tmp_path, ascii):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "img.pgm", "resolution": 0.1,
                                    "origin": [0, 0, 0]}))
    # the reference writer checks nothing: 101 > maxval 100
    (tmp_path / "img.pgm").write_bytes(_pgm_bytes(np.array([[0, 101, 3]]), 100, ascii, False))
    e = _error(path)
    assert e.source == str(tmp_path / "img.pgm") and e.field == "image"
    assert ("0..100" in e.detail) if ascii else ("exceed the maximum value 100" in e.detail)


def test_truncated_sixteen_bit_pgm_and_bad_ascii_tokens(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"image": "img.pgm", "resolution": 0.1,
                                    "origin": [0, 0, 0]}))
    image = tmp_path / "img.pgm"
    image.write_bytes(_pgm_bytes(np.array([[0, 40000, 7]]), 65535, False, False)[:-1])
    e = _error(path)
    assert "truncated PGM" in e.detail and "6 bytes" in e.detail and "found 5" in e.detail
    image.write_bytes(b"P5 3 1 255")
    assert "no pixel data after the header" in _error(path).detail
    image.write_text("P2\n2 1\n255\n0 x\n")
    assert "must be integers" in _error(path).detail
    image.write_text("P2\n2 1\n255\n0 -3\n")
    assert "0..255" in _error(path).detail
    image.write_bytes(b"P5#no space\n2 1 255\n\0\0")
    assert "whitespace after the magic number P5" in _error(path).detail
    image.write_bytes(b"P5\n0 1 255\n")
    assert "size 0x1" in _error(path).detail
    image.write_bytes(b"P5\n2 1 0\n\0\0")
    assert "maximum value 0" in _error(path).detail


@pytest.mark.parametrize("suffix", [".png", ".bmp", ".tif", ".ppm", ".gif"])
def test_other_image_formats_give_the_pgm_map(tmp_path, suffix):
    pixels = np.array([[0, 254, 205, 100], [254, 254, 0, 250]])
    expected = read_ros_map(_write(tmp_path, pixels)).cells
    mode = "RGB" if suffix == ".ppm" else "L"
    data = np.repeat(pixels[:, :, None], 3, axis=2) if mode == "RGB" else pixels
    got = read_ros_map(_write(tmp_path, data, suffix=suffix, pil_mode=mode)).cells
    np.testing.assert_array_equal(got, expected)


def test_sixteen_bit_png_equals_the_sixteen_bit_pgm(tmp_path):
    from lmplace.maps.ros import read_image

    values = np.array([[0, 65535, 40000, 12345]], dtype=np.uint16)
    Image.fromarray(values).save(tmp_path / "img.png")
    (tmp_path / "img.pgm").write_bytes(_pgm_bytes(values.astype(np.int64), 65535, False, False))
    np.testing.assert_array_equal(read_image(tmp_path / "img.png")[0],
                                  read_image(tmp_path / "img.pgm")[0])
