"""Landmark layout files: ``landmarks.yaml`` and ``landmarks.csv``.

Both carry one entry per landmark with ``id`` (site id at the working resolution), ``x``, ``y``
(map frame, metres), ``order`` (1 for the first pick; 0 for landmarks that were installed
before) and ``gain`` (objective gain of that pick; empty for existing ones). Reading matches each
position to the nearest site of the map: positions are the truth, ids are only a convenience
(they change with the working resolution). A position farther than half a working cell from
every site (along x or y: outside every site's cell) is an error.

Layouts written by ``lmplace place`` also carry, per landmark, where the tape goes
(:mod:`lmplace.placement.mounts`): in YAML a ``mount`` mapping (``x``, ``y``: the point on the
wall face; ``normal``: outward unit normal ``[nx, ny]``; ``yaw_deg``: its heading; ``height_m``,
``width_m``, ``stripe_height_m``; ``beams``: ideal beams that hit the site's faces;
``range_m``: ``[min, max]`` of their ranges; ``beams_behind``: those of them on the wall's other
face), in CSV the columns :data:`MOUNT_COLUMNS`. Files without them (older layouts, hand-written
lists) still read; :func:`read_layout` returns ``mount=None`` then.
Other per-landmark keys (e.g. a ``tolerance_m``) are kept in :attr:`LandmarkRecord.extra`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial import cKDTree

from lmplace._io import atomic_write, check_input_file, output_folder, read_text, read_yaml
from lmplace.errors import InputError
from lmplace.interfaces import MapModel
from lmplace.placement.mounts import MountPoint

COLUMNS = ("id", "x", "y", "order", "gain")
MOUNT_COLUMNS = ("mount_x", "mount_y", "normal_x", "normal_y", "height_m", "width_m",
                 "stripe_height_m", "beams", "range_min_m", "range_max_m", "beams_behind")
#: Per-landmark tolerance along the wall (:mod:`lmplace.placement.tolerance`), when computed.
TOLERANCE_COLUMNS = ("tolerance_m", "tolerance_left_m", "tolerance_right_m")
_KNOWN_KEYS = {*COLUMNS, "mount", *MOUNT_COLUMNS}
#: Size bound of a layout file (about 60 bytes a landmark: over 100,000 landmarks).
MAX_LAYOUT_BYTES = 8_000_000


@dataclass(frozen=True)
class LandmarkRecord:
    """One landmark of a layout file (``mount``: where the tape goes, if known)."""

    id: int
    x: float
    y: float
    order: int
    gain: float
    mount: MountPoint | None = None
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Layout:
    """A layout file read whole: top-level keys (``meta``) and its landmarks."""

    records: list[LandmarkRecord]
    meta: dict
    source: str | None = None

    @property
    def positions(self) -> np.ndarray:
        return np.array([[r.x, r.y] for r in self.records], dtype=np.float64).reshape(-1, 2)


def layout_records(site_ids: Sequence[int], positions: np.ndarray, *,
                   existing_ids: Sequence[int] = (),
                   gains: Sequence[float] = (),
                   mounts: Sequence[MountPoint] | None = None) -> list[LandmarkRecord]:
    """Records for existing landmarks (order 0) followed by new picks (order 1, 2, ...).

    ``positions`` ``(len(existing_ids) + len(site_ids), 2)`` and ``mounts`` (optional, from
    :func:`lmplace.placement.mounts.mount_points`) follow the same order.
    """
    records = []
    n_existing = len(existing_ids)
    for k, site in enumerate([*existing_ids, *site_ids]):
        order = 0 if k < n_existing else k - n_existing + 1
        gain = math.nan if k < n_existing or k - n_existing >= len(gains) else \
            float(gains[k - n_existing])
        records.append(LandmarkRecord(int(site), float(positions[k, 0]), float(positions[k, 1]),
                                      order, gain, None if mounts is None else mounts[k]))
    return records


def _entry(r: LandmarkRecord) -> dict:
    entry = {"id": r.id, "x": round(r.x, 6), "y": round(r.y, 6), "order": r.order,
             "gain": None if math.isnan(r.gain) else float(r.gain)}
    if r.mount is not None:
        entry["mount"] = r.mount.as_dict()
    return {**entry, **{k: v for k, v in r.extra.items() if k not in entry}}


def _tolerance_cell(value) -> str:
    return "" if value is None else f"{float(value):.6g}"


def _mount_row(m: MountPoint | None) -> list[str]:
    if m is None:
        return [""] * len(MOUNT_COLUMNS)
    return [f"{m.x_m:.6f}", f"{m.y_m:.6f}", f"{m.normal_x:.6f}", f"{m.normal_y:.6f}",
            f"{m.height_m:.6g}", f"{m.width_m:.6g}", f"{m.stripe_height_m:.6g}", str(m.beams),
            f"{m.range_min_m:.4f}", f"{m.range_max_m:.4f}", str(m.beams_behind)]


def write_landmarks(records: Sequence[LandmarkRecord], out_dir: Path | str, *,
                    meta: dict | None = None) -> tuple[Path, Path]:
    """Write ``landmarks.yaml`` and ``landmarks.csv`` into ``out_dir``; returns both paths."""
    out_dir = output_folder(out_dir)
    entries = [_entry(r) for r in records]
    doc = {**(meta or {}), "frame": "map", "landmarks": entries}
    yaml_path = out_dir / "landmarks.yaml"
    with atomic_write(yaml_path) as fh:
        fh.write("# lmplace landmark layout (positions in metres, map frame)\n"
                 + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    csv_path = out_dir / "landmarks.csv"
    with atomic_write(csv_path, newline="") as fh:
        writer = csv.writer(fh)
        with_mounts = any(r.mount is not None for r in records)
        with_tolerance = any("tolerance_m" in r.extra for r in records)
        writer.writerow(COLUMNS + (MOUNT_COLUMNS if with_mounts else ())
                        + (TOLERANCE_COLUMNS if with_tolerance else ()))
        for r in records:
            writer.writerow([r.id, f"{r.x:.6f}", f"{r.y:.6f}", r.order,
                             "" if math.isnan(r.gain) else f"{r.gain:.9g}",
                             *(_mount_row(r.mount) if with_mounts else ()),
                             *([_tolerance_cell(r.extra.get(k)) for k in TOLERANCE_COLUMNS]
                               if with_tolerance else ())])
    return yaml_path, csv_path


def read_positions(path: Path | str) -> np.ndarray:
    """Landmark positions ``(L, 2)`` from a layout file (YAML or CSV)."""
    path = Path(path)
    check_input_file(path, what="landmark file", max_bytes=MAX_LAYOUT_BYTES)
    if path.suffix.lower() == ".csv":
        return _read_csv(path)
    return _read_yaml(path)


def _as_xy(value, path: Path, field: str) -> tuple[float, float]:
    if isinstance(value, dict):
        if "x" not in value or "y" not in value:
            raise InputError("expected a mapping with x and y (metres)", source=path, field=field)
        value = (value["x"], value["y"])
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"expected x and y numbers, got {repr(value)[:60]}", source=path,
                         field=field) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"expected finite x and y, got {repr(value)[:60]}", source=path,
                         field=field)
    return x, y


def _read_yaml(path: Path) -> np.ndarray:
    doc = read_yaml(path, max_bytes=MAX_LAYOUT_BYTES, what="landmark file")
    entries = doc.get("landmarks") if isinstance(doc, dict) else doc
    if not isinstance(entries, list):
        raise InputError("expected a list of landmarks (or a mapping with key 'landmarks')",
                         source=path, field="landmarks")
    return np.array([_as_xy(e, path, f"landmarks[{i}]") for i, e in enumerate(entries)],
                    dtype=np.float64).reshape(-1, 2)


def _read_csv(path: Path) -> np.ndarray:
    text = read_text(path, max_bytes=MAX_LAYOUT_BYTES, what="landmark file")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if not reader.fieldnames or not {"x", "y"} <= set(reader.fieldnames):
            raise InputError("expected a header with columns x and y", source=path,
                             field="header")
        rows = [_as_xy(row, path, f"line {i + 2}") for i, row in enumerate(reader)]
    except csv.Error as exc:
        raise InputError(f"not a valid CSV file ({str(exc)[:80]})", source=path) from None
    return np.array(rows, dtype=np.float64).reshape(-1, 2)


def match_sites(positions: np.ndarray, map: MapModel, *, source: Path | str | None = None,
                tolerance_m: float | None = None) -> np.ndarray:
    """Site ids ``(L,)`` nearest to ``positions``; farther than half a cell is an error."""
    sites = map.candidates()
    tolerance_m = 0.5 * map.working_resolution_m if tolerance_m is None else tolerance_m
    if len(positions) == 0:
        return np.zeros(0, dtype=np.int64)
    if len(sites) == 0:
        raise InputError("the map has no sites to put landmarks on", source=source)
    # Chebyshev distance: any point inside a site's working cell belongs to that site.
    dist, idx = cKDTree(sites.positions).query(positions, p=np.inf)
    for i in np.flatnonzero(dist > tolerance_m + 1e-9):
        x, y = positions[i]
        raise InputError(
            f"position ({x:.3f}, {y:.3f}) is {dist[i]:.3f} m from the nearest site of the map "
            f"along x or y (at most half a working cell, {tolerance_m:.3f} m, expected)",
            source=source, field=f"landmarks[{i}]")
    ids = sites.ids[idx].astype(np.int64)
    _, first = np.unique(ids, return_index=True)
    return ids[np.sort(first)]  # drop duplicates, keep file order


def read_landmarks(path: Path | str, map: MapModel) -> np.ndarray:
    """Site ids of the landmarks in a layout file (YAML or CSV), matched by position."""
    return match_sites(read_positions(path), map, source=path)


def _number(value, path, field_name, *, whole=False, default=None):
    if value is None or value == "":
        if default is not None:
            return default
        raise InputError("expected a number, got nothing", source=path, field=field_name)
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a number, got {value!r}", source=path,
                         field=field_name) from None
    if whole:
        if not (math.isfinite(out) and out.is_integer()):
            raise InputError(f"expected a whole number, got {value!r}", source=path,
                             field=field_name)
        return int(out)
    return out


def _mount_from(entry: dict, site: int, path, field_name: str) -> MountPoint | None:
    """A :class:`MountPoint` from a YAML ``mount`` mapping or flat CSV columns (else None)."""
    m = entry.get("mount")
    if m is None and entry.get("mount_x") not in (None, ""):
        m = {"x": entry["mount_x"], "y": entry["mount_y"],
             "normal": [entry.get("normal_x"), entry.get("normal_y")],
             "height_m": entry.get("height_m"), "width_m": entry.get("width_m"),
             "stripe_height_m": entry.get("stripe_height_m"), "beams": entry.get("beams"),
             "range_m": [entry.get("range_min_m"), entry.get("range_max_m")],
             "beams_behind": entry.get("beams_behind")}
    if m is None:
        return None
    where = f"{field_name}.mount"
    if not isinstance(m, dict):
        raise InputError("expected a mapping (x, y, normal, height_m, width_m, ...)",
                         source=path, field=where)
    x, y = _as_xy(m, path, where)
    normal = m.get("normal")
    nx, ny = _as_xy(normal if normal is not None else (None, None), path, f"{where}.normal")
    norm = math.hypot(nx, ny)
    if not norm > 0:
        raise InputError("expected a non-zero normal [nx, ny]", source=path,
                         field=f"{where}.normal")
    rng = m.get("range_m")
    lo, hi = (rng if isinstance(rng, (list, tuple)) and len(rng) == 2 else [None, None])
    if rng is not None and not (isinstance(rng, (list, tuple)) and len(rng) == 2):
        raise InputError("expected [min, max] metres", source=path, field=f"{where}.range_m")
    return MountPoint(
        site, x, y, nx / norm, ny / norm,
        _size(m.get("height_m"), path, f"{where}.height_m", MAX_MOUNT_HEIGHT_M),
        _size(m.get("width_m"), path, f"{where}.width_m", MAX_STRIPE_M),
        _size(m.get("stripe_height_m"), path, f"{where}.stripe_height_m", MAX_STRIPE_M),
        _count(m.get("beams"), path, f"{where}.beams"),
        _range(lo, path, f"{where}.range_m"),
        _range(hi, path, f"{where}.range_m"),
        _count(m.get("beams_behind"), path, f"{where}.beams_behind"))


#: Bounds of a mount read from a layout file (metres): no building has a laser plane higher or
#: a stripe longer; a larger value is a typo or a hostile file and would break the sheet's
#: drawings and exports.
MAX_MOUNT_HEIGHT_M = 100.0
MAX_STRIPE_M = 100.0
#: Farthest a mount point may lie from its landmark's position (metres; a mount is on the
#: wall face of the landmark's working cell, well within this).
MAX_MOUNT_OFFSET_M = 10.0
#: Largest beam count a mount may state (a count of ideal beams; fits int32).
MAX_MOUNT_BEAMS = 2**31 - 1


def _size(value, path, field_name: str, maximum: float) -> float:
    """A finite length in ``(0, maximum]`` metres (NaN or inf width/height refused)."""
    out = _number(value, path, field_name)
    if not (math.isfinite(out) and 0 < out <= maximum):
        raise InputError(f"expected metres in (0, {maximum:g}], got {str(value)[:40]}",
                         source=path, field=field_name)
    return out


def _count(value, path, field_name: str) -> int:
    """A whole number in ``0..MAX_MOUNT_BEAMS`` (``beams: 1e300`` refused), 0 when absent."""
    out = _number(value, path, field_name, default=0.0)
    if not (math.isfinite(out) and out.is_integer() and 0 <= out <= MAX_MOUNT_BEAMS):
        raise InputError(f"expected a whole number in 0..{MAX_MOUNT_BEAMS}, got "
                         f"{str(value)[:40]}", source=path, field=field_name)
    return int(out)


def _range(value, path, field_name: str) -> float:
    """A range in metres (finite, >= 0), or NaN when the optional range is absent."""
    out = _number(value, path, field_name, default=math.nan)
    if value not in (None, "") and not (math.isfinite(out) and out >= 0):
        raise InputError(f"expected metres >= 0, got {str(value)[:40]}", source=path,
                         field=field_name)
    return out


def read_layout(path: Path | str) -> Layout:
    """A layout file (YAML or CSV) with its mounts and top-level keys.

    Entries without ``id``/``order``/``gain`` (a hand-written list of ``{x, y}``) get ``id -1``,
    ``order`` by position in the file and ``gain`` NaN; match them to a map with
    :func:`match_sites`.
    """
    from lmplace._io import check_input_file

    path = Path(path)
    check_input_file(path, what="layout file")  # a folder or a device is not "not found"
    meta: dict = {}
    if path.suffix.lower() == ".csv":
        xy = _read_csv(path)
        with path.open(newline="") as fh:
            entries = list(csv.DictReader(fh))
    else:
        xy = _read_yaml(path)
        doc = yaml.safe_load(path.read_text())
        entries = doc.get("landmarks") if isinstance(doc, dict) else doc
        if isinstance(doc, dict):
            meta = {k: v for k, v in doc.items() if k != "landmarks"}
    records = []
    for i, entry in enumerate(entries):
        where = f"landmarks[{i}]" if path.suffix.lower() != ".csv" else f"line {i + 2}"
        entry = entry if isinstance(entry, dict) else {}
        site = _number(entry.get("id"), path, f"{where}.id", whole=True, default=-1)
        order = _number(entry.get("order"), path, f"{where}.order", whole=True, default=i + 1)
        gain = _number(entry.get("gain"), path, f"{where}.gain", default=math.nan)
        extra = {k: v for k, v in entry.items() if k not in _KNOWN_KEYS}
        records.append(LandmarkRecord(site, float(xy[i, 0]), float(xy[i, 1]), order, gain,
                                      _mount_from(entry, site, path, where), extra))
    return Layout(records, meta, str(path))


def matched_layout(path: Path | str, map: MapModel) -> Layout:
    """:func:`read_layout` with every record's ``id`` set to the map site it lies in."""
    layout = read_layout(path)
    sites = map.candidates()
    if not layout.records:
        return layout
    match_sites(layout.positions, map, source=path)  # one clear line for a stray position
    _, idx = cKDTree(sites.positions).query(layout.positions, p=np.inf)
    out = []
    for i, r in enumerate(layout.records):
        site = int(sites.ids[idx[i]])
        if r.mount is not None and not (
                math.hypot(r.mount.x_m - r.x, r.mount.y_m - r.y) <= MAX_MOUNT_OFFSET_M):
            # a mount far from its landmark (x: 1e300) would break every drawing and export
            raise InputError(f"the mount point ({r.mount.x_m:.6g}, {r.mount.y_m:.6g}) is "
                             f"more than {MAX_MOUNT_OFFSET_M:g} m from its landmark "
                             f"({r.x:.6g}, {r.y:.6g})", source=path,
                             field=f"landmarks[{i}].mount")
        mount = None if r.mount is None else replace(r.mount, site_id=site)
        out.append(replace(r, id=site, mount=mount))
    return Layout(out, layout.meta, layout.source)
