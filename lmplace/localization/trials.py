"""One trial pipeline: a trial is a source of (odometry, scan, truth) steps, and one runner drives
a :class:`~lmplace.interfaces.Localizer` through them.

Sources
-------
:func:`path_steps`
    A simulated random path (:mod:`lmplace.localization.trajectories`): scans from
    ``sensor.simulate`` with the layout's landmarks.
:func:`log_steps`
    A recorded CARMEN log (paper VI-C). The Radish logs carry no reflectivity, so landmarks are
    *simulated on the real scans* (:func:`detect_landmarks`): a real beam whose endpoint,
    computed from the log's corrected pose (the ground truth), falls within
    ``landmark_radius_m`` of a placed landmark's position (the centre of its working cell) is a
    landmark beam; every other beam is a plain range. The detections then get false negatives
    and positives at the sensor's rates, drawn from the trial's own generator. The ranges are
    the real ones. ``source="sim"`` replaces the scans by ``sensor.simulate`` at the true poses.
    The filter integrates a scan when odometry says the robot moved ``update_min_m`` or turned
    ``update_min_deg`` since the last integrated scan (AMCL's ``update_min_d`` /
    ``update_min_a``; :func:`update_indices`), composing the increments in between.

:func:`run_localizer` is the runner; :func:`path_trial` and :func:`log_trial` build a trial from
its seed words and run it. ``lmplace localize`` and the study runner both call these, so a
``localize`` run equals the study trial with the same seed (environment 0, run 0, part 0).

Seeds: a path trial draws its path, odometry and scans from ``(seed, env, trajectory)`` and its
filter from ``(seed, env, trajectory, 1 + run)``; a log trial draws detections from
``(seed, env, mode, part, run, 100 + source)`` and its filter from ``(seed, env, mode, part, run,
300)``. None depends on the layout, so layouts are compared on the same draws (paired design).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from lmplace.errors import InputError, LmplaceWarning
from lmplace.interfaces import Localizer, MapModel, SensorModel
from lmplace.localization.metrics import (
    DEFAULT_RADIUS_M,
    convergence_step,
    fraction_within,
    pose_error,
    rmse,
)
from lmplace.localization.motion import compose_pose
from lmplace.types import Scan

__all__ = ["DEFAULT_CONVERGED_M", "LOG_MODES", "LOG_SOURCES", "TRACKING_STD", "RunTrace", "Step",
           "UPDATE_RULES", "composed_odometry", "detect_landmarks", "landmark_positions",
           "log_steps", "log_update_indices",
           "log_sensor_options", "log_trial", "part_starts", "path_steps", "path_trial",
           "run_localizer", "trial_rng", "update_indices"]

#: Position error below which a run counts as localized (convergence, success), metres.
DEFAULT_CONVERGED_M = 1.0
#: Modes and scan sources of log trials (their index enters the seed).
LOG_MODES = ("global", "tracking")
LOG_SOURCES = ("real", "sim")
#: Standard deviation of the tracking start around the first true pose (m, m, rad: 10°).
TRACKING_STD = (0.2, 0.2, 0.175)


def trial_rng(*words: int) -> np.random.Generator:
    """The generator of a trial's seed words."""
    return np.random.default_rng(np.random.SeedSequence([int(w) for w in words]))


@dataclass(frozen=True)
class Step:
    """One step of a trial: predict with ``odometry`` (None at the start), correct with
    ``scan``; ``truth`` is the true pose after it, ``time_s`` its time since the start."""

    odometry: np.ndarray | None
    scan: Scan
    truth: np.ndarray
    time_s: float = math.nan


