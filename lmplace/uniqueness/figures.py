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

from lmplace.uniqueness.problem import UniquenessProblem
from lmplace.uniqueness.result import UniquenessResult

__all__ = ["cell_minimum", "plot_uniqueness", "write_uniqueness_csv"]


def cell_minimum(problem: UniquenessProblem, u_n: np.ndarray) -> np.ndarray:
    """Per working cell the minimum of ``u_n`` over its headings, ``(rows, cols)``; NaN where
    the cell holds no state."""
    raster = problem.map.distance_grid(working=True).raster
    out = np.full(raster.size, np.inf)
    np.minimum.at(out, np.asarray(problem.states.cell_ids, dtype=np.int64),
                  np.asarray(u_n, dtype=np.float64))
    out[np.isinf(out)] = np.nan
    return out.reshape(raster.shape)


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
    """Write a PNG of the uniqueness map (paper Fig. 3 style).

    Each free cell shows the minimum normalized uniqueness over its headings on a grey scale
    (black 0, white 1: lighter is more unique); walls are dark blue, landmarks orange.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    path = Path(path)
    raster = problem.map.distance_grid(working=True).raster
    values = cell_minimum(problem, u_n)
    wall = np.zeros(raster.size, dtype=bool)
    wall[np.asarray(problem.site_ids, dtype=np.int64)] = True
    wall = wall.reshape(raster.shape)
    lm = np.zeros(raster.size, dtype=bool)
    if len(landmark_ids):
        lm[np.asarray(problem.map.site_cells(np.asarray(landmark_ids, dtype=np.int64)))] = True
    lm = lm.reshape(raster.shape)
    w, h = raster.cols * raster.resolution_m, raster.rows * raster.resolution_m
    extent = (raster.origin_x_m, raster.origin_x_m + w, raster.origin_y_m, raster.origin_y_m + h)
    aspect = h / max(w, 1e-9)
    fig_w = 8.0
    fig, ax = plt.subplots(figsize=(fig_w, max(2.0, min(12.0, fig_w * aspect)) + 0.6))
    img = ax.imshow(values, origin="lower", cmap="gray", vmin=0.0, vmax=1.0, extent=extent,
                    interpolation="nearest")
    ax.imshow(np.where(wall & ~lm, 1.0, np.nan), origin="lower",
              cmap=ListedColormap(["#1f3a5f"]), extent=extent, interpolation="nearest")
    ax.imshow(np.where(lm, 1.0, np.nan), origin="lower", cmap=ListedColormap(["#ff7f0e"]),
              extent=extent, interpolation="nearest")
    ax.set_facecolor("#d9d9d9")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title is None:
        title = (f"normalized uniqueness (min over headings), {len(landmark_ids)} landmarks, "
                 f"mean {float(np.mean(u_n)):.3f}")
    if raster.yaw_rad:
        title += f"  (raster frame, yaw {np.degrees(raster.yaw_rad):.1f}°)"
    ax.set_title(title, fontsize=9)
    fig.colorbar(img, ax=ax, fraction=0.03, pad=0.02, label="U_n")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
