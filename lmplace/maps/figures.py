"""Figures of maps (``lmplace maps show``); matplotlib with the Agg backend."""

from __future__ import annotations

import numpy as np

from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap

__all__ = ["map_figure", "raster_imshow", "set_raster_limits", "summary_lines"]

# unknown, free, occupied (index = cell value + 1)
_COLOURS = np.array([[0.80, 0.80, 0.80], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])


def _rgb(grid: OccupancyGrid) -> np.ndarray:
    return _COLOURS[grid.cells.astype(np.int64) + 1]


def raster_imshow(ax, image: np.ndarray, raster, **imshow_kw):
    """Draw a per-cell ``image`` ``(rows, cols[, channels])`` of ``raster`` on ``ax`` in the
    **map frame**, whatever the raster's yaw (docs/design.md, section 3).

    The image is laid out on the raster's local frame (``extent`` ``0..cols·res, 0..rows·res``)
    and placed by the affine transform of the raster's origin and yaw, so points given in the map
    frame (landmarks, mount points, poses) land on their cells. Returns the ``AxesImage``.
    Autoscaling does not see through the transform: call :func:`set_raster_limits`.
    """
    from matplotlib.transforms import Affine2D

    w, h = raster.cols * raster.resolution_m, raster.rows * raster.resolution_m
    imshow_kw.setdefault("interpolation", "nearest")
    shown = ax.imshow(image, origin="lower", extent=(0.0, w, 0.0, h), **imshow_kw)
    place = Affine2D().rotate(raster.yaw_rad).translate(raster.origin_x_m, raster.origin_y_m)
    shown.set_transform(place + ax.transData)
    return shown


def set_raster_limits(ax, raster, *, margin_m: float = 0.0) -> None:
    """Axis limits: the raster's axis-aligned bounds in the map frame, equal aspect."""
    xmin, ymin, xmax, ymax = raster.bounds()
    ax.set_aspect("equal")
    ax.set_xlim(xmin - margin_m, xmax + margin_m)
    ax.set_ylim(ymin - margin_m, ymax + margin_m)


def summary_lines(summary: dict) -> list[str]:
    """Human-readable lines of :meth:`OccupancyGridMap.summary`."""
    nr, nc = summary["native_shape"]
    wr, wc = summary["working_shape"]
    return [
        f"native: {nc} x {nr} cells at {summary['native_resolution_m']:g} m "
        f"(occupied {summary['native_occupied']}, free {summary['native_free']}, "
        f"unknown {summary['native_unknown']})",
        f"working: {wc} x {wr} cells at {summary['working_resolution_m']:g} m",
        f"free working cells: {summary['working_free']}",
        f"states at {summary['n_theta']} headings: {summary['states']}",
        f"occupied working cells (sites): {summary['sites']}",
    ]


def map_figure(map: OccupancyGridMap, *, title: str | None = None):
    """Two panels: the native map, and the working grid over it. Returns the Figure.

    Axes are the map frame in metres (a map whose origin has a yaw is drawn rotated, so map-frame
    coordinates read off the axes; :func:`raster_imshow`).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    g, w = map.grid, map.working
    r, wr = g.raster, w.raster
    xmin, ymin, xmax, ymax = r.bounds()
    width, height = xmax - xmin, ymax - ymin
    aspect = height / width if width else 1.0
    fig = Figure(figsize=(12, max(3.0, 6 * aspect + 1.5)), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2, sharex=True, sharey=True)
    raster_imshow(ax1, _rgb(g), r)
    ax1.set_title(f"native {r.cols}x{r.rows} @ {r.resolution_m:g} m")
    raster_imshow(ax2, _rgb(g), r, alpha=0.35)
    overlay = np.zeros((*w.shape, 4))
    overlay[w.occupied] = (0.85, 0.1, 0.1, 0.75)
    overlay[w.free] = (0.1, 0.4, 0.9, 0.25)
    raster_imshow(ax2, overlay, wr)
    ax2.set_title(f"working {wr.cols}x{wr.rows} @ {wr.resolution_m:g} m "
                  "(red: sites, blue: free)")
    frame = "map frame" if r.yaw_rad == 0 else f"map frame, origin yaw {r.yaw_rad:.3g} rad"
    for ax in (ax1, ax2):
        set_raster_limits(ax, r)
        ax.set_xlabel(f"x [m], {frame}")
    ax1.set_ylabel("y [m]")
    s = map.summary()
    fig.suptitle((title + "\n" if title else "") + "; ".join(summary_lines(s)[2:]), fontsize=10)
    return fig
