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

Images are read with Pillow: PGM (``P5`` binary and ``P2`` ASCII, 8 or 16 bit, any maximum
value up to 65535, as ``value / maxval``), PNG, BMP, TIFF, JPEG, GIF, PPM and the other formats
Pillow reads (map_server reads images with SDL_image or GraphicsMagick, which cover the same).
A PGM is checked against its header before decoding (size against the memory budget, pixel
bytes against the size), so a truncated or malformed file is one line naming the defect.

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
import warnings
from os import PathLike
from pathlib import Path

import numpy as np
import yaml

from lmplace._io import (
    MAX_YAML_BYTES,
    check_input_file,
    read_bytes,
    read_yaml,
    write_bytes_atomic,
    write_text_atomic,
)
from lmplace.errors import InputError, LmplaceWarning, ResourceError
from lmplace.maps.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from lmplace.types import Raster

__all__ = ["read_ros_map", "write_ros_map", "write_yawed_ros_map", "read_image", "MODES",
           "check_threshold_overrides", "diagnose_thresholds", "threshold_problem"]

MODES = ("trinary", "scale", "raw")
DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
_PNM_WS = b" \t\n\r\v\f"
#: Largest map image file read (bytes); the decoded size is checked against the memory budget.
MAX_IMAGE_BYTES = 4_000_000_000
#: Peak bytes per pixel of :func:`read_image` + :func:`classify` (float64 RGB, shade, masks;
#: measured with tracemalloc: 35 + 43 + the 24 of the RGB kept).
BYTES_PER_PIXEL = 96
#: Largest |origin| coordinate accepted, metres (beyond, float64 cell arithmetic loses
#: sub-millimetre precision; 10,000 km is larger than any building or campus).
MAX_COORDINATE_M = 1e7


# -- images ------------------------------------------------------------------------------
_PGM_FIELDS = ("width", "height", "maximum value")


