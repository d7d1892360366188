"""Expand a study spec into layouts and independent localization trials, and run them.

Phases
------
1. **Maps**: synthetic environments are written as ROS maps into ``OUT/maps/<env>/`` so every
   worker loads the same files.
2. **Layouts** (in this process, once per environment): the greedy placer with the gradient
   rule fixes the common count (``counts = "auto"``, as in the paper), or each count of an
   explicit list is used; every placer then places that many landmarks. Layouts are written to
   ``OUT/layouts/<env>/<placer>-<count>/landmarks.yaml`` (plus ``<placer>-<count>.json`` with
   the objective trace and the average uniqueness, written last as the done mark) and
   reused when the study is resumed. The greedy curve for Fig. 2 goes to
   ``OUT/layouts/<env>/curve.json``.
3. **Trials**: one trial is one localization run: (environment, layout, trajectory ``i``,
   run ``j``), or a run on a recorded log (:mod:`lmplace.study.real`). Both are sources of
   (odometry, scan, truth) steps run by the one pipeline of :mod:`lmplace.localization.trials`
   (which ``lmplace localize`` uses too), with the filter settings of the spec's ``preset``
   (:mod:`lmplace.localization.presets`) updated by ``[localization.options]``. The
   trajectory's path and odometry come from a seed of (study seed, environment, ``i``) only, so
   every layout is tested on the same paths (a paired design); the simulated scans then see
   each layout's landmarks. The filter's seed adds ``j``. Trials run through the executor
   plugin; each finished trial is appended to the result store
   (:mod:`lmplace.study.store`), and a re-run skips finished trials.

Results do not depend on the executor: every random draw comes from the trial's own seed.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lmplace.errors import InputError
from lmplace.localization.presets import preset_options
from lmplace.localization.trials import trial_rng
from lmplace.study.loading import _load as _load_cached
from lmplace.study.loading import create_sensor, load_map_cached, localizer_factory
from lmplace.study.spec import NO_LANDMARKS, StudySpec
from lmplace.study.store import ResultStore

COLUMNS = ["environment", "placer", "count", "trajectory", "run", "step", "fraction_within",
           "error_m", "heading_error_deg", "n_eff", "n_landmarks", "particles"]

#: How reports name placers: the paper's labels.
LABELS = {"greedy": "avg-u", "none": "none"}


def label(placer: str) -> str:
    return LABELS.get(placer, placer)


@dataclass(frozen=True)
class Layout:
    """A landmark layout of one environment."""

    environment: str
    placer: str
    count: int
    site_ids: tuple[int, ...]
    avg_u_n: float | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.placer}-{self.count}"


@dataclass(frozen=True)
class TrialTask:
    """Everything a worker needs for one simulated-path trial (plain values: cheap to pickle).

    ``localizer_options`` are resolved (preset and spec options merged) when the task is made.
    """

    key: str
    environment: str
    env_index: int
    map_path: str
    map_kind: str | None
    map_options: dict[str, Any]
    resolution_m: float
    sensor: str
    sensor_options: dict[str, Any]
    localizer: str
    localizer_options: dict[str, Any]
    trajectory_options: dict[str, Any]
    placer: str
    count: int
    site_ids: tuple[int, ...]
    trajectory: int
    run: int
    seed: int
    particles: int
    steps: int
    radius_m: float

    def run_trial(self) -> dict[str, Any]:
        """Global localization from uniform particles along a random path
        (:func:`lmplace.localization.trials.path_trial`); one row per step."""
        from lmplace.localization.trials import path_trial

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
        return {"key": self.key, "rows": [_columns(r, COLUMNS) for r in rows],
                "seconds": time.perf_counter() - start}


def _columns(row: dict[str, Any], columns) -> dict[str, Any]:
    return {k: row[k] for k in columns if k in row}


def trial_key(environment: str, layout: str, trajectory: int, run: int) -> str:
    return f"{environment}/{layout}/t{trajectory}/r{run}"


def _seed(*words: int) -> np.random.Generator:
    return trial_rng(*words)


#: Former private name of :func:`lmplace.study.loading.load_map_cached` (kept for callers).
_load = _load_cached
_sensor = create_sensor


def run_trial(task) -> dict[str, Any]:
    """Run one trial of any kind (the function the executor maps): ``task.run_trial()``.

    Returns ``{"key": ..., "rows": [...], "seconds": ...}`` with one row per step.
    """
    return task.run_trial()


#: The executor's function (same as :func:`run_trial`).
run_task = run_trial


# -- layouts -----------------------------------------------------------------------------------

def environment_map_path(spec: StudySpec, env, out: Path) -> str:
    """The map file of an environment (synthetic ones are written under ``out/maps``)."""
    if env.map is not None:
        return env.map
    if env.log is not None:
        from lmplace.study.real import build_log_map

        return build_log_map(env, out)
    from lmplace.maps.ros import write_ros_map
    from lmplace.maps.synthetic import make_environment

    path = out / "maps" / env.name / "map.yaml"
    if not path.exists():
        write_ros_map(make_environment(env.synthetic), path)
    return str(path)


def env_sensor_options(spec: StudySpec, env) -> dict[str, Any]:
    """The sensor options of an environment: a log environment's ``max_range_m`` overrides."""
    options = dict(spec.sensor_options)
    if env.max_range_m is not None:
        options["max_range_m"] = env.max_range_m
    return options


