"""Uniqueness maps and tables: the paper's Fig. 3 style picture and a per-state CSV.

References
----------
Meyer-Delius et al., ICRA 2011, Fig. 3: uniqueness per pose projected onto the grid by
minimizing over the orientation; the lighter, the more unique; landmarks highlighted.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lmplace.types import Raster, StateSpace
from lmplace.uniqueness.problem import UniquenessProblem
from lmplace.uniqueness.result import UniquenessResult

__all__ = ["cell_minimum", "draw_uniqueness", "plot_uniqueness", "write_uniqueness_csv"]


def cell_minimum(states: StateSpace, u_n: np.ndarray, raster: Raster) -> np.ndarray:
    """Per working cell the minimum of ``u_n`` over its headings, ``(rows, cols)``; NaN where
    the cell holds no state."""
    out = np.full(raster.size, np.inf)
    np.minimum.at(out, np.asarray(states.cell_ids, dtype=np.int64),
                  np.asarray(u_n, dtype=np.float64))
    out[np.isinf(out)] = np.nan
    return out.reshape(raster.shape)


def draw_uniqueness(ax, map, states: StateSpace, u_n: np.ndarray, landmark_xy=None, *,
                    title: str = "", existing_xy=None, vmax: float | None = None):
    """Paper Fig. 3 style on a matplotlib axis: per cell the minimum ``U_n`` over headings
    (grey, lighter = more unique), walls black, landmarks orange squares, existing ones blue.

    Drawn in the working raster's own axes shifted to its origin (exact when its yaw is 0).
    Returns the image (for a colour bar).
    """
    import matplotlib.pyplot as plt

    grid = map.distance_grid(working=True)
    raster = grid.raster
    image = cell_minimum(states, u_n, raster)
    walls = np.where(grid.obstacle_m == 0, 1.0, np.nan)
    extent = (raster.origin_x_m, raster.origin_x_m + raster.cols * raster.resolution_m,
              raster.origin_y_m, raster.origin_y_m + raster.rows * raster.resolution_m)
    cmap = plt.get_cmap("gray").with_extremes(bad="#d9e2ec")
    top = vmax if vmax is not None else max(float(np.nanmax(image)) if np.isfinite(
        image).any() else 1.0, 1e-12)
    shown = ax.imshow(image, origin="lower", extent=extent, cmap=cmap, vmin=0.0, vmax=top,
                      interpolation="nearest")
    ax.imshow(walls, origin="lower", extent=extent, cmap="binary", vmin=0, vmax=1,
              interpolation="nearest")
    if existing_xy is not None and len(existing_xy):
        ax.scatter(existing_xy[:, 0], existing_xy[:, 1], s=28, marker="s",
                   facecolor="none", edgecolor="#1f77b4", linewidth=1.5, label="existing")
    if landmark_xy is not None and len(landmark_xy):
        ax.scatter(landmark_xy[:, 0], landmark_xy[:, 1], s=22, marker="s", color="#ff7f0e",
                   edgecolor="black", linewidth=0.5, label="landmarks")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=10)
    return shown


def write_uniqueness_csv(problem: UniquenessProblem, result: UniquenessResult,
                         path: str | Path) -> Path:
    """One row per state: ``x, y, theta`` (metres, radians), ``U`` and ``U_n``."""
    path = Path(path)
    st = problem.states
    u, u_n = result.u, result.u_n
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["x", "y", "theta", "U", "U_n"])
        for i in range(len(st)):
            writer.writerow([f"{st.xy[i, 0]:.6f}", f"{st.xy[i, 1]:.6f}", f"{st.theta[i]:.6f}",
                             f"{u[i]:.9g}", f"{u_n[i]:.9g}"])
    return path


def plot_uniqueness(problem: UniquenessProblem, u_n: np.ndarray, path: str | Path, *,
                    landmark_ids: Sequence[int] = (), title: str | None = None,
                    dpi: int = 150) -> Path:
    """Write a PNG of the uniqueness map (paper Fig. 3 style, :func:`draw_uniqueness`)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    raster = problem.map.distance_grid(working=True).raster
    sites = problem.map.candidates()
    at = {int(i): k for k, i in enumerate(sites.ids)}
    landmark_xy = sites.positions[[at[int(i)] for i in landmark_ids]].reshape(-1, 2)
    if title is None:
        title = (f"normalized uniqueness (min over headings), {len(landmark_ids)} landmarks, "
                 f"mean {float(np.mean(u_n)):.3f}")
    if raster.yaw_rad:
        title += f"  (raster frame, yaw {np.degrees(raster.yaw_rad):.1f}°)"
    aspect = raster.rows / max(raster.cols, 1)
    fig, ax = plt.subplots(figsize=(8.0, max(2.0, min(12.0, 8.0 * aspect)) + 0.6))
    shown = draw_uniqueness(ax, problem.map, problem.states, u_n, landmark_xy, vmax=1.0)
    ax.set_title(title, fontsize=9)
    fig.colorbar(shown, ax=ax, fraction=0.03, pad=0.02, label="U_n")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