def _pgm_header_problem(path: Path, exc: Exception) -> str:
    """What is wrong with a PGM header Pillow refused, naming the field (Pillow's messages do
    not say which number is bad); read only on that error path."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    if len(head) > 2 and head[2] not in _PNM_WS:
        return f"expected whitespace after the magic number {head[:2].decode()}"
    tokens = re.sub(rb"#[^\r\n]*", b" ", head[2:]).split()
    numbers = []
    for i, what in enumerate(_PGM_FIELDS):
        if i >= len(tokens) or not tokens[i].isdigit():
            return f"expected the {what}"
        if len(tokens[i]) > 9:
            return f"the {what} has {len(tokens[i])} digits"
        numbers.append(int(tokens[i]))
    width, height, maxval = numbers
    if width < 1 or height < 1:
        return f"size {width}x{height}"
    if not 1 <= maxval <= 65535:
        return f"maximum value {maxval} not in 1..65535"
    return str(exc)[:120]


def _read_pgm(path: Path) -> np.ndarray:
    """Grey values ``value / maxval`` ``(h, w)`` of a P5 (binary) or P2 (ASCII) PGM, read with
    Pillow; InputError naming the defect for a malformed or truncated file.

    Pillow parses the header (no pixel is decoded before :func:`_check_pixels` has seen the
    size). Binary data is checked against the size the header claims, then decoded by Pillow's
    raw decoder as the samples are (8 bit, or 16 bit big-endian): for a maximum value other than
    255 or 65535 Pillow's own PGM decoder rescales every sample to 8 or 16 bits with rounding (a
    Python loop) and clips values above the maximum, where map_server's reading is
    ``value / maxval`` and such a file is malformed. ASCII values, which Pillow rescales the same
    way, are recovered exactly (the rescaling is one-to-one, see the comment below).
    """
    from PIL import Image, UnidentifiedImageError

    try:
        im = Image.open(path, formats=["PPM"])
    except Image.DecompressionBombError as exc:
        raise ResourceError(f"{path}: image refused by Pillow's decompression-bomb guard "
                            f"({str(exc)[:120]})") from None
    except (UnidentifiedImageError, ValueError, SyntaxError, OSError) as exc:
        raise InputError(f"bad PGM header: {_pgm_header_problem(path, exc)}", source=path,
                         field="image") from None
    with im:
        width, height = im.size
        _check_pixels(width, height, path)
        tile = im.tile[0]
        codec, offset, args = tile[0], tile[2], tile[3]
        maxval = int(args[-1]) if isinstance(args, tuple) else (255 if im.mode == "L" else 65535)
        plain = codec == "ppm_plain"
        if not plain:
            need = width * height * (1 if maxval < 256 else 2)
            have = path.stat().st_size - offset
            if have <= 0:
                raise InputError("truncated PGM: no pixel data after the header", source=path,
                                 field="image")
            if have < need:
                raise InputError(f"truncated PGM: {width}x{height} pixels need {need} bytes of "
                                 f"pixel data, found {have}", source=path, field="image")
            rawmode = "L" if maxval < 256 else "I;16B"
            im.tile = [tile._replace(codec_name="raw", args=rawmode) if hasattr(tile, "_replace")
                       else ("raw", tile[1], offset, rawmode)]
        try:
            im.load()
            values = np.asarray(im)
        except (ValueError, OSError, SyntaxError) as exc:
            raise InputError(_plain_pgm_problem(path, offset, width, height, maxval, exc),
                             source=path, field="image") from None
    if plain:
        # Pillow stored v' = round(v / maxval * top), top = 255 (maxval < 256) or 65535;
        # |v' maxval / top - v| <= maxval / (2 top) < 1/2, so rounding gives back v exactly.
        top = 255 if maxval < 256 else 65535
        values = np.rint(values.astype(np.float64) * maxval / top)
    if values.max(initial=0) > maxval:
        raise InputError(f"bad PGM: pixel values exceed the maximum value {maxval}",
                         source=path, field="image")
    return values.astype(np.float64) / maxval


def _plain_pgm_problem(path: Path, offset: int, width: int, height: int, maxval: int,
                       exc: Exception) -> str:
    """The one-line message of an ASCII PGM whose pixel data Pillow refused."""
    text = str(exc)
    if "invalid literal" in text:
        return "bad ASCII PGM: pixel values must be integers"
    if "negative" in text or "too large" in text or "too long" in text:
        return f"bad ASCII PGM: pixel values must be in 0..{maxval}"
    data = read_bytes(path, max_bytes=MAX_IMAGE_BYTES, what="image file", field="image")
    found = len(re.sub(rb"#[^\r\n]*", b" ", data[offset:]).split())
    if found < width * height:
        return f"truncated PGM: {width}x{height} pixels, found {found} values"
    return f"bad ASCII PGM: {text[:120]}"


def _check_pixels(width: int, height: int, path: Path) -> None:
    """Refuse an image whose decoding would exceed the memory budget (from its header)."""
    from lmplace.resources import check_memory

    check_memory(width * height * BYTES_PER_PIXEL, None,
                 f"decoding the {width}x{height} image {path}",
                 shrink="crop or downsample the image (a coarser map)")


def read_image(path: str | PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a map image as channels scaled to ``[0, 1]``.

    Returns
    -------
    rgb : ndarray of float64, shape (h, w, 3)
        Colour channels (grey images repeat the grey value), image row 0 at the top.
    alpha : ndarray of float64, shape (h, w), or None
        Opacity in ``[0, 1]`` (1 = opaque) when the image has an alpha channel.
    """
    planes, alpha = _read_planes(path)
    if planes.ndim == 2:
        planes = np.repeat(planes[:, :, None], 3, axis=2)
    return planes, alpha


def _read_planes(path: str | PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`read_image` with a grey image's value once, ``(h, w)``, instead of repeated
    into three channels: what :func:`classify` needs, at a third of the memory and time
    (:func:`_shade_and_occupancy` sums a grey value thrice, as it sums three channels)."""
    path = Path(path)
    check_input_file(path, what="image file", field="image", max_bytes=MAX_IMAGE_BYTES)
    with open(path, "rb") as fh:
        magic = fh.read(2)
    if magic in (b"P5", b"P2"):
        return _read_pgm(path), None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            width, height = im.size
            _check_pixels(width, height, path)
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "1":
                im = im.convert("L")
            elif mode == "PA":
                im = im.convert("RGBA")
            elif mode in ("CMYK", "YCbCr", "LAB", "HSV"):  # JPEG, TIFF colour spaces
                im = im.convert("RGB")
            mode = im.mode
            arr = np.asarray(im)
    except UnidentifiedImageError:
        raise InputError("not an image Pillow can read (expected PGM, PNG, BMP, TIFF, JPEG, "
                         "GIF, ...)", source=path, field="image") from None
    except Image.DecompressionBombError as exc:
        raise ResourceError(f"{path}: image refused by Pillow's decompression-bomb guard "
                            f"({str(exc)[:120]})") from None
    except ResourceError:
        raise
    except (OSError, ValueError, SyntaxError, MemoryError) as exc:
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
        return arr, None
    if mode == "LA":
        return arr[:, :, 0], arr[:, :, 1]
    if mode == "RGBA":
        return arr[:, :, :3], arr[:, :, 3]
    return arr[:, :, :3], None


def _shade_and_occupancy(rgb: np.ndarray, alpha: np.ndarray | None, *, mode: str,
                         negate: bool) -> tuple[np.ndarray, np.ndarray]:
    """map_server's pixel shade and occupancy value ``occ`` in ``[0, 1]``; ``rgb`` is
    ``(h, w, 3)`` or a grey ``(h, w)`` (three equal channels: their sum is ``g + g + g``,
    added in the order numpy sums three channels, so the values are the same bits)."""
    total = rgb + rgb + rgb if rgb.ndim == 2 else rgb.sum(axis=2)
    if mode == "trinary" and alpha is not None:
        shade = (total + alpha) / 4.0
    else:
        shade = total / 3.0
    return shade, (shade if negate else 1.0 - shade)


def classify(rgb: np.ndarray, alpha: np.ndarray | None, *, mode: str, negate: bool,
             occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """map_server's per-pixel rule reduced to ``OCCUPIED/FREE/UNKNOWN`` (image row order)."""
    shade, occ = _shade_and_occupancy(rgb, alpha, mode=mode, negate=negate)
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
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"expected a number, got {_excerpt(value)}", source=path,
                         field=key) from None
    if not math.isfinite(x):
        raise InputError(f"expected a finite number, got {value!r}", source=path, field=key)
    return x