def _placer_options(spec: StudySpec, placer: str) -> dict[str, Any]:
    return dict(spec.placer_options.get(placer, {}))


def compute_layouts(spec: StudySpec, out: Path, *,
                    progress: Callable[[str], None] | None = None) -> list[Layout]:
    """Place landmarks for every environment, placer and count (reusing saved layouts)."""
    from lmplace.placement import build_placement_problem
    from lmplace.registry import get_registry

    registry = get_registry()
    layouts: list[Layout] = []
    for env_index, env in enumerate(spec.environments):
        folder = out / "layouts" / env.name
        folder.mkdir(parents=True, exist_ok=True)
        map_path = environment_map_path(spec, env, out)
        map_ = _load(map_path, env.kind, spec.resolution_m, json.dumps(env.options,
                                                                       sort_keys=True))
        if progress:
            progress(f"layouts: {env.name}")
        sensor = _sensor(spec.sensor, env_sensor_options(spec, env))
        objective = registry.create("objective", spec.objective)
        problem = build_placement_problem(map_, sensor, objective=objective,
                                          engine=spec.engine, n_theta=spec.n_theta,
                                          normalization=spec.normalization)
        counts = _resolve_counts(spec, problem, folder, registry)
        env_layouts = [_layout(spec, env, env_index, placer, count, problem, folder, registry)
                       for placer in spec.placers
                       for count in ([0] if placer == NO_LANDMARKS else counts)]
        _save_uniqueness(problem, env_layouts, folder)
        layouts += env_layouts
    return layouts


def _save_uniqueness(problem, layouts: list[Layout], folder: Path) -> None:
    """Per-state U_n without landmarks and with each layout, for the report's Fig. 3."""
    path = folder / "uniqueness.npz"
    if path.exists():
        return
    states = problem.uniqueness.states
    arrays = {"xy": states.xy, "theta": states.theta, "cell_ids": states.cell_ids,
              "heading_index": states.heading_index, "n_theta": np.int64(states.n_theta)}
    for layout in layouts:
        arrays[f"u_n:{layout.name}"] = np.load(folder / f"{layout.name}.u_n.npy")
        if layout.site_ids:
            arrays[f"xy:{layout.name}"] = problem.positions(layout.site_ids)
    tmp = folder / "uniqueness.tmp.npz"
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def _resolve_counts(spec, problem, folder: Path, registry) -> list[int]:
    """The gradient rule's count (``auto``) and the greedy curve for Fig. 2."""
    curve_path = folder / "curve.json"
    if curve_path.exists():
        curve = json.loads(curve_path.read_text())
    else:
        options = {k: v for k, v in _placer_options(spec, "greedy").items()
                   if k in ("epsilon",)}
        options.setdefault("epsilon", spec.epsilon)
        n = problem.n_candidates
        extend = max(spec.curve_landmarks, 0)
        placer = registry.create("placer", "greedy", extend_to=min(extend, n) or None,
                                 **options)
        placement = placer.place(problem, np.random.default_rng(spec.seed))
        curve = {"site_ids": list(placement.landmark_ids),
                 "objective": placement.objective_trace.tolist(),
                 "stop_count": placement.stop_count, "n_candidates": n,
                 "n_states": len(problem.uniqueness.states),
                 "seconds": placement.info.get("seconds")}
        curve_path.write_text(json.dumps(curve))
    if spec.counts == "auto":
        if curve["stop_count"] < 1:
            raise InputError("the gradient rule placed no landmark (lower epsilon or give "
                             "explicit counts)", source=spec.source, field="placement.counts")
        return [int(curve["stop_count"])]
    return [int(c) for c in spec.counts]


def _layout(spec, env, env_index, placer, count, problem, folder: Path, registry) -> Layout:
    name = f"{placer}-{count}"
    path = folder / f"{name}.json"
    if path.exists():
        data = json.loads(path.read_text())
        return Layout(env.name, placer, count, tuple(data["site_ids"]), data["avg_u_n"],
                      data.get("info", {}))
    info: dict[str, Any] = {}
    trace: list[float] = []
    gains: np.ndarray = np.zeros(0)
    if placer == NO_LANDMARKS:
        ids: tuple[int, ...] = ()
    else:
        options = _placer_options(spec, placer)
        if placer in ("greedy", "min-u"):
            options.setdefault("epsilon", spec.epsilon)
        options["count"] = count
        rng = _seed(spec.seed, env_index, 7_000 + sum(map(ord, placer)))
        placement = registry.create("placer", placer, **options).place(problem, rng)
        ids = tuple(int(s) for s in placement.selected_ids)
        trace, gains = placement.objective_trace.tolist(), placement.gains
        info = {k: v for k, v in placement.info.items()
                if isinstance(v, int | float | str | bool)}
    result = problem.engine.evaluate(np.asarray(ids, dtype=np.int64))
    np.save(folder / f"{name}.u_n.npy", result.u_n)
    if ids:
        from lmplace.placement.landmarks import layout_records, write_landmarks

        records = layout_records(ids, problem.positions(ids), gains=gains)
        write_landmarks(records, folder / name, meta={"placer": placer,
                                                      "environment": env.name})
    # The .json is written last: its presence marks the layout as done.
    path.write_text(json.dumps({"site_ids": list(ids), "avg_u_n": result.average,
                                "min_u_n": result.minimum, "trace": trace, "info": info}))
    return Layout(env.name, placer, count, ids, result.average, info)


