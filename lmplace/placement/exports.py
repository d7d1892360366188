"""Exports of mount points that robot software reads (docs/installing.md).

- :func:`marker_array`: a ``visualization_msgs/msg/MarkerArray`` (ROS 2 field names; the same
  names as ROS 1 except ``lifetime``/``stamp`` use ``sec``/``nanosec``) as a plain mapping, written
  as YAML or JSON by :func:`write_marker_array`: per landmark a ``CUBE`` for the stripe (x: its
  thickness along the normal, y: its width along the wall, z: its vertical extent, centred at
  the mount point at the laser height, x axis along the outward normal), an ``ARROW`` along the
  normal and a ``TEXT_VIEW_FACING`` label with the landmark's number. ``ros2 topic pub --once
  /landmarks visualization_msgs/msg/MarkerArray "$(cat markers.yaml)"`` shows them in RViz.
- :func:`mount_mask`: a ROS map_server mask on the native raster whose occupied pixels are the
  mount pixels (the occupied pixel behind each mount point, plus every pixel within
  ``radius_m``); usable as a Nav2 keepout / costmap filter mask (``mode: trinary``, occupied =
  100) or as ``lmplace place --mask-forbidden`` to keep a later run off the installed sites.
- :func:`geojson`: a GeoJSON ``FeatureCollection`` in the **map frame** (metres, not WGS 84; the
  ``frame`` member says so): per landmark a ``Point`` at the mount point and a ``LineString``
  along the stripe, with the mount fields as properties.

Stripe positions may be slid along the wall from the mount point (``offsets_m``, as the sheet
does where a wall end is nearer than half the stripe).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from lmplace.maps.grid import FREE, OCCUPIED, OccupancyGrid
from lmplace.placement.mounts import MountPoint

__all__ = ["MARKER", "finite_json", "geojson", "marker_array", "mount_mask", "mount_pixels",
           "quaternion_from_yaw", "write_geojson", "write_marker_array"]

#: ``visualization_msgs/Marker`` type and action constants used here.
MARKER = {"ARROW": 0, "CUBE": 1, "TEXT_VIEW_FACING": 9, "ADD": 0}
STRIPE_THICKNESS_M = 0.01


def _tangent(m: MountPoint) -> tuple[float, float]:
    """Along the wall, to the right of a person facing it."""
    return (-m.normal_y, m.normal_x)


def quaternion_from_yaw(yaw_rad: float) -> dict:
    """``geometry_msgs/Quaternion`` of a rotation by ``yaw_rad`` about z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw_rad), "w": math.cos(0.5 * yaw_rad)}


def _marker(kind: str, ns: str, marker_id: int, frame_id: str, position, yaw_rad: float,
            scale, color, text: str = "") -> dict:
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
        "ns": ns, "id": int(marker_id), "type": MARKER[kind], "action": MARKER["ADD"],
        "pose": {"position": {"x": float(position[0]), "y": float(position[1]),
                              "z": float(position[2])},
                 "orientation": quaternion_from_yaw(yaw_rad)},
        "scale": {"x": float(scale[0]), "y": float(scale[1]), "z": float(scale[2])},
        "color": {"r": float(color[0]), "g": float(color[1]), "b": float(color[2]),
                  "a": float(color[3])},
        "lifetime": {"sec": 0, "nanosec": 0},  # 0: forever
        "frame_locked": False, "points": [], "colors": [], "text": text,
        "mesh_resource": "", "mesh_use_embedded_materials": False,
    }


def marker_array(mounts: Sequence[MountPoint | None], *, frame_id: str = "map",
                 ns: str = "lmplace", numbers: Sequence[int] | None = None,
                 offsets_m: Sequence[float] | None = None) -> dict:
    """``visualization_msgs/MarkerArray`` of the mount points (module docstring).

    ``numbers`` label the landmarks (default 1, 2, ...); ``None`` mounts are skipped. Marker ids
    are the numbers, in three namespaces ``{ns}/stripe``, ``{ns}/normal``, ``{ns}/label``.
    ``offsets_m`` slide each stripe along the wall (to the right of a person facing it) from its
    mount point, as the sheet does near wall ends.
    """
    numbers = list(numbers) if numbers is not None else list(range(1, len(mounts) + 1))
    offsets_m = list(offsets_m) if offsets_m is not None else [0.0] * len(mounts)
    markers = []
    for number, m, offset in zip(numbers, mounts, offsets_m, strict=True):
        if m is None:
            continue
        yaw = m.yaw_rad
        base = (m.x_m, m.y_m, m.height_m)
        tx, ty = _tangent(m)
        centre = (m.x_m + 0.5 * STRIPE_THICKNESS_M * m.normal_x + offset * tx,
                  m.y_m + 0.5 * STRIPE_THICKNESS_M * m.normal_y + offset * ty, m.height_m)
        markers.append(_marker("CUBE", f"{ns}/stripe", number, frame_id, centre, yaw,
                               (STRIPE_THICKNESS_M, m.width_m, m.stripe_height_m),
                               (1.0, 0.55, 0.0, 1.0)))
        markers.append(_marker("ARROW", f"{ns}/normal", number, frame_id, base, yaw,
                               (0.5, 0.04, 0.08), (0.1, 0.4, 1.0, 1.0)))
        markers.append(_marker("TEXT_VIEW_FACING", f"{ns}/label", number, frame_id,
                               (m.x_m + 0.3 * m.normal_x, m.y_m + 0.3 * m.normal_y,
                                m.height_m + 0.3), 0.0, (0.0, 0.0, 0.25),
                               (0.0, 0.0, 0.0, 1.0), text=str(number)))
    return {"markers": markers}


