"""Figures of a placement: uniqueness before/after with landmarks (paper Fig. 3) and the
objective against the number of landmarks (paper Fig. 2)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmplace._io import save_figure  # noqa: E402
from lmplace.uniqueness.figures import (  # noqa: E402
    draw_uniqueness,
    figure_size,
    uniqueness_colorbar,
)


def placement_figure(result, path: Path | str, *, reduce: str = "mean") -> Path:
    """Uniqueness before and after the placement, one panel above the other
    (``placement.png``): new landmarks numbered in placement order, existing ones cyan, sites
    a mask excludes red; cells show the mean (or ``reduce="min"``: the minimum) of U_n over
    their headings."""
    problem, placement = result.problem, result.placement
    states = problem.uniqueness.states
    existing = problem.positions(placement.existing_ids)
    new = problem.positions(placement.landmark_ids[: placement.stop_count])
    masked = problem.info.get("masked_site_ids")
    what = "mean" if reduce == "mean" else "minimum"
    fig, axes = plt.subplots(2, 1, figsize=figure_size(problem.map.bounds, 2),
                             layout="constrained")
    draw_uniqueness(axes[0], problem.map, states, result.before.u_n, existing_xy=existing,
                    title=f"before: average U_n {result.before.average:.3f}, minimum "
                          f"{result.before.minimum:.3g} (cells: {what} over headings)",
                    vmax=1.0, reduce=reduce, masked_site_ids=masked)
    shown = draw_uniqueness(axes[1], problem.map, states, result.after.u_n, new,
                            existing_xy=existing, vmax=1.0, reduce=reduce,
                            masked_site_ids=masked,
                            title=f"after {len(new)} landmarks ({placement.placer}): average "
                                  f"U_n {result.after.average:.3f}, minimum "
                                  f"{result.after.minimum:.3g}")
    uniqueness_colorbar(fig, shown, list(axes), reduce,
                        masked=masked is not None and len(masked) > 0)
    path = Path(path)
    # "tight" keeps the y label: constrained layout sizes equal-aspect panels to the figure and
    # can leave the label outside it
    save_figure(fig, path, dpi=130, bbox_inches="tight", pad_inches=0.1)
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
    save_figure(fig, path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path
