"""Figures of localization runs: fraction near the truth over time (paper Fig. 4 style) and
mean-pose error over time (paper Fig. 8 style)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def fraction_figure(series: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], *,
                    radius_m: float = 1.5, title: str = ""):
    """Mean ± std of the fraction of particles within ``radius_m`` per step, one line per
    label: ``series[label] = (steps, mean, std)``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (steps, mean, std) in series.items():
        ax.errorbar(steps, mean, yerr=std, marker="o", capsize=3, label=label)
    ax.set_xlabel("time step (measurement updates)")
    ax.set_ylabel(f"fraction of particles within {radius_m:g} m")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    if len(series) > 1:
        ax.legend()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def error_figure(errors: Mapping[str, Sequence[float]], *, title: str = "",
                 converged_at: Mapping[str, int | None] | None = None):
    """Euclidean error of the mean pose per update, one line per label."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for label, err in errors.items():
        t = np.arange(1, len(err) + 1)
        (line,) = ax.plot(t, err, lw=1, label=label)
        step = (converged_at or {}).get(label)
        if step is not None:
            ax.axvline(step, color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("time step (scans)")
    ax.set_ylabel("error of the mean pose [m]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    if len(errors) > 1:
        ax.legend()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig
