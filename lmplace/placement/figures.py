"""Figures of a placement: uniqueness before/after with landmarks (paper Fig. 3) and the
objective against the number of landmarks (paper Fig. 2)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lmplace.uniqueness.figures import draw_uniqueness  # noqa: E402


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
