"""Study trials on recorded CARMEN logs (paper VI-C): real scans with simulated landmark detections.

The trial itself (detections simulated on the real scans, the odometry update rule, the global
parts and the tracking run, the seeds) is :func:`lmplace.localization.trials.log_trial`, the
same function ``lmplace localize --log`` runs; this module expands a spec's log environments
into trials, builds their maps and caches the logs per worker process.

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
layouts are compared on the same filter seeds and the same false-positive/negative draws. Filter
settings: the spec's preset for the mode (:mod:`lmplace.localization.presets`), updated by the
filter options of ``amcl_params`` and then by the environment's ``global_options`` /
``tracking_options`` (:func:`lmplace.study.spec.log_options`). The scans integrated: lmplace's
distance rule, or AMCL's trigger when the options run an AMCL motion model (``amcl_params``,
``preset = "amcl"``), as ``lmplace localize --log`` does. ``odometry_sign_from_truth = true``
applies the explicit correction of a log whose odometry lost its sign.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lmplace.localization.presets import LOG_PRESETS, preset_options  # noqa: F401
from lmplace.localization.trials import (  # noqa: F401 - re-exported (earlier home)
    LOG_MODES,
    LOG_SOURCES,
    composed_odometry,
    detect_landmarks,
    log_sensor_options,
    log_trial,
    log_update_indices,
    part_starts,
    update_indices,
)
from lmplace.maps.logs import read_log_quietly
from lmplace.study.loading import BaseTrialTask, create_sensor, load_map_cached, localizer_factory
from lmplace.study.spec import log_options, log_update_rule

#: Extra result columns of log trials (appended to the runner's columns).
LOG_COLUMNS = ["mode", "source", "part", "time_s", "landmark_beams"]

MODES = LOG_MODES
SOURCES = LOG_SOURCES



def warn_log_odometry(path: str) -> None:
    """The odometry check's one warning line for a log with truth poses
    (:func:`lmplace.maps.carmen.warn_on_odometry`): said by the study's own process once per
    log environment, while every read of the log for the map and the trials is silent."""
    from lmplace.maps.carmen import warn_on_odometry

    log = read_log_quietly(path)
    if log.info.get("truth") != "odometry":  # a bag without truth: nothing to check against
        warn_on_odometry(log, stacklevel=2)


@functools.lru_cache(maxsize=4)
def read_log(path: str, scans: tuple[int, int] | None = None,
             sign_from_truth: bool = False):
    """The CARMEN log, or its scans ``start:stop`` (cached per process: workers run many
    trials of one log); ``sign_from_truth``: with the explicit odometry correction
    :func:`lmplace.maps.carmen.odometry_sign_from_truth` (the environment's
    ``odometry_sign_from_truth``)."""
    log = read_log_quietly(path)
    if scans is not None:
        log = log.slice(*scans)
    if sign_from_truth:
        from lmplace.maps.carmen import odometry_sign_from_truth

        log = odometry_sign_from_truth(log)
    return log


@functools.lru_cache(maxsize=8)
def log_updates(path: str, scans, min_m: float, min_deg: float, rule: str = "distance",
                sign_from_truth: bool = False) -> np.ndarray:
    """The scans a trial integrates (:func:`lmplace.localization.trials.log_update_indices`:
    lmplace's distance rule or AMCL's trigger)."""
    return log_update_indices(read_log(path, scans, sign_from_truth), min_m, min_deg, rule)


@dataclass(frozen=True)
class LogTrialTask(BaseTrialTask):
    """One filter run on a log: the fields of every trial (:class:`BaseTrialTask`) and the
    log's."""

    log_path: str
    mode: str
    source: str
    part: int
    landmark_radius_m: float
    max_range_m: float | None
    update_min_m: float
    update_min_deg: float
    parts: int
    scans: tuple[int, int] | None = None
    tracking_std: tuple[float, float, float] = (0.2, 0.2, 0.175)
    extra: dict[str, Any] = field(default_factory=dict)
    #: ``"distance"`` or ``"nav2"`` (:func:`lmplace.study.spec.log_update_rule`)
    update_rule: str = "distance"
    sign_from_truth: bool = False

    def run_trial(self) -> dict[str, Any]:
        """Run the trial (:func:`lmplace.localization.trials.log_trial`); one row per update."""
        from lmplace.study.store import COLUMNS

        start = time.perf_counter()
        log = read_log(self.log_path, self.scans, self.sign_from_truth)
        map_ = load_map_cached(self.map_path, None, self.resolution_m)
        fov_deg = math.degrees(float(log.bearings_rad[-1] - log.bearings_rad[0]))
        sensor = create_sensor(self.sensor, log_sensor_options(
            self.sensor_options, log.n_beams, fov_deg, self.max_range_m))
        trace = log_trial(
            map_, sensor, log, landmark_ids=self.site_ids, mode=self.mode, source=self.source,
            seed=self.seed, env_index=self.env_index, part=self.part, run=self.run,
            parts=self.parts, steps=self.steps, particles=self.particles,
            options=self.localizer_options,
            updates=log_updates(self.log_path, self.scans, self.update_min_m,
                                self.update_min_deg, self.update_rule, self.sign_from_truth),
            landmark_radius_m=self.landmark_radius_m, tracking_std=self.tracking_std,
            radius_m=self.radius_m, make_localizer=localizer_factory(self.localizer))
        rows = trace.rows(environment=self.environment, placer=self.placer, count=self.count,
                          trajectory=self.part, run=self.run, n_landmarks=len(self.site_ids),
                          particles=self.particles, mode=self.mode, source=self.source,
                          part=self.part)
        keep = COLUMNS + LOG_COLUMNS
        return {"key": self.key, "rows": [{k: r[k] for k in keep if k in r} for r in rows],
                "seconds": time.perf_counter() - start}


def log_trial_key(environment: str, layout: str, mode: str, source: str, part: int,
                  run: int) -> str:
    return f"{environment}/{layout}/{mode}-{source}/p{part}/r{run}"


def run_log_trial(task: LogTrialTask) -> dict[str, Any]:
    """One global-localization part or one tracking run on a log; one row per update."""
    return task.run_trial()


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
    warned: set[str] = set()
    for layout in layouts:
        env_index, env = envs[layout.environment]
        if env.log is None or layout.same_as is not None:
            continue
        if env.log not in warned:  # once per log, not per layout or per worker
            warned.add(env.log)
            warn_log_odometry(env.log)
        map_path = build_log_map(env, out)
        sources = ("real", "sim") if env.simulate else ("real",)
        for mode in env.modes:
            options = log_options(spec, env, mode)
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
                            scans=None if env.scans is None else tuple(env.scans),
                            update_rule=log_update_rule(options),
                            sign_from_truth=env.odometry_sign_from_truth))
    return tasks