def finite_json(value):
    """``value`` with every non-finite float replaced by ``None`` (JSON ``null``), so the
    strict encoder never writes bare ``NaN``/``Infinity`` (invalid JSON, docs/reliability.md);
    a GeoJSON property such as an unknown ``range_m`` becomes null."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _dump_json(doc: dict) -> str:
    return json.dumps(finite_json(doc), indent=1, allow_nan=False) + "\n"


def write_marker_array(array: dict, path: Path | str) -> Path:
    """Write a MarkerArray mapping as JSON (``.json``) or YAML (anything else), atomically;
    only finite numbers are written."""
    from lmplace._io import write_text_atomic

    path = Path(path)
    if path.suffix.lower() == ".json":
        write_text_atomic(path, _dump_json(array))
    else:
        write_text_atomic(path, yaml.safe_dump(finite_json(array), sort_keys=False,
                                               default_flow_style=None))
    return path


def mount_pixels(grid: OccupancyGrid, mounts: Sequence[MountPoint | None]) -> np.ndarray:
    """``(L, 2)`` ``(row, col)`` of the occupied pixel behind each mount point (``-1`` rows for
    ``None`` mounts or points that are not in front of an occupied pixel)."""
    r = grid.raster
    out = np.full((len(mounts), 2), -1, dtype=np.int64)
    for i, m in enumerate(mounts):
        if m is None:
            continue
        behind = np.array([m.x_m, m.y_m]) - 0.25 * r.resolution_m * np.array([m.normal_x,
                                                                               m.normal_y])
        row, col, inside = r.cell_of(behind)
        if inside and grid.cells[row, col] == OCCUPIED:
            out[i] = (row, col)
    return out


def mount_mask(grid: OccupancyGrid, mounts: Sequence[MountPoint | None], *,
               radius_m: float = 0.0) -> OccupancyGrid:
    """Mask on ``grid``'s raster: occupied at the mount pixels (and within ``radius_m`` of each
    mount point), free elsewhere."""
    r = grid.raster
    marked = np.zeros(grid.shape, dtype=bool)
    px = mount_pixels(grid, mounts)
    ok = px[:, 0] >= 0
    marked[px[ok, 0], px[ok, 1]] = True
    if radius_m > 0:
        rows, cols = np.mgrid[0:r.rows, 0:r.cols]
        centres = r.to_map(np.stack([(cols + 0.5) * r.resolution_m,
                                     (rows + 0.5) * r.resolution_m], -1))
        for m in mounts:
            if m is not None:
                marked |= np.hypot(centres[..., 0] - m.x_m, centres[..., 1] - m.y_m) <= radius_m
    return OccupancyGrid(np.where(marked, OCCUPIED, FREE).astype(np.int8), r)


def geojson(mounts: Sequence[MountPoint | None], *, numbers: Sequence[int] | None = None,
            extra: Sequence[dict] | None = None,
            offsets_m: Sequence[float] | None = None) -> dict:
    """GeoJSON ``FeatureCollection`` of the mounts in the map frame (module docstring);
    ``offsets_m`` as in :func:`marker_array`."""
    numbers = list(numbers) if numbers is not None else list(range(1, len(mounts) + 1))
    extra = list(extra) if extra is not None else [{}] * len(mounts)
    offsets_m = list(offsets_m) if offsets_m is not None else [0.0] * len(mounts)
    features = []
    for number, m, more, offset in zip(numbers, mounts, extra, offsets_m, strict=True):
        if m is None:
            continue
        props = {"number": int(number), "site_id": int(m.site_id), **m.as_dict(), **more}
        props.pop("x")
        props.pop("y")
        tx, ty = _tangent(m)
        h = 0.5 * m.width_m
        cx, cy = m.x_m + offset * tx, m.y_m + offset * ty
        features.append({"type": "Feature", "id": f"landmark-{number}",
                         "geometry": {"type": "Point", "coordinates": [m.x_m, m.y_m]},
                         "properties": {**props, "part": "mount"}})
        features.append({"type": "Feature", "id": f"stripe-{number}",
                         "geometry": {"type": "LineString",
                                      "coordinates": [[cx - h * tx, cy - h * ty],
                                                      [cx + h * tx, cy + h * ty]]},
                         "properties": {"number": int(number), "part": "stripe"}})
    return {"type": "FeatureCollection", "frame": "map", "units": "m", "features": features}


def write_geojson(collection: dict, path: Path | str) -> Path:
    """Write a FeatureCollection as strict JSON (non-finite properties as null), atomically."""
    from lmplace._io import write_text_atomic

    path = Path(path)
    write_text_atomic(path, _dump_json(collection))
    return path