@dataclass(frozen=True)
class RunTrace:
    """Per-update metrics of one filter run (index ``t``: after ``t + 1`` scans).

    ``fraction`` within ``radius_m``, ``error_m`` / ``heading_error_rad`` of the weighted mean
    pose, ``n_eff`` after the correction (before resampling; NaN if the localizer does not
    report it), ``estimates`` ``(T, 3)``, ``landmark_beams`` per scan, ``time_s`` per step.
    """

    fraction: np.ndarray
    error_m: np.ndarray
    heading_error_rad: np.ndarray
    n_eff: np.ndarray
    estimates: np.ndarray
    radius_m: float
    seconds: float = 0.0
    info: dict = field(default_factory=dict)
    landmark_beams: np.ndarray | None = None
    time_s: np.ndarray | None = None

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

    def rows(self, **constant) -> list[dict]:
        """One row per step, the schema of every results CSV: ``constant`` columns first, then
        ``step, fraction_within, error_m, heading_error_deg, n_eff, landmark_beams, time_s, x,
        y, theta``."""
        n = len(self)
        beams = self.landmark_beams if self.landmark_beams is not None else np.zeros(n, int)
        times = self.time_s if self.time_s is not None else np.full(n, math.nan)
        return [{**constant, "step": t + 1, "fraction_within": float(self.fraction[t]),
                 "error_m": float(self.error_m[t]),
                 "heading_error_deg": math.degrees(float(self.heading_error_rad[t])),
                 "n_eff": float(self.n_eff[t]), "landmark_beams": int(beams[t]),
                 "time_s": float(times[t]), "x": float(self.estimates[t, 0]),
                 "y": float(self.estimates[t, 1]), "theta": float(self.estimates[t, 2])}
                for t in range(n)]


def run_localizer(localizer: Localizer, steps: Iterable[Step], *,
                  radius_m: float = DEFAULT_RADIUS_M,
                  progress: Callable[[int], None] | None = None) -> RunTrace:
    """Drive an initialized localizer through ``steps``; metrics after each step.

    ``progress(t)`` is called after step ``t`` (0-based).
    """
    start = time.perf_counter()
    frac, err, herr, neff, est, beams, times = [], [], [], [], [], [], []
    for t, step in enumerate(steps):
        localizer.step(step.odometry, step.scan)
        estimate = np.asarray(localizer.estimate(), dtype=np.float64)
        e, h = pose_error(estimate, step.truth)
        est.append(estimate)
        err.append(e)
        herr.append(h)
        frac.append(fraction_within(localizer.particles, step.truth, radius_m,
                                    localizer.weights))
        neff.append(float(localizer.diagnostics().get("n_eff", math.nan)))
        beams.append(int(np.count_nonzero(step.scan.landmark)))
        times.append(float(step.time_s))
        if progress is not None:
            progress(t)
    return RunTrace(np.asarray(frac, float), np.asarray(err, float), np.asarray(herr, float),
                    np.asarray(neff, float), np.asarray(est, float).reshape(-1, 3), radius_m,
                    time.perf_counter() - start, landmark_beams=np.asarray(beams, np.int64),
                    time_s=np.asarray(times, float))


def _make_localizer(map, sensor, ids, make_localizer, options) -> Localizer:
    if make_localizer is None:
        from lmplace.localization.mcl import MonteCarloLocalizer

        return MonteCarloLocalizer(map, sensor, ids, **options)
    return make_localizer(map, sensor, ids, **options)


# -- simulated paths ---------------------------------------------------------------------------

def path_steps(trajectory) -> Iterator[Step]:
    """The steps of a simulated :class:`~lmplace.localization.trajectories.Trajectory`."""
    for t in range(len(trajectory)):
        yield Step(trajectory.odometry[t] if t > 0 else None, trajectory.scans[t],
                   trajectory.poses[t], float(t))


