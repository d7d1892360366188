"""Localization experiments as pure functions: simulated global localization over random
trajectories (paper VI-A, Fig. 4) and runs on recorded logs (paper VI-C, Fig. 8).

Every run goes through the one trial pipeline of :mod:`lmplace.localization.trials` (the study
runner uses it too); this module adds the loops over trajectories and runs, and the tidy rows.
Each function returns values (arrays, rows); the CLI prints and writes them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Localizer, MapModel, SensorModel
from lmplace.localization.metrics import DEFAULT_RADIUS_M
from lmplace.localization.trajectories import Trajectory
from lmplace.localization.trials import (
    DEFAULT_CONVERGED_M,
    TRACKING_STD,
    RunTrace,
    Step,
    log_trial,
    path_steps,
    path_trial,
    run_localizer,
)

__all__ = ["DEFAULT_CONVERGED_M", "LogLocalization", "RunTrace", "global_localization",
           "localize_log", "log_run", "run_filter",
           "simulate_global", "simulation_rows", "summarize_fraction"]


def run_filter(localizer: Localizer, true_poses: np.ndarray, odometry: np.ndarray,
               scans: Sequence, *, radius_m: float = DEFAULT_RADIUS_M,
               progress: Callable[[int], None] | None = None) -> RunTrace:
    """Run an initialized localizer over arrays of steps (:func:`trials.run_localizer`).

    Step ``t`` predicts with ``odometry[t]`` (skipped for ``t = 0``) and corrects with
    ``scans[t]``; the metrics are taken after the step (after resampling).
    """
    steps = (Step(odometry[t] if t > 0 else None, scans[t], true_poses[t], float(t))
             for t in range(len(scans)))
    return run_localizer(localizer, steps, radius_m=radius_m, progress=progress)


def global_localization(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int],
                        trajectory: Trajectory, n_particles: int, rng: np.random.Generator, *,
                        radius_m: float = DEFAULT_RADIUS_M, **mcl_options) -> RunTrace:
    """One global-localization run along a given simulated trajectory (paper VI-A)."""
    from lmplace.localization.mcl import MonteCarloLocalizer

    mcl = MonteCarloLocalizer(map, sensor, landmark_ids, **mcl_options)
    mcl.init_global(n_particles, rng)
    return run_localizer(mcl, path_steps(trajectory), radius_m=radius_m)


def simulation_rows(traces: Sequence[tuple[int, int, RunTrace]]) -> list[dict]:
    """Tidy rows (one per trajectory, run and step) of simulated runs (the
    :meth:`RunTrace.rows` schema without the estimate columns)."""
    rows = []
    for traj, run, tr in traces:
        for row in tr.rows(trajectory=traj, run=run):
            for key in ("time_s", "x", "y", "theta"):
                row.pop(key)
            rows.append(row)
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
            n_particles: int = 5000, seed: int = 0, landmark_ids: Sequence[int] = (),
            init_std=TRACKING_STD, radius_m: float = DEFAULT_RADIUS_M,
            progress: Callable[[int], None] | None = None, **options) -> RunTrace:
    """MCL over a recorded log (:class:`lmplace.maps.carmen.CarmenLog`, map frame): the study's
    log trial (:func:`lmplace.localization.trials.log_trial`, environment 0, part 0, run 0).

    ``options`` are localizer options plus the trial's ``source``, ``update_min_m``,
    ``update_min_deg``, ``landmark_radius_m``, ``make_localizer``, ``update_rule``.
    """
    trial_keys = ("source", "update_min_m", "update_min_deg", "landmark_radius_m",
                  "make_localizer", "updates", "update_rule")
    trial = {k: options.pop(k) for k in trial_keys if k in options}
    return log_trial(map, sensor, log, landmark_ids=landmark_ids, mode=mode, seed=seed,
                     particles=n_particles, options=options, tracking_std=init_std,
                     radius_m=radius_m, progress=progress, **trial)


@dataclass(frozen=True)
class LogLocalization:
    """One filter run over a recorded log (:func:`localize_log`) with its convergence.

    Attributes
    ----------
    trace : RunTrace
        Per-update metrics.
    n_scans : int
        Scans in the log (``len(trace)`` of them were integrated).
    converged_m : float
        The error the mean pose must stay below to count as converged, metres.
    converged_at : int or None
        Updates until it stays below (:meth:`RunTrace.convergence`); None if it never does.
    """

    trace: RunTrace
    n_scans: int
    converged_m: float
    converged_at: int | None

    @property
    def rmse_after_convergence_m(self) -> float | None:
        """RMSE of the mean-pose error from the update that converged on (None: never)."""
        if not self.converged_at:
            return None
        after = self.trace.error_m[self.converged_at - 1:]
        return float(np.sqrt(np.mean(after ** 2))) if len(after) else None

    def line(self) -> str:
        """``RMSE ... m, max error ... m, converged after n updates (RMSE after convergence
        ... m)``, or ``did not converge (...)``."""
        conv = self.converged_at
        verdict = (f"converged after {conv} update{'s' if conv != 1 else ''}" if conv
                   else f"did not converge (error below {self.converged_m:g} m to the end)")
        after = self.rmse_after_convergence_m
        return (f"RMSE {self.trace.rmse_m:.3f} m, max error {self.trace.max_error_m:.3f} m, "
                f"{verdict}" + (f" (RMSE after convergence {after:.3f} m)"
                                if after is not None else ""))


def localize_log(map: MapModel, sensor: SensorModel, log, *,
                 converged_m: float = DEFAULT_CONVERGED_M, **options) -> LogLocalization:
    """:func:`log_run` over ``log`` and its convergence below ``converged_m`` (what
    ``lmplace localize --log`` reports); ``options`` are those of :func:`log_run`."""
    trace = log_run(map, sensor, log, **options)
    return LogLocalization(trace, len(log), float(converged_m),
                           trace.convergence(converged_m))


def simulate_global(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int], *,
                    n_trajectories: int = 10, n_steps: int = 10, n_particles: int = 10000,
                    runs: int = 1, seed: int = 0, radius_m: float = DEFAULT_RADIUS_M,
                    trajectory_options: dict | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    make_localizer: Callable[..., Localizer] | None = None,
                    **mcl_options) -> list[dict]:
    """Global localization along random trajectories (paper VI-A, Fig. 4).

    Trajectory ``i``, run ``j`` is the study's path trial of environment 0 with the same seed
    (:func:`lmplace.localization.trials.path_trial`). Returns tidy rows
    (:func:`simulation_rows`); ``progress(done, total)`` is called after each run.
    ``make_localizer(map, sensor, ids, **options)`` builds the filter (default
    :class:`~lmplace.localization.mcl.MonteCarloLocalizer`; the CLI passes the factory of the
    ``--localizer`` plugin).
    """
    if runs < 1:
        raise InputError(f"expected an integer >= 1, got {runs}", field="runs")
    traces = []
    total = n_trajectories * runs
    for i in range(n_trajectories):
        for j in range(runs):
            traces.append((i, j, path_trial(
                map, sensor, landmark_ids, seed=seed, trajectory=i, run=j, steps=n_steps,
                particles=n_particles, options=mcl_options,
                trajectory_options=trajectory_options, radius_m=radius_m,
                make_localizer=make_localizer)))
            if progress is not None:
                progress(len(traces), total)
    return simulation_rows(traces)
