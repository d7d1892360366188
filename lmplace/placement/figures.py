"""Figures of a placement: uniqueness before/after with landmarks (paper Fig. 3) and the
objective against the number of landmarks (paper Fig. 2)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmplace.types import Raster, StateSpace  # noqa: E402


def uniqueness_image(states: StateSpace, u_n: np.ndarray, raster: Raster) -> np.ndarray:
    """Per working cell, the minimum normalized uniqueness over headings (NaN: no state)."""
    image = np.full(raster.size, np.inf)
    np.minimum.at(image, states.cell_ids, u_n)
    image[np.isinf(image)] = np.nan
    return image.reshape(raster.shape)


def _extent(raster: Raster) -> tuple[float, float, float, float]:
    # Drawn in the raster's own axes, shifted to its origin (exact when yaw is 0).
    return (raster.origin_x_m, raster.origin_x_m + raster.cols * raster.resolution_m,
            raster.origin_y_m, raster.origin_y_m + raster.rows * raster.resolution_m)


def draw_uniqueness(ax, map, states: StateSpace, u_n: np.ndarray, landmark_xy=None, *,
                    title: str = "", existing_xy=None, vmax: float | None = None):
    """Paper Fig. 3 style: lighter = more unique, walls black, landmarks highlighted."""
    grid = map.distance_grid(working=True)
    raster = grid.raster
    image = uniqueness_image(states, u_n, raster)
    walls = np.where(grid.obstacle_m == 0, 1.0, np.nan)
    extent = _extent(raster)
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


def placement_figure(result, path: Path | str) -> Path:
    """Uniqueness before and after the placement, side by side (``placement.png``)."""
    problem, placement = result.problem, result.placement
    states = problem.uniqueness.states
    existing = problem.positions(placement.existing_ids)
    new = problem.positions(placement.landmark_ids[: placement.stop_count])
    xmin, ymin, xmax, ymax = problem.map.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    vertical = aspect < 0.5
    fig, axes = plt.subplots(2 if vertical else 1, 1 if vertical else 2,
                             figsize=(10, 2 * 4.2 * max(aspect, 0.12) + 1.5) if vertical
                             else (12, 6 * min(max(aspect, 0.3), 1.5) + 1))
    draw_uniqueness(axes[0], problem.map, states, result.before.u_n, existing_xy=existing,
                    title=f"before: avg U_n {result.before.average:.3f}, "
                          f"min {result.before.minimum:.3g}", vmax=1.0)
    shown = draw_uniqueness(axes[1], problem.map, states, result.after.u_n, new,
                            existing_xy=existing, vmax=1.0,
                            title=f"after {len(new)} landmarks ({placement.placer}): avg U_n "
                                  f"{result.after.average:.3f}, min {result.after.minimum:.3g}")
    fig.colorbar(shown, ax=list(axes), shrink=0.8, label="normalized uniqueness (min over "
                                                          "headings)")
    path = Path(path)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def trace_figure(placement, path: Path | str, *, objective_label: str = "average U_n") -> Path:
    """Objective against the number and percentage of landmarks (paper Fig. 2)."""
    trace = placement.objective_trace
    counts = np.arange(len(trace))
    n = max(placement.n_candidates, 1)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(counts, trace, color="black", lw=1.5)
    stop = placement.stop_count
    if stop < len(trace):
        ax.plot([stop], [trace[stop]], "s", color="black", ms=7,
                label=f"stop: {stop} landmarks ({100 * stop / n:.1f} %)")
    best = int(np.nanargmax(trace))
    ax.plot([best], [trace[best]], "o", color="black", ms=7,
            label=f"maximum: {best} landmarks")
    ax.set_xlabel("number of landmarks")
    ax.set_ylabel(f"normalized {objective_label}")
    secondary = ax.secondary_xaxis("top", functions=(lambda k: 100 * k / n,
                                                     lambda p: p * n / 100))
    secondary.set_xlabel("% of candidates")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=9)
    path = Path(path)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path
