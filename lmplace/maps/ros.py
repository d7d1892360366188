"""ROS map_server maps: a YAML file plus a PGM / PNG image.

Reading follows ROS 2 ``nav2_map_server`` (``map_io.cpp``, ``loadMapFromFile``) and reduces the
result to occupied / free / unknown the way AMCL does (``0`` free, ``100`` occupied, anything
else unknown):

- ``image``: path of the image, relative to the YAML file's folder (or absolute).
- ``resolution``: metres per pixel, > 0. ``origin``: ``[x, y, yaw]`` of the lower-left pixel's
  corner, yaw applied through the :class:`~lmplace.types.Raster`.
- ``negate`` (default 0), ``occupied_thresh`` (default 0.65), ``free_thresh`` (default 0.196):
  thresholds in ``[0, 1]`` with ``free_thresh < occupied_thresh``.
- ``mode`` (default ``trinary``):

  - the pixel's *shade* is the mean of its R, G, B channels over the maximum value (grey images:
    the grey value); in ``trinary`` mode an image with alpha averages the alpha channel in too
    (as map_server does); ``occ = shade`` if ``negate`` else ``1 - shade``;
  - ``trinary``: ``occ > occupied_thresh`` occupied, ``occ < free_thresh`` free, else unknown;
  - ``scale``: a pixel that is not fully opaque is unknown; otherwise as trinary, but a value in
    between becomes ``rint((occ - free) / (occupied - free) * 100)``, i.e. free when that rounds
    to 0, occupied when it rounds to 100, else unknown;
  - ``raw``: the value ``round(shade * 255)`` is the occupancy in percent: 0 free, 100 occupied,
    anything else unknown (``negate`` and thresholds do not apply).

- Image row 0 is the top; grid row 0 is the bottom, so rows are flipped.

PGM (``P5`` binary and ``P2`` ASCII, max value up to 65535) is parsed here so that truncated
files are detected exactly; other images (PNG, ...) are read with Pillow.

Writing produces a trinary PGM (0 occupied, 254 free, 205 unknown) with ``occupied_thresh 0.65``,
``free_thresh 0.196``, ``negate 0``, ``mode trinary``; ``read_ros_map(write_ros_map(g, p)) == g``
exactly (cells, resolution and origin including yaw).

References
----------
ROS map_server: http://wiki.ros.org/map_server; nav2_map_server ``map_io.cpp``.
"""

from __future__ import annotations

import math
import os
import re
from os import PathLike
from pathlib import Path

import numpy as np
import yaml

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from lmplace.types import Raster

__all__ = ["read_ros_map", "write_ros_map", "read_image", "MODES"]

MODES = ("trinary", "scale", "raw")
DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
_PNM_WS = b" \t\n\r\v\f"


# -- images ------------------------------------------------------------------------------
def _parse_pgm(data: bytes, path: Path) -> tuple[np.ndarray, int]:
    """Parse a P5/P2 PGM; ``(values (h, w) uint16, maxval)``. InputError on any defect."""
    magic = data[:2]
    pos = 2
    tokens: list[int] = []
    # header: width, height, maxval, with whitespace and # comments
    while len(tokens) < 3:
        while pos < len(data) and (data[pos:pos + 1] in (b" ", b"\t", b"\n", b"\r", b"\v",
                                                         b"\f") or data[pos:pos + 1] == b"#"):
            if data[pos:pos + 1] == b"#":
                end = data.find(b"\n", pos)
                pos = len(data) if end < 0 else end + 1
            else:
                pos += 1
        start = pos
        while pos < len(data) and data[pos:pos + 1].isdigit():
            pos += 1
        if start == pos:
            what = ("width", "height", "maximum value")[len(tokens)]
            raise InputError(f"bad PGM header: expected the {what}", source=path, field="image")
        tokens.append(int(data[start:pos]))
    width, height, maxval = tokens
    if width < 1 or height < 1:
        raise InputError(f"bad PGM header: size {width}x{height}", source=path, field="image")
    if not 1 <= maxval <= 65535:
        raise InputError(f"bad PGM header: maximum value {maxval} not in 1..65535",
                         source=path, field="image")
    n = width * height
    if magic == b"P5":
        if pos >= len(data) or data[pos:pos + 1] not in (b" ", b"\t", b"\n", b"\r", b"\v",
                                                         b"\f"):
            raise InputError("truncated PGM: no pixel data after the header", source=path,
                             field="image")
        pos += 1
        bps = 1 if maxval < 256 else 2
        need = n * bps
        have = len(data) - pos
        if have < need:
            raise InputError(f"truncated PGM: {width}x{height} pixels need {need} bytes of "
                             f"pixel data, found {have}", source=path, field="image")
        dtype = np.uint8 if bps == 1 else np.dtype(">u2")
        values = np.frombuffer(data, dtype=dtype, count=n, offset=pos).astype(np.uint16)
    else:  # P2
        parts = re.sub(rb"#[^\n]*", b" ", data[pos:])
        try:
            nums = np.array([int(t) for t in parts.split()], dtype=np.int64)
        except ValueError:
            raise InputError("bad ASCII PGM: pixel values must be integers", source=path,
                             field="image") from None
        if len(nums) < n:
            raise InputError(f"truncated PGM: {width}x{height} pixels, found {len(nums)} "
                             "values", source=path, field="image")
        nums = nums[:n]
        if nums.min() < 0 or nums.max() > maxval:
            raise InputError(f"bad ASCII PGM: pixel values must be in 0..{maxval}",
                             source=path, field="image")
        values = nums.astype(np.uint16)
    if values.max(initial=0) > maxval:
        raise InputError(f"bad PGM: pixel values exceed the maximum value {maxval}",
                         source=path, field="image")
    return values.reshape(height, width), maxval


