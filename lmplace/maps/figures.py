"""Figures of maps (``lmplace maps show``); matplotlib with the Agg backend."""

from __future__ import annotations

import numpy as np

from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap

__all__ = ["map_figure", "summary_lines"]

# unknown, free, occupied (index = cell value + 1)
_COLOURS = np.array([[0.80, 0.80, 0.80], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])


def _rgb(grid: OccupancyGrid) -> np.ndarray:
    return _COLOURS[grid.cells.astype(np.int64) + 1]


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

    Axes are the map frame in metres when the yaw is 0, else the raster's local frame.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    g, w = map.grid, map.working
    r, wr = g.raster, w.raster
    x0, y0 = (r.origin_x_m, r.origin_y_m) if r.yaw_rad == 0 else (0.0, 0.0)
    extent_n = (x0, x0 + r.cols * r.resolution_m, y0, y0 + r.rows * r.resolution_m)
    extent_w = (x0, x0 + wr.cols * wr.resolution_m, y0, y0 + wr.rows * wr.resolution_m)
    width, height = extent_w[1] - x0, extent_w[3] - y0
    aspect = height / width if width else 1.0
    fig = Figure(figsize=(12, max(3.0, 6 * aspect + 1.5)), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2, sharex=True, sharey=True)
    ax1.imshow(_rgb(g), origin="lower", extent=extent_n, interpolation="nearest")
    ax1.set_title(f"native {r.cols}x{r.rows} @ {r.resolution_m:g} m")
    ax2.imshow(_rgb(g), origin="lower", extent=extent_n, interpolation="nearest", alpha=0.35)
    overlay = np.zeros((*w.shape, 4))
    overlay[w.occupied] = (0.85, 0.1, 0.1, 0.75)
    overlay[w.free] = (0.1, 0.4, 0.9, 0.25)
    ax2.imshow(overlay, origin="lower", extent=extent_w, interpolation="nearest")
    ax2.set_title(f"working {wr.cols}x{wr.rows} @ {wr.resolution_m:g} m "
                  "(red: sites, blue: free)")
    frame = "map frame" if r.yaw_rad == 0 else f"raster frame (yaw {r.yaw_rad:.3g} rad)"
    for ax in (ax1, ax2):
        ax.set_xlabel(f"x [m], {frame}")
    ax1.set_ylabel("y [m]")
    s = map.summary()
    fig.suptitle((title + "\n" if title else "") + "; ".join(summary_lines(s)[2:]), fontsize=10)
    return fig