def path_trial(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int], *, seed: int,
               env_index: int = 0, trajectory: int = 0, run: int = 0, steps: int = 10,
               particles: int = 10000, options: dict | None = None,
               trajectory_options: dict | None = None, radius_m: float = DEFAULT_RADIUS_M,
               make_localizer: Callable[..., Localizer] | None = None) -> RunTrace:
    """Global localization from uniform particles along random path ``trajectory`` (paper VI-A).

    ``options`` are the localizer's (resolve presets first:
    :func:`lmplace.localization.presets.preset_options`); ``make_localizer(map, sensor, ids,
    **options)`` builds it (default :class:`~lmplace.localization.mcl.MonteCarloLocalizer`).
    """
    from lmplace.localization.trajectories import random_trajectory

    ids = np.asarray(landmark_ids, dtype=np.int64)
    # The path and odometry are drawn before the scans, so every layout gets the same ones.
    path = random_trajectory(map, sensor, ids, steps, trial_rng(seed, env_index, trajectory),
                             **(trajectory_options or {}))
    localizer = _make_localizer(map, sensor, ids, make_localizer, options or {})
    localizer.init_global(particles, trial_rng(seed, env_index, trajectory, 1 + run))
    return run_localizer(localizer, path_steps(path), radius_m=radius_m)


# -- recorded logs -----------------------------------------------------------------------------

def detect_landmarks(scan: Scan, pose, landmark_xy: np.ndarray, radius_m: float,
                     rng: np.random.Generator, *, false_negative_rate: float = 0.0,
                     false_positive_rate: float = 0.0,
                     max_range_m: float = math.inf) -> Scan:
    """Landmark flags for a real scan (module docstring).

    Parameters
    ----------
    scan : Scan
        The real scan (ranges ``inf`` for no return; its landmark flags are ignored).
    pose : array_like, shape (3,)
        The true pose the scan was taken from (map frame).
    landmark_xy : ndarray, shape (L, 2)
        Positions of the installed landmarks.
    radius_m : float
        A beam whose endpoint lies within this distance of a landmark is a landmark beam.
    rng : numpy.random.Generator
        One uniform draw per beam (always, so layouts share the draws).
    false_negative_rate, false_positive_rate : float
        A landmark beam is reported plain with the first probability, a plain beam with a return
        within ``max_range_m`` as a landmark with the second.
    max_range_m : float
        Beams longer than this are never flagged.

    Returns
    -------
    Scan
        The same ranges and bearings with the simulated detections.
    """
    r = np.asarray(scan.ranges, dtype=np.float64)
    b = np.asarray(scan.bearings_rad, dtype=np.float64)
    x, y, th = (float(v) for v in np.asarray(pose, dtype=np.float64)[:3])
    returned = np.isfinite(r) & (r > 0) & (r <= max_range_m)
    u = rng.random(len(r))
    truth = np.zeros(len(r), dtype=bool)
    lm = np.asarray(landmark_xy, dtype=np.float64).reshape(-1, 2)
    if len(lm) and returned.any():
        rr = np.where(returned, r, 0.0)
        ex = x + rr * np.cos(th + b)
        ey = y + rr * np.sin(th + b)
        d2 = (ex[:, None] - lm[None, :, 0]) ** 2 + (ey[:, None] - lm[None, :, 1]) ** 2
        truth = returned & (d2.min(axis=1) <= radius_m * radius_m)
    reported = np.where(truth, u >= false_negative_rate,
                        returned & (u < false_positive_rate))
    return Scan(r, reported, b, scan.hit_ids)


def update_indices(odometry: np.ndarray, min_m: float, min_deg: float) -> np.ndarray:
    """Scans to integrate: 0, then each scan at which the odometry composed since the last
    integrated one reaches ``min_m`` metres or ``min_deg`` degrees."""
    keep = [0]
    acc = np.zeros(3)
    min_rad = math.radians(min_deg)
    for k in range(1, len(odometry)):
        acc = compose_pose(acc, odometry[k])
        if math.hypot(acc[0], acc[1]) >= min_m or abs(acc[2]) >= min_rad:
            keep.append(k)
            acc = np.zeros(3)
    return np.asarray(keep, dtype=np.int64)


#: Update triggers of log trials: lmplace's distance rule or nav2's per-axis rule.
UPDATE_RULES = ("distance", "nav2")