# -- trials ------------------------------------------------------------------------------------

def expand_trials(spec: StudySpec, layouts: list[Layout], out: Path) -> list[TrialTask]:
    """Every (layout, trajectory, run) as a trial task, in a fixed order (log environments'
    trials come from :func:`lmplace.study.real.expand_log_trials`)."""
    envs = {env.name: (i, env) for i, env in enumerate(spec.environments)}
    tasks = []
    for layout in layouts:
        env_index, env = envs[layout.environment]
        if env.log is not None:
            continue
        map_path = environment_map_path(spec, env, out)
        for i in range(spec.trajectories):
            for j in range(spec.runs):
                tasks.append(TrialTask(
                    key=trial_key(env.name, layout.name, i, j), environment=env.name,
                    env_index=env_index, map_path=map_path, map_kind=env.kind,
                    map_options=dict(env.options), resolution_m=spec.resolution_m,
                    sensor=spec.sensor, sensor_options=dict(spec.sensor_options),
                    localizer=spec.localizer, localizer_options=preset_options(
                        spec.preset, "simulated", **spec.localizer_options),
                    trajectory_options=dict(spec.trajectory_options), placer=layout.placer,
                    count=layout.count, site_ids=layout.site_ids, trajectory=i, run=j,
                    seed=spec.seed, particles=spec.particles, steps=spec.steps,
                    radius_m=spec.radius_m))
    return tasks


def versions() -> dict[str, str]:
    """Versions of Python, lmplace and every distribution that registered a plugin."""
    from lmplace.registry import get_registry

    found = {"python": platform.python_version()}
    for entry in get_registry().entries():
        found.setdefault(entry.distribution, entry.version)
    for name in ("numpy", "scipy", "numba", "filterpy", "dask", "distributed"):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return found


@dataclass
class StudyRun:
    """What :func:`run_study` did."""

    out: Path
    layouts: list[Layout]
    n_trials: int
    n_skipped: int
    n_run: int
    seconds: float


def run_study(spec: StudySpec, out: Path | str, *, executor=None,
              on_trial: Callable[[int, int], None] | None = None,
              progress: Callable[[str], None] | None = None) -> StudyRun:
    """Run (or resume) a study into ``out``.

    Parameters
    ----------
    executor : Executor, optional
        Default: the spec's executor plugin with its options.
    on_trial : callable, optional
        ``on_trial(done, total)`` after each finished trial (progress bars).
    """
    from lmplace.registry import get_registry

    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _record_spec(spec, out)
    layouts = compute_layouts(spec, out, progress=progress)
    _write_layout_table(layouts, out)
    if spec.has_logs:
        from lmplace.study.real import LOG_COLUMNS, expand_log_trials

        store = ResultStore(out, COLUMNS + LOG_COLUMNS)
        tasks = expand_trials(spec, layouts, out) + expand_log_trials(spec, layouts, out)
    else:
        store = ResultStore(out, COLUMNS)
        tasks = expand_trials(spec, layouts, out)
    todo = [t for t in tasks if t.key not in store]
    skipped = len(tasks) - len(todo)
    if on_trial:
        on_trial(skipped, len(tasks))
    own = executor is None
    if own:
        executor = get_registry().create("executor", spec.executor, **spec.executor_options)
    try:
        done = skipped
        for _, result in executor.map_unordered(run_task, todo):
            store.add(result["key"], result["rows"], seconds=result["seconds"])
            done += 1
            if on_trial:
                on_trial(done, len(tasks))
    finally:
        if own:
            executor.close()
    return StudyRun(out, layouts, len(tasks), skipped, len(todo),
                    time.perf_counter() - start)


def _record_spec(spec: StudySpec, out: Path) -> None:
    """Write the spec and versions; a resumed run must use the same spec."""
    path = out / "spec.json"
    data = spec.to_dict()
    data.pop("source", None)
    if path.exists():
        old = json.loads(path.read_text())
        old.pop("source", None)
        if json.loads(json.dumps(data)) != old:
            raise InputError("this folder holds results of a different spec; use another "
                             "--out or delete it", source=path)
    else:
        path.write_text(json.dumps(data, indent=2))
    (out / "versions.yaml").write_text(yaml.safe_dump(versions(), sort_keys=False))


def _write_layout_table(layouts: list[Layout], out: Path) -> None:
    rows = [{"environment": lay.environment, "placer": lay.placer, "count": lay.count,
             "avg_u_n": lay.avg_u_n, "site_ids": list(lay.site_ids)} for lay in layouts]
    (out / "layouts.json").write_text(json.dumps(rows))