def read_image(path: str | PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a map image as channels scaled to ``[0, 1]``.

    Returns
    -------
    rgb : ndarray of float64, shape (h, w, 3)
        Colour channels (grey images repeat the grey value), image row 0 at the top.
    alpha : ndarray of float64, shape (h, w), or None
        Opacity in ``[0, 1]`` (1 = opaque) when the image has an alpha channel.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError("image file not found", source=path, field="image") from None
    except OSError as exc:
        raise InputError(f"cannot read image: {exc.strerror or exc}", source=path,
                         field="image") from None
    if data[:2] in (b"P5", b"P2") and len(data) > 2 and data[2:3] in _PNM_WS + b"#":
        values, maxval = _parse_pgm(data, path)
        grey = values.astype(np.float64) / maxval
        return np.repeat(grey[:, :, None], 3, axis=2), None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "1":
                im = im.convert("L")
            elif mode == "PA":
                im = im.convert("RGBA")
            mode = im.mode
            arr = np.asarray(im)
    except UnidentifiedImageError:
        raise InputError("not an image Pillow can read (expected PGM or PNG)", source=path,
                         field="image") from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise InputError(f"broken image: {exc}", source=path, field="image") from None
    if mode in ("L", "LA", "RGB", "RGBA"):
        scale = 255.0
    elif mode in ("I;16", "I;16B", "I;16L", "I"):
        scale = 65535.0
    else:
        raise InputError(f"unsupported image mode {mode!r} (expected grey, RGB or RGBA)",
                         source=path, field="image")
    arr = np.asarray(arr, dtype=np.float64) / scale
    if arr.ndim == 2:
        return np.repeat(arr[:, :, None], 3, axis=2), None
    if mode == "LA":
        return np.repeat(arr[:, :, :1], 3, axis=2), arr[:, :, 1]
    if mode == "RGBA":
        return arr[:, :, :3], arr[:, :, 3]
    return arr[:, :, :3], None


def classify(rgb: np.ndarray, alpha: np.ndarray | None, *, mode: str, negate: bool,
             occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """map_server's per-pixel rule reduced to ``OCCUPIED/FREE/UNKNOWN`` (image row order)."""
    if mode == "trinary" and alpha is not None:
        shade = (rgb.sum(axis=2) + alpha) / 4.0
    else:
        shade = rgb.sum(axis=2) / 3.0
    occ = shade if negate else 1.0 - shade
    out = np.full(shade.shape, UNKNOWN, np.int8)
    if mode == "raw":
        pct = np.round(shade * 255)
        out[pct == 0] = FREE
        out[pct == 100] = OCCUPIED
        return out
    occupied = occupied_thresh < occ
    free = occ < free_thresh
    out[free] = FREE
    out[occupied] = OCCUPIED
    if mode == "scale":
        mid = ~occupied & ~free
        value = np.rint((occ - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
        out[mid & (value == 0)] = FREE
        out[mid & (value == 100)] = OCCUPIED
        if alpha is not None:
            out[alpha != 1.0] = UNKNOWN
    return out


# -- YAML ----------------------------------------------------------------------------------
def _number(doc: dict, key: str, path: Path, default: float | None = None) -> float:
    if key not in doc or doc[key] is None:
        if default is None:
            raise InputError("missing (expected a number)", source=path, field=key)
        return default
    value = doc[key]
    if isinstance(value, bool):
        raise InputError(f"expected a number, got {value!r}", source=path, field=key)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a number, got {value!r}", source=path, field=key) from None
    if not math.isfinite(x):
        raise InputError(f"expected a finite number, got {value!r}", source=path, field=key)
    return x


def _read_yaml(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("map YAML file not found", source=path) from None
    except IsADirectoryError:
        raise InputError("expected a map YAML file, got a directory", source=path) from None
    except UnicodeDecodeError:
        raise InputError("not a YAML text file", source=path, field="document") from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=path) from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"not valid YAML{where}", source=path, field="document") from None
    if not isinstance(doc, dict):
        raise InputError("expected a YAML mapping of map_server fields (image, resolution, "
                         f"origin, ...), got {type(doc).__name__}", source=path,
                         field="document")
    return doc


def read_ros_map(yaml_path: str | PathLike) -> OccupancyGrid:
    """Read a ROS map_server map (YAML + PGM/PNG) as an :class:`OccupancyGrid`.

    Parameters
    ----------
    yaml_path : str or path
        The map's YAML file.

    Returns
    -------
    OccupancyGrid
        Row 0 at the bottom; raster origin and yaw from ``origin``.

    Raises
    ------
    InputError
        One line naming the file and the field for any bad input (see the module docstring).
    """
    path = Path(yaml_path)
    doc = _read_yaml(path)

    image = doc.get("image")
    if not isinstance(image, str) or not image.strip():
        raise InputError(f"expected the image file name, got {image!r}", source=path,
                         field="image")
    image_path = Path(os.path.expanduser(image))
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    if not image_path.is_file():
        raise InputError(f"image file {image_path} not found", source=path, field="image")

    resolution = _number(doc, "resolution", path)
    if resolution <= 0:
        raise InputError(f"expected a number > 0, got {doc['resolution']!r}", source=path,
                         field="resolution")

    origin = doc.get("origin")
    if (not isinstance(origin, list | tuple) or len(origin) != 3
            or any(isinstance(v, bool) for v in origin)):
        raise InputError(f"expected [x, y, yaw], got {origin!r}", source=path, field="origin")
    try:
        ox, oy, yaw = (float(v) for v in origin)
    except (TypeError, ValueError):
        raise InputError(f"expected [x, y, yaw] numbers, got {origin!r}", source=path,
                         field="origin") from None
    if not all(math.isfinite(v) for v in (ox, oy, yaw)):
        raise InputError(f"expected finite numbers, got {origin!r}", source=path,
                         field="origin")

    negate = doc.get("negate", 0)
    if negate in (0, 1) or isinstance(negate, bool):
        negate = bool(negate)
    else:
        raise InputError(f"expected 0 or 1, got {negate!r}", source=path, field="negate")

    occupied_thresh = _number(doc, "occupied_thresh", path, DEFAULT_OCCUPIED_THRESH)
    free_thresh = _number(doc, "free_thresh", path, DEFAULT_FREE_THRESH)
    for key, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not 0.0 <= value <= 1.0:
            raise InputError(f"expected a number in [0, 1], got {doc[key]!r}", source=path,
                             field=key)
    if free_thresh >= occupied_thresh:
        raise InputError(f"must be less than occupied_thresh ({occupied_thresh}), got "
                         f"{free_thresh}", source=path, field="free_thresh")

    mode = doc.get("mode", "trinary")
    if mode is None:
        mode = "trinary"
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise InputError(f"expected one of {', '.join(MODES)}, got {mode!r}", source=path,
                         field="mode")
    mode = mode.strip().lower()

    rgb, alpha = read_image(image_path)
    cells = classify(rgb, alpha, mode=mode, negate=negate, occupied_thresh=occupied_thresh,
                     free_thresh=free_thresh)[::-1]
    rows, cols = cells.shape
    return OccupancyGrid(cells, Raster(ox, oy, yaw, resolution, rows, cols))


def write_ros_map(grid: OccupancyGrid, yaml_path: str | PathLike, *,
                  image_name: str | None = None) -> Path:
    """Write ``grid`` as a trinary PGM plus its map_server YAML.

    Parameters
    ----------
    grid : OccupancyGrid
    yaml_path : str or path
        The YAML file to write; the image goes beside it.
    image_name : str, optional
        Image file name (default: the YAML's stem + ``.pgm``).

    Returns
    -------
    Path
        ``yaml_path``.
    """
    if not isinstance(grid, OccupancyGrid):
        raise ValueError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
    yaml_path = Path(yaml_path)
    image_name = image_name or (yaml_path.stem + ".pgm")
    if Path(image_name).suffix.lower() != ".pgm":
        raise InputError("the writer makes PGM images: expected a name ending in .pgm, "
                         f"got {image_name!r}", field="image_name")
    pixels = np.full(grid.shape, 205, np.uint8)
    pixels[grid.free] = 254
    pixels[grid.occupied] = 0
    rows, cols = grid.shape
    header = f"P5\n# lmplace occupancy grid\n{cols} {rows}\n255\n".encode("ascii")
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    image_path = yaml_path.parent / image_name
    image_path.write_bytes(header + np.ascontiguousarray(pixels[::-1]).tobytes())
    r = grid.raster
    doc = {
        "image": image_name,
        "mode": "trinary",
        "resolution": float(r.resolution_m),
        "origin": [float(r.origin_x_m), float(r.origin_y_m), float(r.yaw_rad)],
        "negate": 0,
        "occupied_thresh": DEFAULT_OCCUPIED_THRESH,
        "free_thresh": DEFAULT_FREE_THRESH,
    }
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    yaml_path.write_text(text, encoding="utf-8")
    return yaml_path
