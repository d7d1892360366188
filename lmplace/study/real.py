"""Study trials on recorded CARMEN logs (paper VI-C): real scans with simulated landmark detections.

The Radish logs carry no reflectivity, so landmarks are *simulated on the real scans*
(:func:`detect_landmarks`): a real beam whose endpoint, computed from the log's corrected pose
(the ground truth), falls within ``landmark_radius_m`` of a placed landmark's position (the centre
of its working cell) is a landmark beam; every other beam is a plain range. The detections then get
false negatives and false positives at the sensor's ``false_negative_rate`` /
``false_positive_rate``, drawn from the trial's own generator. The ranges themselves are the real
ones: only the landmark flag is simulated. The alternative, deciding from the beam's hit cell by
ray casting in the built map, would let map errors decide what a real beam hit; the endpoint rule
uses what the laser actually measured.

Updates
-------
The filter integrates a scan when odometry says the robot moved ``update_min_m`` or turned
``update_min_deg`` since the last integrated scan (as AMCL's ``update_min_d``/``update_min_a``);
the odometry increments in between are composed. Consecutive scans of a log are a few
centimetres apart, so without this rule ten "time steps" would cover almost no motion.

Trials
------
``mode = "global"``: the list of updates is cut into ``parts`` equal parts; part ``p`` starts with
uniform particles at its first update and runs ``steps`` updates (paper VI-C: "we divided the data
into 5 parts and evaluated ... in the task of global localization"). ``mode = "tracking"``: one run
over the whole log from Gaussian particles around the first true pose (Fig. 8).
``source = "real"`` uses the log's scans; ``source = "sim"`` (environment ``simulate = true``)
replaces them by scans simulated with the sensor model at the same true poses on the map built from
the log, with the same odometry: the paper's *sim* curve on a paired design (only the scans differ).

Every random draw derives from (study seed, environment, mode, part, run) and not from the layout:
layouts are compared on the same filter seeds and the same false-positive/negative draws.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lmplace.types import Scan

#: Extra result columns of log trials (appended to the runner's columns).
LOG_COLUMNS = ["mode", "source", "part", "time_s", "landmark_beams"]

MODES = ("global", "tracking")
SOURCES = ("real", "sim")

#: Filter options on logs unless the environment gives its own (lmplace.cli.localize.LOG_PRESETS).
LOG_PRESETS = {
    "tracking": dict(max_beams=60, z_hit=0.9, z_rand=0.1, temperature=1.0),
    "global": dict(max_beams=30, z_hit=0.9, z_rand=0.1, temperature=2.0),
}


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
    from lmplace.localization.motion import compose_pose

    keep = [0]
    acc = np.zeros(3)
    min_rad = math.radians(min_deg)
    for k in range(1, len(odometry)):
        acc = compose_pose(acc, odometry[k])
        if math.hypot(acc[0], acc[1]) >= min_m or abs(acc[2]) >= min_rad:
            keep.append(k)
            acc = np.zeros(3)
    return np.asarray(keep, dtype=np.int64)


def composed_odometry(odometry: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Increments between consecutive integrated scans ``idx`` (row 0 is zero)."""
    from lmplace.localization.motion import compose_pose

    out = np.zeros((len(idx), 3))
    for i in range(1, len(idx)):
        acc = np.zeros(3)
        for k in range(int(idx[i - 1]) + 1, int(idx[i]) + 1):
            acc = compose_pose(acc, odometry[k])
        out[i] = acc
    return out


@functools.lru_cache(maxsize=2)
def _read_full(path: str):
    from lmplace.maps.carmen import read_carmen_log

    return read_carmen_log(path, skip_malformed=True)


@functools.lru_cache(maxsize=4)
def read_log(path: str, scans: tuple[int, int] | None = None):
    """The CARMEN log, or its scans ``start:stop`` (cached per process: workers run many
    trials of one log)."""
    log = _read_full(path)
    return log if scans is None else log.slice(*scans)


