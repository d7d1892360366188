"""Forbidden and mountable masks: ROS map images (with YAML) that restrict candidates.

A mask is read like any ROS map (``lmplace.maps.ros.read_ros_map``), as Nav2 reads its keepout
masks: *occupied* (dark) pixels mark the area, free and unknown pixels leave it unmarked.

- forbidden mask: a site whose working cell contains a marked pixel is never a candidate;
- mountable mask: only sites whose working cell contains a marked pixel are candidates.

For occupancy-grid maps the mask must share the map's raster (resolution, size, origin), so a
mask drawn over the map image lines up pixel for pixel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel
from lmplace.types import Raster, Sites


def read_mask(path: Path | str, map: MapModel):
    """Read a mask and check that it lines up with the map."""
    from lmplace.maps.ros import read_ros_map

    mask = read_ros_map(path, check_thresholds=False)
    native = getattr(getattr(map, "grid", None), "raster", None)
    if native is not None:
        _check_alignment(mask.raster, native, path)
    return mask


def _check_alignment(mask: Raster, native: Raster, path) -> None:
    if not np.isclose(mask.resolution_m, native.resolution_m, rtol=1e-9, atol=0):
        raise InputError(f"mask resolution {mask.resolution_m} m does not match the map's "
                         f"{native.resolution_m} m", source=path, field="resolution")
    if mask.shape != native.shape:
        raise InputError(f"mask size {mask.cols}x{mask.rows} px does not match the map's "
                         f"{native.cols}x{native.rows} px", source=path, field="image")
    tol = 0.5 * native.resolution_m
    if (abs(mask.origin_x_m - native.origin_x_m) > tol
            or abs(mask.origin_y_m - native.origin_y_m) > tol
            or abs(mask.yaw_rad - native.yaw_rad) > 1e-6):
        raise InputError(
            f"mask origin ({mask.origin_x_m}, {mask.origin_y_m}, {mask.yaw_rad}) does not match "
            f"the map's ({native.origin_x_m}, {native.origin_y_m}, {native.yaw_rad})",
            source=path, field="origin")


def marked_sites(mask, sites: Sites, cell_size_m: float) -> np.ndarray:
    """Bool ``(N,)``: does the square of side ``cell_size_m`` around each site hold a marked
    (occupied) mask pixel?"""
    raster: Raster = mask.raster
    marked = np.asarray(mask.occupied)
    if len(sites) == 0 or not marked.any():
        return np.zeros(len(sites), dtype=bool)
    # Summed-area table: any marked pixel in a pixel-aligned window, O(1) per site.
    table = np.zeros((raster.rows + 1, raster.cols + 1), dtype=np.int64)
    table[1:, 1:] = marked.astype(np.int64).cumsum(0).cumsum(1)
    local = raster.to_local(sites.positions) / raster.resolution_m
    half = 0.5 * cell_size_m / raster.resolution_m
    # Pixels whose centres fall inside the site's square.
    c0 = np.clip(np.ceil(local[:, 0] - half - 0.5), 0, raster.cols).astype(np.int64)
    c1 = np.clip(np.ceil(local[:, 0] + half - 0.5), 0, raster.cols).astype(np.int64)
    r0 = np.clip(np.ceil(local[:, 1] - half - 0.5), 0, raster.rows).astype(np.int64)
    r1 = np.clip(np.ceil(local[:, 1] + half - 0.5), 0, raster.rows).astype(np.int64)
    count = table[r1, c1] - table[r0, c1] - table[r1, c0] + table[r0, c0]
    return (count > 0) & (c1 > c0) & (r1 > r0)


def allowed_sites(map: MapModel, *, forbidden=None, mountable=None) -> np.ndarray:
    """Site ids allowed as candidates by the masks (already read with :func:`read_mask`)."""
    sites = map.candidates()
    keep = np.ones(len(sites), dtype=bool)
    if forbidden is not None:
        keep &= ~marked_sites(forbidden, sites, map.working_resolution_m)
    if mountable is not None:
        keep &= marked_sites(mountable, sites, map.working_resolution_m)
    return sites.ids[keep]