def _excerpt(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (messages quote at most a short excerpt)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _read_yaml(path: Path) -> dict:
    doc = read_yaml(path, max_bytes=MAX_YAML_BYTES, what="map YAML file")
    if not isinstance(doc, dict):
        raise InputError("expected a YAML mapping of map_server fields (image, resolution, "
                         f"origin, ...), got {type(doc).__name__}", source=path,
                         field="document")
    return doc


def read_ros_map(yaml_path: str | PathLike, *, check_thresholds: bool = True,
                 occupied_thresh: float | None = None,
                 free_thresh: float | None = None) -> OccupancyGrid:
    """Read a ROS map_server map (YAML + PGM/PNG) as an :class:`OccupancyGrid`.

    Parameters
    ----------
    yaml_path : str or path
        The map's YAML file.
    check_thresholds : bool
        Warn (:class:`~lmplace.errors.LmplaceWarning`) when the map looks mis-thresholded:
        under 1 % of its known cells occupied, or more dark-grey pixels between the thresholds
        than occupied ones (masks, which mark small areas, turn this off).
    occupied_thresh, free_thresh : float, optional
        Override the YAML's thresholds (``--occupied-thresh`` / ``--free-thresh``): a map
        scanned with grey walls reads them as walls with a lower ``occupied_thresh``.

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
    doc, image_path, mode, negate, occupied_thresh, free_thresh = _header(
        path, occupied_thresh, free_thresh)
    resolution = _number(doc, "resolution", path)
    ox, oy, yaw = (float(v) for v in doc["origin"])
    rgb, alpha = _read_planes(image_path)
    cells = classify(rgb, alpha, mode=mode, negate=negate, occupied_thresh=occupied_thresh,
                     free_thresh=free_thresh)[::-1]
    rows, cols = cells.shape
    far = max(abs(ox), abs(oy)) + resolution * max(rows, cols) * math.sqrt(2)
    if far > MAX_COORDINATE_M:
        raise InputError(f"the map extends to {far:.3g} m from the frame's origin (at most "
                         f"{MAX_COORDINATE_M:g} m): check resolution and origin", source=path,
                         field="resolution")
    if check_thresholds and mode != "raw":
        _warn_thresholds(rgb, alpha, cells, path, mode=mode, negate=negate,
                         occupied_thresh=occupied_thresh, free_thresh=free_thresh)
    return OccupancyGrid(cells, Raster(ox, oy, yaw, resolution, rows, cols))


def check_threshold_overrides(occupied_thresh: float | None, free_thresh: float | None, *,
                              fields: tuple[str, str] = ("--occupied-thresh", "--free-thresh"),
                              source=None) -> None:
    """``--occupied-thresh`` / ``--free-thresh`` (either may be None): each in ``[0, 1]`` and
    ``free < occupied`` when both are given; one-line InputError naming the flag (``fields``:
    how the two are named, e.g. a study spec's keys) otherwise."""
    occ_field, free_field = fields
    for flag, value in ((occ_field, occupied_thresh), (free_field, free_thresh)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                or not (0.0 <= float(value) <= 1.0):
            raise InputError(f"expected a number in [0, 1], got {value!r}", field=flag,
                             source=source)
    if occupied_thresh is not None and free_thresh is not None \
            and not float(free_thresh) < float(occupied_thresh):
        raise InputError(f"expected 0 <= free < occupied <= 1, got {free_field} "
                         f"{free_thresh:g} and {occ_field} {occupied_thresh:g}",
                         field=free_field, source=source)


def _header(path: Path, occupied_override: float | None, free_override: float | None):
    """The YAML's fields, checked: ``(doc, image_path, mode, negate, occupied_thresh,
    free_thresh)``, thresholds given here overriding the YAML's."""
    doc = _read_yaml(path)

    image = doc.get("image")
    if not isinstance(image, str) or not image.strip():
        raise InputError(f"expected the image file name, got {_excerpt(image)}", source=path,
                         field="image")
    image_path = Path(os.path.expanduser(image))
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        check_input_file(image_path, what="image file", max_bytes=MAX_IMAGE_BYTES)
    except InputError as exc:  # named from the YAML that points at it
        raise InputError(f"{exc.detail}: {image_path}", source=path, field="image") from None

    resolution = _number(doc, "resolution", path)
    if resolution <= 0:
        raise InputError(f"expected a number > 0, got {_excerpt(doc['resolution'])}",
                         source=path, field="resolution")

    origin = doc.get("origin")
    if (not isinstance(origin, list | tuple) or len(origin) != 3
            or any(isinstance(v, bool) for v in origin)):
        raise InputError(f"expected [x, y, yaw], got {_excerpt(origin)}", source=path,
                         field="origin")
    try:
        ox, oy, yaw = (float(v) for v in origin)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"expected [x, y, yaw] numbers, got {_excerpt(origin)}", source=path,
                         field="origin") from None
    if not all(math.isfinite(v) for v in (ox, oy, yaw)):
        raise InputError(f"expected finite numbers, got {_excerpt(origin)}", source=path,
                         field="origin")
    if max(abs(ox), abs(oy)) > MAX_COORDINATE_M:
        raise InputError(f"expected |x|, |y| <= {MAX_COORDINATE_M:g} m, got {_excerpt(origin)}",
                         source=path, field="origin")

    negate = doc.get("negate", 0)
    if negate in (0, 1) or isinstance(negate, bool):
        negate = bool(negate)
    else:
        raise InputError(f"expected 0 or 1, got {_excerpt(negate)}", source=path,
                         field="negate")

    given = {"occupied_thresh": occupied_override, "free_thresh": free_override}
    check_threshold_overrides(occupied_override, free_override)
    values = {}
    for key, default in (("occupied_thresh", DEFAULT_OCCUPIED_THRESH),
                         ("free_thresh", DEFAULT_FREE_THRESH)):
        if given[key] is not None:
            values[key] = float(given[key])
            continue
        values[key] = _number(doc, key, path, default)
        if not 0.0 <= values[key] <= 1.0:
            raise InputError(f"expected a number in [0, 1], got {_excerpt(doc[key])}",
                             source=path, field=key)
    occupied_thresh, free_thresh = values["occupied_thresh"], values["free_thresh"]
    if free_thresh >= occupied_thresh:
        what = " and ".join(f"--{k.replace('_', '-')} {v:g}" for k, v in given.items()
                            if v is not None)
        raise InputError(f"must be less than occupied_thresh ({occupied_thresh}), got "
                         f"{free_thresh}" + (f" (with {what})" if what else ""),
                         source=path, field="free_thresh")

    mode = doc.get("mode", "trinary")
    if mode is None:
        mode = "trinary"
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise InputError(f"expected one of {', '.join(MODES)}, got {_excerpt(mode)}",
                         source=path, field="mode")
    mode = mode.strip().lower()

    return doc, image_path, mode, negate, occupied_thresh, free_thresh


#: A map with fewer occupied cells among its known (free or occupied) cells looks
#: mis-thresholded (walls read as unknown, beams pass through them).
MIN_OCCUPIED_FRACTION = 0.01
#: Maps smaller than this many known cells are not judged (tiny test maps, masks).
MIN_KNOWN_CELLS = 1000


def threshold_problem(rgb, alpha, cells, *, mode: str, negate: bool, occupied_thresh: float,
                      free_thresh: float, short: bool = False) -> str | None:
    """What looks wrong with the thresholds given the image's histogram, with the
    ``--occupied-thresh`` to try, or None when they look right (``short``: the few words of a
    summary line)."""
    n_occ = int(np.count_nonzero(cells == OCCUPIED))
    n_free = int(np.count_nonzero(cells == FREE))
    n_known = n_occ + n_free
    if n_known == 0 or mode == "raw":
        return None
    _, occ = _shade_and_occupancy(rgb, alpha, mode=mode, negate=negate)
    between = (occ >= free_thresh) & (occ <= occupied_thresh)
    # Pixels that are clearly not free but not occupied either: grey "walls" under the
    # threshold. The ROS unknown value (205 -> occ 0.196) counts, so look above it.
    grey = between & (occ > free_thresh + 0.5 * (occupied_thresh - free_thresh))
    n_grey = int(np.count_nonzero(grey))
    few_walls = n_known >= MIN_KNOWN_CELLS and n_occ < MIN_OCCUPIED_FRACTION * n_known
    grey_walls = n_grey >= MIN_KNOWN_CELLS // 10 and n_grey > n_occ
    if not (few_walls or grey_walls):
        return None
    advice = ""
    if n_grey:
        # just under most of the grey pixels, above free_thresh: they become walls
        suggest = max(float(np.percentile(occ[grey], 10)) - 0.01, free_thresh + 0.01)
        advice = f"; try --occupied-thresh {math.floor(suggest * 100) / 100:g}"
    if short:
        return (f"thresholds look wrong: {n_grey:,} dark pixels read as unknown, {n_occ:,} "
                f"occupied (occupied_thresh {occupied_thresh:g}){advice}")
    return (f"the map may be mis-thresholded: {n_occ:,} occupied of {n_known:,} known cells, "
            f"{n_grey:,} dark pixels between the thresholds read as unknown; check "
            f"occupied_thresh ({occupied_thresh:g}), free_thresh ({free_thresh:g}) and negate "
            f"({int(negate)}){advice}")


def _warn_thresholds(rgb, alpha, cells, path: Path, *, mode: str, negate: bool,
                     occupied_thresh: float, free_thresh: float) -> None:
    """Warn in one line when the thresholds seem not to match the image's walls."""
    problem = threshold_problem(rgb, alpha, cells, mode=mode, negate=negate,
                                occupied_thresh=occupied_thresh, free_thresh=free_thresh)
    if problem:
        warnings.warn(f"{path}: {problem}", LmplaceWarning, stacklevel=3)


def diagnose_thresholds(yaml_path: str | PathLike, *, occupied_thresh: float | None = None,
                     free_thresh: float | None = None) -> str | None:
    """:func:`threshold_problem` of a map file (read again; for the message of a placement
    that found nothing to do), or None."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LmplaceWarning)
        doc, image_path, mode, negate, occ_t, free_t = _header(
            Path(yaml_path), occupied_thresh, free_thresh)
    rgb, alpha = _read_planes(image_path)
    cells = classify(rgb, alpha, mode=mode, negate=negate, occupied_thresh=occ_t,
                     free_thresh=free_t)
    return threshold_problem(rgb, alpha, cells, mode=mode, negate=negate,
                             occupied_thresh=occ_t, free_thresh=free_t, short=True)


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
    from lmplace._io import output_folder

    output_folder(yaml_path.parent)
    image_path = yaml_path.parent / image_name
    write_bytes_atomic(image_path, header + np.ascontiguousarray(pixels[::-1]).tobytes())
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
    write_text_atomic(yaml_path, text)
    return yaml_path


def write_yawed_ros_map(yaml_path: str | PathLike, out_yaml: str | PathLike,
                        yaw_rad: float) -> Path:
    """A copy of a map_server YAML whose map is turned by ``yaw_rad`` about the map origin.

    Same image (referenced by its absolute path, not copied) and the same other keys; the
    ``origin`` ``[x, y, yaw]`` becomes ``[R(yaw_rad) (x, y), yaw + yaw_rad]``, as
    :func:`lmplace.maps.grid.yawed_grid` does to a grid. A map read from the copy equals the
    original's grid yawed.
    """
    import copy

    yaml_path, out_yaml = Path(yaml_path), Path(out_yaml)
    doc = copy.deepcopy(_read_yaml(yaml_path))
    image = Path(str(doc.get("image", "")))
    if not image.is_absolute():
        image = (yaml_path.parent / image).resolve()
    origin = doc.get("origin")
    if not (isinstance(origin, list) and len(origin) == 3):
        raise InputError(f"expected [x, y, yaw], got {_excerpt(origin)}", source=yaml_path,
                         field="origin")
    x, y, yaw = (float(v) for v in origin)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    new_yaw = math.atan2(math.sin(yaw + yaw_rad), math.cos(yaw + yaw_rad))
    doc["image"] = str(image)
    doc["origin"] = [c * x - s * y, s * x + c * y, new_yaw]
    from lmplace._io import output_folder

    output_folder(out_yaml.parent)
    write_text_atomic(out_yaml, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return out_yaml