@functools.lru_cache(maxsize=8)
def log_updates(path: str, scans, min_m: float, min_deg: float) -> np.ndarray:
    log = read_log(path, scans)
    return update_indices(log.odometry, min_m, min_deg)


def part_starts(n_updates: int, parts: int, steps: int) -> list[int]:
    """First update of each global-localization part (equal parts of the update list)."""
    starts = [int(p * n_updates // parts) for p in range(parts)]
    return [min(s, max(n_updates - steps, 0)) for s in starts]


def log_sensor_options(sensor_options: dict[str, Any], n_beams: int, fov_deg: float,
                       max_range_m: float | None) -> dict[str, Any]:
    """The sensor of a log's scans: the log's beams and field of view, the study's model."""
    out = {**sensor_options, "n_beams": int(n_beams), "fov_deg": float(fov_deg)}
    if max_range_m is not None:
        out["max_range_m"] = float(max_range_m)
    return out


@dataclass(frozen=True)
class LogTrialTask:
    """One filter run on a log (plain values: cheap to pickle)."""

    key: str
    environment: str
    env_index: int
    log_path: str
    map_path: str
    resolution_m: float
    sensor: str
    sensor_options: dict[str, Any]
    localizer: str
    localizer_options: dict[str, Any]
    placer: str
    count: int
    site_ids: tuple[int, ...]
    mode: str
    source: str
    part: int
    run: int
    seed: int
    particles: int
    steps: int | None
    radius_m: float
    landmark_radius_m: float
    max_range_m: float | None
    update_min_m: float
    update_min_deg: float
    parts: int
    scans: tuple[int, int] | None = None
    tracking_std: tuple[float, float, float] = (0.2, 0.2, 0.175)
    extra: dict[str, Any] = field(default_factory=dict)


def log_trial_key(environment: str, layout: str, mode: str, source: str, part: int,
                  run: int) -> str:
    return f"{environment}/{layout}/{mode}-{source}/p{part}/r{run}"


def _rng(*words: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(list(words)))


def run_log_trial(task: LogTrialTask) -> dict[str, Any]:
    """One global-localization part or one tracking run on a log; one row per update."""
    from lmplace.localization.metrics import fraction_within, pose_error
    from lmplace.registry import get_registry
    from lmplace.study.runner import _load

    start = time.perf_counter()
    log = read_log(task.log_path, task.scans)
    updates = log_updates(task.log_path, task.scans, task.update_min_m, task.update_min_deg)
    if task.mode == "global":
        first = part_starts(len(updates), task.parts, task.steps)[task.part]
        idx = updates[first:first + task.steps]
    else:
        idx = updates
    map_ = _load(task.map_path, None, task.resolution_m, "{}")
    fov_deg = math.degrees(float(log.bearings_rad[-1] - log.bearings_rad[0]))
    sensor = get_registry().create("sensor", task.sensor, **log_sensor_options(
        task.sensor_options, log.n_beams, fov_deg, task.max_range_m))
    ids = np.asarray(task.site_ids, dtype=np.int64)
    if len(ids):
        sites = map_.candidates()
        order = np.argsort(sites.ids)
        lm_xy = np.asarray(sites.positions)[order[np.searchsorted(sites.ids[order], ids)]]
    else:
        lm_xy = np.zeros((0, 2))
    mode_code = MODES.index(task.mode)
    words = (task.seed, task.env_index, mode_code, task.part, task.run)
    scan_rng = _rng(*words, 100 + SOURCES.index(task.source))
    filter_rng = _rng(*words, 300)
    poses = log.poses[idx]
    odometry = composed_odometry(log.odometry, idx)
    localizer = get_registry().create("localizer", task.localizer, map_, sensor, ids,
                                      **task.localizer_options)
    if task.mode == "global":
        localizer.init_global(task.particles, filter_rng)
    else:
        localizer.init_tracking(poses[0], np.asarray(task.tracking_std), task.particles,
                                filter_rng)
    max_range = sensor.max_range_m
    rows = []
    for t, k in enumerate(idx):
        if task.source == "real":
            scan = detect_landmarks(log.scan(int(k)), poses[t], lm_xy, task.landmark_radius_m,
                                    scan_rng, false_negative_rate=sensor.false_negative_rate,
                                    false_positive_rate=sensor.false_positive_rate,
                                    max_range_m=max_range)
        else:
            scan = sensor.simulate(map_, ids, poses[t], scan_rng)
        localizer.step(odometry[t] if t > 0 else None, scan)
        err, herr = pose_error(localizer.estimate(), poses[t])
        rows.append({
            "environment": task.environment, "placer": task.placer, "count": task.count,
            "trajectory": task.part, "run": task.run, "step": t + 1,
            "fraction_within": fraction_within(localizer.particles, poses[t], task.radius_m,
                                               localizer.weights),
            "error_m": err, "heading_error_rad": herr, "n_landmarks": len(ids),
            "particles": task.particles, "mode": task.mode, "source": task.source,
            "part": task.part, "time_s": float(log.timestamps[k] - log.timestamps[0]),
            "landmark_beams": int(np.count_nonzero(scan.landmark)),
        })
    return {"key": task.key, "rows": rows, "seconds": time.perf_counter() - start}


def build_log_map(env, out: Path) -> str:
    """The map of a log environment, built once into ``out/maps/<env>/map.yaml``."""
    import shutil

    from lmplace.maps.carmen import build_map_from_log
    from lmplace.maps.ros import write_ros_map

    path = out / "maps" / env.name / "map.yaml"
    if path.exists():
        return str(path)
    tmp = out / "maps" / f".{env.name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    scans = None if env.scans is None else tuple(env.scans)
    with np.errstate(over="ignore"):  # exp of large log-odds: p = 0 or 1, as intended
        grid = build_map_from_log(read_log(env.log, scans), env.log_resolution_m,
                                  max_range_m=env.map_range_m)
    write_ros_map(grid, tmp / "map.yaml")
    shutil.rmtree(path.parent, ignore_errors=True)
    tmp.replace(path.parent)  # the folder appears complete or not at all
    return str(path)


def expand_log_trials(spec, layouts, out: Path) -> list[LogTrialTask]:
    """Every (log environment, layout, mode, source, part, run) as a trial, in a fixed order."""
    envs = {env.name: (i, env) for i, env in enumerate(spec.environments)}
    tasks = []
    for layout in layouts:
        env_index, env = envs[layout.environment]
        if env.log is None:
            continue
        map_path = build_log_map(env, out)
        sources = ("real", "sim") if env.simulate else ("real",)
        for mode in env.modes:
            options = {**LOG_PRESETS[mode],
                       **(env.global_options if mode == "global" else env.tracking_options)}
            parts = range(env.parts) if mode == "global" else range(1)
            for source in sources:
                if mode == "tracking" and source == "sim" and not env.simulate_tracking:
                    continue
                for part in parts:
                    for run in range(spec.runs if mode == "global" else env.tracking_runs):
                        tasks.append(LogTrialTask(
                            key=log_trial_key(env.name, layout.name, mode, source, part, run),
                            environment=env.name, env_index=env_index, log_path=env.log,
                            map_path=map_path, resolution_m=spec.resolution_m,
                            sensor=spec.sensor, sensor_options=dict(spec.sensor_options),
                            localizer=spec.localizer, localizer_options=options,
                            placer=layout.placer, count=layout.count,
                            site_ids=layout.site_ids, mode=mode, source=source, part=part,
                            run=run, seed=spec.seed,
                            particles=(spec.particles if mode == "global"
                                       else env.tracking_particles),
                            steps=spec.steps if mode == "global" else None,
                            radius_m=spec.radius_m, landmark_radius_m=env.landmark_radius_m,
                            max_range_m=env.max_range_m, update_min_m=env.update_min_m,
                            update_min_deg=env.update_min_deg, parts=env.parts,
                            scans=None if env.scans is None else tuple(env.scans)))
    return tasks
