"""Localization experiments as pure functions: simulated global localization over random
trajectories (paper VI-A, Fig. 4) and runs on recorded logs (paper VI-C, Fig. 8).

Each function returns values (arrays, rows); the CLI prints and writes them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, SensorModel
from lmplace.localization.mcl import MonteCarloLocalizer
from lmplace.localization.metrics import (
    DEFAULT_RADIUS_M,
    convergence_step,
    fraction_within,
    pose_error,
    rmse,
)
from lmplace.localization.trajectories import Trajectory

#: Position error below which a run counts as localized (convergence, success), metres.
DEFAULT_CONVERGED_M = 1.0


@dataclass(frozen=True)
class RunTrace:
    """Per-update metrics of one filter run (index ``t``: after ``t + 1`` scans).

    ``fraction`` within ``radius_m``, ``error_m`` / ``heading_error_rad`` of the weighted mean
    pose, ``n_eff`` after the correction (before resampling), ``estimates`` ``(T, 3)``.
    """

    fraction: np.ndarray
    error_m: np.ndarray
    heading_error_rad: np.ndarray
    n_eff: np.ndarray
    estimates: np.ndarray
    radius_m: float
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.error_m)

    @property
    def rmse_m(self) -> float:
        return rmse(self.error_m)

    @property
    def max_error_m(self) -> float:
        return float(np.max(self.error_m)) if len(self.error_m) else math.nan

    def convergence(self, threshold_m: float = DEFAULT_CONVERGED_M) -> int | None:
        """Updates until the mean-pose error stays below ``threshold_m`` (metrics module)."""
        return convergence_step(self.error_m, threshold_m)


def run_filter(localizer: MonteCarloLocalizer, true_poses: np.ndarray,
               odometry: np.ndarray, scans: Sequence, *, radius_m: float = DEFAULT_RADIUS_M,
               progress: Callable[[int], None] | None = None) -> RunTrace:
    """Run an initialized localizer over a sequence of (odometry, scan) steps.

    Step ``t`` predicts with ``odometry[t]`` (skipped for ``t = 0``) and corrects with
    ``scans[t]``; the metrics are taken after the step (after resampling).
    """
    import time

    start = time.perf_counter()
    n = len(scans)
    frac = np.empty(n)
    err = np.empty(n)
    herr = np.empty(n)
    neff = np.empty(n)
    est = np.empty((n, 3))
    for t in range(n):
        if t > 0:
            localizer.predict(odometry[t])
        localizer.correct(scans[t])
        neff[t] = localizer.last_n_eff
        est[t] = localizer.estimate()
        err[t], herr[t] = pose_error(est[t], true_poses[t])
        frac[t] = fraction_within(localizer.particles, true_poses[t], radius_m,
                                  localizer.weights)
        if progress is not None:
            progress(t)
    return RunTrace(frac, err, herr, neff, est, radius_m, time.perf_counter() - start)


def global_localization(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int],
                        trajectory: Trajectory, n_particles: int, rng: np.random.Generator, *,
                        radius_m: float = DEFAULT_RADIUS_M, **mcl_options) -> RunTrace:
    """One global-localization run along a simulated trajectory (paper VI-A)."""
    mcl = MonteCarloLocalizer(map, sensor, landmark_ids, **mcl_options)
    mcl.init_global(n_particles, rng)
    return run_filter(mcl, trajectory.poses, trajectory.odometry, trajectory.scans,
                      radius_m=radius_m)


def simulation_rows(traces: Sequence[tuple[int, int, RunTrace]]) -> list[dict]:
    """Tidy rows (one per trajectory, run and step) of simulated runs."""
    rows = []
    for traj, run, tr in traces:
        for t in range(len(tr)):
            rows.append({
                "trajectory": traj, "run": run, "step": t + 1,
                "fraction_within": float(tr.fraction[t]),
                "mean_error_m": float(tr.error_m[t]),
                "heading_error_deg": math.degrees(float(tr.heading_error_rad[t])),
                "n_eff": float(tr.n_eff[t]),
            })
    return rows


def summarize_fraction(rows: Sequence[dict], key: str = "fraction_within"
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(steps, mean, std)`` of ``key`` over trajectories and runs, per step."""
    steps = np.array(sorted({int(r["step"]) for r in rows}))
    by = {s: [] for s in steps}
    for r in rows:
        by[int(r["step"])].append(float(r[key]))
    mean = np.array([np.mean(by[s]) for s in steps])
    std = np.array([np.std(by[s]) for s in steps])
    return steps, mean, std


def log_run(map: MapModel, sensor: SensorModel, log, *, mode: str = "tracking",
            n_particles: int = 5000, rng: np.random.Generator,
            landmark_ids: Sequence[int] = (), init_std=(0.2, 0.2, 0.175),
            radius_m: float = DEFAULT_RADIUS_M,
            progress: Callable[[int], None] | None = None, **mcl_options) -> RunTrace:
    """Run MCL over a recorded log (:class:`lmplace.maps.carmen.CarmenLog`, map frame).

    ``mode="tracking"`` starts with Gaussian particles (``init_std``: metres, metres,
    radians; default 0.2 m and 10°) around the first true pose; ``mode="global"`` spreads
    them uniformly over free space. The log's corrected poses are the ground truth.
    """
    if mode not in ("tracking", "global"):
        raise InputError(f"expected tracking or global, got {mode!r}", field="mode")
    mcl = MonteCarloLocalizer(map, sensor, landmark_ids, **mcl_options)
    if mode == "tracking":
        mcl.init_tracking(log.poses[0], np.asarray(init_std, dtype=float), n_particles, rng)
    else:
        mcl.init_global(n_particles, rng)
    scans = [log.scan(k) for k in range(len(log))]
    trace = run_filter(mcl, log.poses, log.odometry, scans, radius_m=radius_m,
                       progress=progress)
    trace.info.update(mode=mode, particles=n_particles, beams_used=mcl.last_beams,
                      resamples=mcl.n_resamples)
    return trace


def simulate_global(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int], *,
                    n_trajectories: int = 10, n_steps: int = 10, n_particles: int = 10000,
                    runs: int = 1, seed: int = 0, radius_m: float = DEFAULT_RADIUS_M,
                    trajectory_options: dict | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    **mcl_options) -> list[dict]:
    """Global localization along random trajectories (paper VI-A, Fig. 4).

    ``n_trajectories`` trajectories of ``n_steps`` steps (child 0 of ``SeedSequence(seed)``),
    each localized ``runs`` times from uniform particles (run ``j`` of trajectory ``i`` seeded
    by ``SeedSequence([seed, 1, i, j])``). Returns tidy rows (:func:`simulation_rows`).
    ``progress(done, total)`` is called after each run.
    """
    from lmplace.localization.trajectories import random_trajectories

    if runs < 1:
        raise InputError(f"expected an integer >= 1, got {runs}", field="runs")
    traj_seed = np.random.SeedSequence(seed).spawn(1)[0]
    trajs = random_trajectories(map, sensor, landmark_ids, n_trajectories, n_steps,
                                seed=traj_seed, **(trajectory_options or {}))
    traces = []
    total = n_trajectories * runs
    for i, tr in enumerate(trajs):
        for j in range(runs):
            rng = np.random.default_rng(np.random.SeedSequence([seed, 1, i, j]))
            traces.append((i, j, global_localization(map, sensor, landmark_ids, tr,
                                                     n_particles, rng, radius_m=radius_m,
                                                     **mcl_options)))
            if progress is not None:
                progress(len(traces), total)
    return simulation_rows(traces)