def log_update_indices(log, min_m: float, min_deg: float, rule: str = "distance"
                       ) -> np.ndarray:
    """The scans of ``log`` a trial integrates: :func:`update_indices` (``"distance"``) or
    nav2's trigger (``"nav2"``, :func:`lmplace.localization.amcl.nav2_update_indices`) on the
    odometry chained from the first scan's heading in the odometry frame."""
    if rule == "distance":
        return update_indices(log.odometry, min_m, min_deg)
    from lmplace.localization.amcl import nav2_update_indices

    heading = float(log.odom_poses[0, 2]) - float(getattr(log, "odom_yaw_rad", 0.0))
    return nav2_update_indices(log.odometry, min_m, math.radians(min_deg), heading)


def composed_odometry(odometry: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Increments between consecutive integrated scans ``idx`` (row 0 is zero)."""
    out = np.zeros((len(idx), 3))
    for i in range(1, len(idx)):
        acc = np.zeros(3)
        for k in range(int(idx[i - 1]) + 1, int(idx[i]) + 1):
            acc = compose_pose(acc, odometry[k])
        out[i] = acc
    return out


def part_starts(n_updates: int, parts: int, steps: int) -> list[int]:
    """First update of each global-localization part (equal parts of the update list)."""
    starts = [int(p * n_updates // parts) for p in range(parts)]
    return [min(s, max(n_updates - steps, 0)) for s in starts]


def landmark_positions(map: MapModel, landmark_ids: Sequence[int]) -> np.ndarray:
    """Map-frame positions ``(L, 2)`` of landmark sites."""
    ids = np.asarray(landmark_ids, dtype=np.int64)
    if not len(ids):
        return np.zeros((0, 2))
    sites = map.candidates()
    order = np.argsort(sites.ids)
    return np.asarray(sites.positions)[order[np.searchsorted(sites.ids[order], ids)]]


def log_sensor_options(sensor_options: dict, n_beams: int, fov_deg: float,
                       max_range_m: float | None) -> dict:
    """The sensor of a log's scans: the log's beams and field of view, the given model."""
    out = {**sensor_options, "n_beams": int(n_beams), "fov_deg": float(fov_deg)}
    if max_range_m is not None:
        out["max_range_m"] = float(max_range_m)
    return out


def log_steps(log, idx: np.ndarray, *, map: MapModel, sensor: SensorModel,
              landmark_ids: Sequence[int], rng: np.random.Generator, source: str = "real",
              landmark_radius_m: float = 0.4) -> Iterator[Step]:
    """The steps of a log at the integrated scans ``idx`` (module docstring).

    ``source="real"``: the log's scans with detections simulated by :func:`detect_landmarks`
    (rates and range limit of ``sensor``); ``"sim"``: ``sensor.simulate`` at the true poses.
    """
    if source not in LOG_SOURCES:
        raise InputError(f"expected one of {', '.join(LOG_SOURCES)}, got {source!r}",
                         field="source")
    ids = np.asarray(landmark_ids, dtype=np.int64)
    lm_xy = landmark_positions(map, ids)
    odometry = composed_odometry(log.odometry, idx)
    t0 = float(log.timestamps[0])
    for t, k in enumerate(np.asarray(idx, dtype=np.int64)):
        truth = log.poses[k]
        if source == "real":
            scan = detect_landmarks(log.scan(int(k)), truth, lm_xy, landmark_radius_m, rng,
                                    false_negative_rate=sensor.false_negative_rate,
                                    false_positive_rate=sensor.false_positive_rate,
                                    max_range_m=sensor.max_range_m)
        else:
            scan = sensor.simulate(map, ids, truth, rng)
        yield Step(odometry[t] if t > 0 else None, scan, truth, float(log.timestamps[k]) - t0)


def log_trial(map: MapModel, sensor: SensorModel, log, *, landmark_ids: Sequence[int] = (),
              mode: str = "tracking", source: str = "real", seed: int = 0, env_index: int = 0,
              part: int = 0, run: int = 0, parts: int = 1, steps: int | None = None,
              particles: int = 5000, options: dict | None = None,
              updates: np.ndarray | None = None, update_min_m: float = 0.5,
              update_min_deg: float = 30.0, landmark_radius_m: float = 0.4,
              tracking_std=TRACKING_STD, radius_m: float = DEFAULT_RADIUS_M,
              make_localizer: Callable[..., Localizer] | None = None,
              progress: Callable[[int], None] | None = None,
              update_rule: str | None = None) -> RunTrace:
    """One filter run on a log (paper VI-C, Fig. 6-8); the log's corrected poses are the truth.

    ``mode="tracking"``: one run over the whole log from Gaussian particles (``tracking_std``)
    around the first true pose. ``mode="global"``: the updates are cut into ``parts`` equal
    parts; part ``part`` starts from uniform particles at its first update and runs ``steps``
    updates (all the rest when None). ``updates``: the integrated scans (default
    :func:`update_indices` of ``update_min_m`` / ``update_min_deg``, or with ``update_rule
    = "nav2"`` nav2's trigger, :func:`lmplace.localization.amcl.nav2_update_indices`: more than
    the distance along the odometry frame's x or y, or more than the turn). ``update_rule=None``
    picks ``"nav2"`` when the filter runs one of nav2's motion models (``--amcl-params``,
    ``--preset amcl``), else ``"distance"``. ``trace.info`` gets ``updates`` (the scan indices
    used) and ``update_rule``.
    """
    if mode not in LOG_MODES:
        raise InputError(f"expected one of {', '.join(LOG_MODES)}, got {mode!r}", field="mode")
    if source not in LOG_SOURCES:
        raise InputError(f"expected one of {', '.join(LOG_SOURCES)}, got {source!r}",
                         field="source")
    if update_rule is None:
        from lmplace.localization.motion import AMCL_MOTION_MODELS

        nav2 = str((options or {}).get("motion_model", "thrun")) in AMCL_MOTION_MODELS
        update_rule = "nav2" if nav2 else "distance"
    if update_rule not in UPDATE_RULES:
        raise InputError(f"expected one of {', '.join(UPDATE_RULES)}, got {update_rule!r}",
                         field="update_rule")
    if updates is None:
        updates = log_update_indices(log, update_min_m, update_min_deg, update_rule)
    motion_model = str((options or {}).get("motion_model", "thrun"))
    if motion_model in ("nav2-differential", "nav2-omni"):
        from lmplace.localization.amcl import sparse_log_message
        from lmplace.localization.motion import DEFAULT_ALPHAS

        message = sparse_log_message(log.odometry, update_min_m,
                                     (options or {}).get("alphas", DEFAULT_ALPHAS),
                                     source=str(getattr(log, "source", "log")))
        if message:
            warnings.warn(message, LmplaceWarning, stacklevel=2)
    if mode == "global":
        n = len(updates) if steps is None else steps
        first = part_starts(len(updates), parts, n)[part]
        idx = updates[first:first + n]
    else:
        idx = updates
    words = (seed, env_index, LOG_MODES.index(mode), part, run)
    scan_rng = trial_rng(*words, 100 + LOG_SOURCES.index(source))
    filter_rng = trial_rng(*words, 300)
    ids = np.asarray(landmark_ids, dtype=np.int64)
    localizer = _make_localizer(map, sensor, ids, make_localizer, options or {})
    if mode == "global":
        localizer.init_global(particles, filter_rng)
    else:
        localizer.init_tracking(log.poses[idx[0]], np.asarray(tracking_std, dtype=np.float64),
                                particles, filter_rng)
    trace = run_localizer(localizer, log_steps(log, idx, map=map, sensor=sensor,
                                               landmark_ids=ids, rng=scan_rng, source=source,
                                               landmark_radius_m=landmark_radius_m),
                          radius_m=radius_m, progress=progress)
    trace.info.update(mode=mode, source=source, particles=particles, update_rule=update_rule,
                      updates=np.asarray(idx, dtype=np.int64), **localizer.diagnostics())
    return trace
