"""What a study worker builds for a trial: maps (cached per process), sensors and localizers from
the registry."""

from __future__ import annotations

import functools
import json
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

__all__ = ["BaseTrialTask", "create_sensor", "load_map_cached", "localizer_factory"]


@dataclass(frozen=True)
class BaseTrialTask(ABC):
    """The fields every study trial has, simulated path (:class:`lmplace.study.runner.TrialTask`)
    or recorded log (:class:`lmplace.study.real.LogTrialTask`): plain values, cheap to pickle.

    Attributes
    ----------
    key : str
        The trial's key in the result store (finished keys are skipped on resume).
    environment : str
    env_index : int
        The environment's position in the spec (it enters the trial's seeds).
    map_path : str
    resolution_m : float
        Working resolution of the map.
    sensor, localizer : str
        Registered plugin names; ``sensor_options`` and ``localizer_options`` (resolved when
        the task is made) are passed to them.
    placer : str
    count : int
    site_ids : tuple of int
        The layout's landmarks.
    run : int
        The filter run (its seed adds ``run``).
    seed : int
        The study seed.
    particles : int
    steps : int or None
        Filter updates per run (None: the whole log).
    radius_m : float
        Localized when the estimate is within this distance of the truth.
    """

    key: str
    environment: str
    env_index: int
    map_path: str
    resolution_m: float
    sensor: str
    sensor_options: dict[str, Any]
    localizer: str
    localizer_options: dict[str, Any]
    placer: str
    count: int
    site_ids: tuple[int, ...]
    run: int
    seed: int
    particles: int
    steps: int | None
    radius_m: float

    @abstractmethod
    def run_trial(self) -> dict[str, Any]:
        """``{"key", "rows", "seconds"}``: the trial's rows of the result store."""


@functools.lru_cache(maxsize=8)
def _load(map_path: str, kind: str | None, resolution_m: float, options_json: str):
    from lmplace.maps import load_map

    return load_map(map_path, kind=kind, working_resolution_m=resolution_m,
                    **json.loads(options_json))


def load_map_cached(map_path: str, kind: str | None, resolution_m: float,
                    options: dict[str, Any] | None = None):
    """The map at ``map_path`` (workers run many trials of one map: cached per process)."""
    return _load(str(map_path), kind, float(resolution_m),
                 json.dumps(options or {}, sort_keys=True))


def create_sensor(name: str, options: dict[str, Any]):
    """The sensor plugin ``name`` with ``options``."""
    from lmplace.registry import get_registry

    return get_registry().create("sensor", name, **options)


def localizer_factory(name: str):
    """``make(map, sensor, ids, **options)`` of the localizer plugin ``name``."""
    from lmplace.registry import get_registry

    entry = get_registry().get("localizer", name)
    return entry.factory


@dataclass(frozen=True)
class TrialTask(BaseTrialTask):
    """One simulated-path trial: the fields of every trial (:class:`BaseTrialTask`) and the
    path's.

    ``localizer_options`` are resolved (preset and spec options merged) when the task is made.
    """

    map_kind: str | None
    map_options: dict[str, Any]
    trajectory_options: dict[str, Any]
    trajectory: int
    steps: int

    def run_trial(self) -> dict[str, Any]:
        """Global localization from uniform particles along a random path
        (:func:`lmplace.localization.trials.path_trial`); one row per step."""
        from lmplace.localization.trials import path_trial
        from lmplace.study.store import COLUMNS

        start = time.perf_counter()
        map_ = load_map_cached(self.map_path, self.map_kind, self.resolution_m,
                               self.map_options)
        trace = path_trial(map_, create_sensor(self.sensor, self.sensor_options),
                           self.site_ids, seed=self.seed, env_index=self.env_index,
                           trajectory=self.trajectory, run=self.run, steps=self.steps,
                           particles=self.particles, options=self.localizer_options,
                           trajectory_options=self.trajectory_options, radius_m=self.radius_m,
                           make_localizer=localizer_factory(self.localizer))
        rows = trace.rows(environment=self.environment, placer=self.placer, count=self.count,
                          trajectory=self.trajectory, run=self.run,
                          n_landmarks=len(self.site_ids), particles=self.particles)
        return {"key": self.key, "rows": [select_columns(r, COLUMNS) for r in rows],
                "seconds": time.perf_counter() - start}


def select_columns(row: dict[str, Any], columns) -> dict[str, Any]:
    """The ``columns`` of ``row`` that it has, in the order of ``columns``."""
    return {k: row[k] for k in columns if k in row}
