"""Landmark layout files: ``landmarks.yaml`` and ``landmarks.csv``.

Both carry one entry per landmark with ``id`` (site id at the working resolution), ``x``, ``y``
(map frame, metres), ``order`` (1 for the first pick; 0 for landmarks that were installed
before) and ``gain`` (objective gain of that pick; empty for existing ones). Reading matches each
position to the nearest site of the map: positions are the truth, ids are only a convenience
(they change with the working resolution). A position farther than half a working cell from
every site (along x or y: outside every site's cell) is an error.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial import cKDTree

from lmplace._io import atomic_write, check_input_file, output_folder, read_text, read_yaml
from lmplace.errors import InputError
from lmplace.interfaces import MapModel

COLUMNS = ("id", "x", "y", "order", "gain")
#: Size bound of a layout file (about 60 bytes a landmark: over 100,000 landmarks).
MAX_LAYOUT_BYTES = 8_000_000


@dataclass(frozen=True)
class LandmarkRecord:
    """One landmark of a layout file."""

    id: int
    x: float
    y: float
    order: int
    gain: float


def layout_records(site_ids: Sequence[int], positions: np.ndarray, *,
                   existing_ids: Sequence[int] = (),
                   gains: Sequence[float] = ()) -> list[LandmarkRecord]:
    """Records for existing landmarks (order 0) followed by new picks (order 1, 2, ...).

    ``positions`` ``(len(existing_ids) + len(site_ids), 2)`` follows the same order.
    """
    records = []
    n_existing = len(existing_ids)
    for k, site in enumerate([*existing_ids, *site_ids]):
        order = 0 if k < n_existing else k - n_existing + 1
        gain = math.nan if k < n_existing or k - n_existing >= len(gains) else \
            float(gains[k - n_existing])
        records.append(LandmarkRecord(int(site), float(positions[k, 0]), float(positions[k, 1]),
                                      order, gain))
    return records


def write_landmarks(records: Sequence[LandmarkRecord], out_dir: Path | str, *,
                    meta: dict | None = None) -> tuple[Path, Path]:
    """Write ``landmarks.yaml`` and ``landmarks.csv`` into ``out_dir``; returns both paths."""
    out_dir = output_folder(out_dir)
    entries = [{"id": r.id, "x": round(r.x, 6), "y": round(r.y, 6), "order": r.order,
                "gain": None if math.isnan(r.gain) else float(r.gain)} for r in records]
    doc = {**(meta or {}), "frame": "map", "landmarks": entries}
    yaml_path = out_dir / "landmarks.yaml"
    with atomic_write(yaml_path) as fh:
        fh.write("# lmplace landmark layout (positions in metres, map frame)\n"
                 + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    csv_path = out_dir / "landmarks.csv"
    with atomic_write(csv_path, newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(COLUMNS)
        for r in records:
            writer.writerow([r.id, f"{r.x:.6f}", f"{r.y:.6f}", r.order,
                             "" if math.isnan(r.gain) else f"{r.gain:.9g}"])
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
