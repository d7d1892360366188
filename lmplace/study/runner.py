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
   ``OUT/layouts/<env>/curve.json``. Random baselines (every placer but the deterministic
   ones, :func:`is_deterministic`) are placed ``baseline_seeds`` times from independent seeds
   (``<placer>-<count>-s<k>`` for ``k >= 1``); each draw is a layout with its own trials, and
   the report averages over the draws per trajectory and run before pairing. A deterministic
   placer is placed once; when its layout equals an earlier deterministic placer's at the same
   count (min-u often equals greedy), it is marked ``same_as`` that layout and gets no trials
   of its own: its trials would repeat the other's bit for bit (same paths, same seeds).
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

Integrity (docs/reliability.md): one ``study run`` at a time holds the folder's lock
(:class:`lmplace.study.store.StudyLock`); every file of the folder is written to a temporary
name and renamed; ``inputs.json`` records a content hash of every input file (maps and their
images, logs, files named in options) and a resume refuses to mix results of changed inputs,
naming the file; an interrupt ends in :class:`lmplace.errors.Interrupted` saying how far the
study got and how to resume.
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

from lmplace._io import atomic_write, file_digest, write_text_atomic
from lmplace.errors import InputError, Interrupted, UnknownPluginError, caused_by_interrupt
from lmplace.localization.presets import preset_options
from lmplace.localization.trials import trial_rng
from lmplace.study.loading import TrialTask, create_sensor, load_map_cached, localizer_factory
from lmplace.study.spec import NO_LANDMARKS, StudySpec
from lmplace.study.store import COLUMNS, ResultStore, StudyLock

#: Placers whose layout does not depend on the random generator: placed once, whatever
#: ``baseline_seeds`` says (every other placer is placed once per baseline seed). ``space``
#: samples fixed square regions and never draws from its generator. A plugin placer declares
#: the same with a class attribute ``deterministic = True`` (:func:`is_deterministic`).
DETERMINISTIC_PLACERS = (NO_LANDMARKS, "greedy", "min-u", "space")

#: How reports name placers. Empty: reports, figures, the CLI and specs all use the plugin
#: names (``greedy`` is the paper's "avg-u" placer; #16).
LABELS: dict[str, str] = {}


def label(placer: str) -> str:
    return LABELS.get(placer, placer)


def layout_name(placer: str, count: int, seed_index: int = 0) -> str:
    """``<placer>-<count>``, plus ``-s<k>`` for baseline seed ``k >= 1``."""
    return f"{placer}-{count}" + (f"-s{seed_index}" if seed_index else "")


def layout_of_key(key: str) -> str:
    """The layout name inside a trial key (``<environment>/<layout>/...``)."""
    parts = key.split("/")
    return parts[1] if len(parts) > 1 else ""


@dataclass(frozen=True)
class Layout:
    """A landmark layout of one environment."""

    environment: str
    placer: str
    count: int
    site_ids: tuple[int, ...]
    avg_u_n: float | None = None
    info: dict[str, Any] = field(default_factory=dict)
    #: Which draw of a random baseline this is (``0 .. baseline_seeds - 1``).
    seed_index: int = 0
    #: The name of an earlier deterministic layout with the same sites (no trials of its own).
    same_as: str | None = None

    @property
    def name(self) -> str:
        return layout_name(self.placer, self.count, self.seed_index)


def trial_key(environment: str, layout: str, trajectory: int, run: int) -> str:
    return f"{environment}/{layout}/t{trajectory}/r{run}"


def _seed(*words: int) -> np.random.Generator:
    return trial_rng(*words)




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

    path = env_folder(out, "maps", env.name) / "map.yaml"
    if not path.exists():
        write_ros_map(make_environment(env.synthetic), path)
    return str(path)


def env_folder(out: Path, group: str, name: str) -> Path:
    """``out/<group>/<name>``, refusing a name that would leave ``out`` (``../x``, ``/x``)."""
    base = (Path(out) / group).resolve()
    folder = (base / name).resolve()
    if folder.parent != base:
        raise InputError(f"environment name {name[:60]!r} would write outside the output "
                         "folder (use a plain name: no '/', '..' or absolute path)",
                         field="environments.name")
    return Path(out) / group / name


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
    from lmplace.placement.traffic import environment_traffic
    from lmplace.registry import get_registry

    registry = get_registry()
    layouts: list[Layout] = []
    for env_index, env in enumerate(spec.environments):
        folder = env_folder(out, "layouts", env.name)
        folder.mkdir(parents=True, exist_ok=True)
        map_path = environment_map_path(spec, env, out)
        map_ = load_map_cached(map_path, env.kind, spec.resolution_m, env.options)
        if progress:
            progress(f"layouts: {env.name}")
        sensor = create_sensor(spec.sensor, env_sensor_options(spec, env)) \
            if spec.placement_sensor is None else \
            create_sensor(spec.placement_sensor, spec.placement_sensor_options)
        objective = registry.create("objective", spec.objective)
        problem = build_placement_problem(map_, sensor, objective=objective,
                                          engine=spec.engine, n_theta=spec.n_theta,
                                          normalization=spec.normalization,
                                          weights=environment_traffic(env),
                                          allow_clutter=getattr(env, "allow_clutter", False),
                                          candidates=spec.candidates)
        counts = _resolve_counts(spec, problem, folder, registry)
        env_layouts = [_layout(spec, env, env_index, placer, count, problem, folder, registry,
                               seed_index)
                       for placer in spec.placers
                       for count in ([0] if placer == NO_LANDMARKS else counts)
                       for seed_index in range(baseline_seeds(spec, placer))]
        env_layouts = mark_duplicates(env_layouts)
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
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _resolve_counts(spec, problem, folder: Path, registry) -> list[int]:
    """The gradient rule's count (``auto``) and the greedy curve for Fig. 2."""
    curve_path = folder / "curve.json"
    curve = _read_saved(curve_path, ("site_ids", "objective", "stop_count"))
    if curve is None:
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
        write_text_atomic(curve_path, json.dumps(curve))
    if spec.counts == "auto" and spec.count_placer != "greedy":
        return [_own_count(spec, problem, folder, registry)]
    if spec.counts == "auto":
        if curve["stop_count"] < 1:
            raise InputError("the gradient rule placed no landmark (lower epsilon or give "
                             "explicit counts)", source=spec.source, field="placement.counts")
        return [int(curve["stop_count"])]
    return [int(c) for c in spec.counts]


def _own_count(spec, problem, folder: Path, registry) -> int:
    """``counts = "auto"`` with ``count_placer``: the count that placer's own stop gives
    (saved in ``count.json``)."""
    path = folder / "count.json"
    data = _read_saved(path, ("placer", "count"))
    if data is None or data["placer"] != spec.count_placer:
        options = _placer_options(spec, spec.count_placer)
        if spec.count_placer in ("greedy", "min-u", "coverage-uniqueness"):
            options.setdefault("epsilon", spec.epsilon)
        placement = registry.create("placer", spec.count_placer, **options).place(
            problem, np.random.default_rng(spec.seed))
        data = {"placer": spec.count_placer,
                "count": len(placement.landmark_ids[:placement.stop_count]),
                "info": {k: v for k, v in placement.info.items()
                         if isinstance(v, int | float | str | bool)}}
        write_text_atomic(path, json.dumps(data))
    if data["count"] < 1:
        raise InputError(f"{spec.count_placer} placed no landmark (give explicit counts)",
                         source=spec.source, field="placement.count_placer")
    return int(data["count"])


def _read_saved(path: Path, keys: tuple[str, ...]) -> dict[str, Any] | None:
    """A JSON file the runner wrote earlier, or None when missing; an unreadable one (left by
    an older version's non-atomic write) is recomputed with a warning."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        if isinstance(data, dict) and all(k in data for k in keys):
            return data
    except (OSError, ValueError, UnicodeDecodeError):
        pass
    import warnings

    from lmplace.errors import LmplaceWarning

    warnings.warn(f"{path}: unreadable; computing it again", LmplaceWarning, stacklevel=3)
    return None


def is_deterministic(placer: str) -> bool:
    """Whether ``placer``'s layout ignores its random generator: one of
    :data:`DETERMINISTIC_PLACERS`, or a plugin placer class with ``deterministic = True``."""
    if placer in DETERMINISTIC_PLACERS:
        return True
    from lmplace.registry import get_registry

    try:
        factory = get_registry().get("placer", placer).factory
    except UnknownPluginError:  # reported where the placer is created
        return False
    return getattr(factory, "deterministic", False) is True


def baseline_seeds(spec: StudySpec, placer: str) -> int:
    """How many layouts ``placer`` gets per count: ``spec.baseline_seeds`` for random
    baselines, 1 for deterministic placers (:func:`is_deterministic`)."""
    return 1 if is_deterministic(placer) else spec.baseline_seeds


def mark_duplicates(layouts: list[Layout]) -> list[Layout]:
    """Mark a deterministic layout whose sites equal an earlier deterministic layout's of the
    same environment and count as ``same_as`` it (placed once, shown and run as one layout)."""
    from dataclasses import replace

    first: dict[tuple, str] = {}
    out = []
    for lay in layouts:
        key = (lay.environment, lay.count, tuple(sorted(lay.site_ids)))
        if lay.placer == NO_LANDMARKS or not is_deterministic(lay.placer):
            out.append(lay)
        elif key in first:
            out.append(replace(lay, same_as=first[key]))
        else:
            first[key] = lay.name
            out.append(lay)
    return out


def _layout(spec, env, env_index, placer, count, problem, folder: Path, registry,
            seed_index: int = 0) -> Layout:
    name = layout_name(placer, count, seed_index)
    path = folder / f"{name}.json"
    data = _read_saved(path, ("site_ids", "avg_u_n"))
    if data is not None:
        try:
            ids = problem.uniqueness.check_landmarks(data["site_ids"], field="site_ids")
        except (InputError, TypeError, ValueError):
            raise InputError("the saved layout's landmarks are not sites of the map (was the "
                             "map or the resolution changed?); use another --out",
                             source=path, field="site_ids") from None
        return Layout(env.name, placer, count, ids, data["avg_u_n"], data.get("info", {}),
                      seed_index)
    info: dict[str, Any] = {}
    trace: list[float] = []
    gains: np.ndarray = np.zeros(0)
    if placer == NO_LANDMARKS:
        ids: tuple[int, ...] = ()
    else:
        options = _placer_options(spec, placer)
        if placer in ("greedy", "min-u", "coverage-uniqueness"):
            options.setdefault("epsilon", spec.epsilon)
        options["count"] = count
        # seed 0 keeps the single-draw stream of earlier versions (their folders resume)
        words = (spec.seed, env_index, 7_000 + sum(map(ord, placer)))
        rng = _seed(*words, seed_index) if seed_index else _seed(*words)
        placement = registry.create("placer", placer, **options).place(problem, rng)
        ids = tuple(int(s) for s in placement.selected_ids)
        trace, gains = placement.objective_trace.tolist(), placement.gains
        info = {k: v for k, v in placement.info.items()
                if isinstance(v, int | float | str | bool)}
    result = problem.engine.evaluate(np.asarray(ids, dtype=np.int64))
    with atomic_write(folder / f"{name}.u_n.npy", "wb") as fh:
        np.save(fh, result.u_n)
    if ids:
        from lmplace.placement.landmarks import layout_records, write_landmarks

        records = layout_records(ids, problem.positions(ids), gains=gains)
        write_landmarks(records, folder / name, meta={"placer": placer,
                                                      "environment": env.name,
                                                      "seed_index": seed_index})
    # The .json is written last: its presence marks the layout as done.
    write_text_atomic(path, json.dumps({"site_ids": list(ids), "avg_u_n": result.average,
                                "min_u_n": result.minimum, "trace": trace, "info": info}))
    return Layout(env.name, placer, count, ids, result.average, info, seed_index)


# -- trials ------------------------------------------------------------------------------------

def expand_trials(spec: StudySpec, layouts: list[Layout], out: Path) -> list[TrialTask]:
    """Every (layout, trajectory, run) as a trial task, in a fixed order (log environments'
    trials come from :func:`lmplace.study.real.expand_log_trials`)."""
    from lmplace.study.reflector import ReflectorTrialTask, reports_fix

    envs = {env.name: (i, env) for i, env in enumerate(spec.environments)}
    fixes = reports_fix(spec.localizer)
    task_type = ReflectorTrialTask if fixes else TrialTask
    # a localizer without MCL's settings (uses_presets = False) takes only the spec's options
    filter_options = dict(spec.localizer_options) if fixes or not getattr(
        localizer_factory(spec.localizer), "uses_presets", True) else \
        preset_options(spec.preset, "simulated", **spec.localizer_options)
    tasks = []
    for layout in layouts:
        env_index, env = envs[layout.environment]
        if env.log is not None or layout.same_as is not None:
            continue
        map_path = environment_map_path(spec, env, out)
        for i in range(spec.trajectories):
            for j in range(spec.runs):
                tasks.append(task_type(
                    key=trial_key(env.name, layout.name, i, j), environment=env.name,
                    env_index=env_index, map_path=map_path, map_kind=env.kind,
                    map_options=dict(env.options), resolution_m=spec.resolution_m,
                    sensor=spec.sensor, sensor_options=dict(spec.sensor_options),
                    localizer=spec.localizer, localizer_options=dict(filter_options),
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

    from lmplace._io import output_folder

    start = time.perf_counter()
    out = output_folder(out)
    with StudyLock(out):
        return _run_locked(spec, out, executor, on_trial, progress, start)


def check_study_folder(spec: StudySpec, out: Path | str) -> None:
    """What :func:`run_study` checks first, without running anything: the folder is not in
    use, holds results of this spec (or none) and its input files are unchanged."""
    out = Path(out)
    with StudyLock(out):
        _record_spec(spec, out)
        record_inputs(spec, out)


def _resume_hint(spec: StudySpec, out: Path) -> str:
    return f"resume with: lmplace study run {spec.source} --out {out}"


def _run_locked(spec, out, executor, on_trial, progress, start) -> StudyRun:
    from lmplace.registry import get_registry

    _record_spec(spec, out)
    record_inputs(spec, out)
    try:
        layouts = compute_layouts(spec, out, progress=progress)
    except (KeyboardInterrupt, SystemError) as exc:
        if not caused_by_interrupt(exc):
            raise
        raise Interrupted(f"interrupted while placing the layouts (finished layouts are "
                          f"kept); {_resume_hint(spec, out)}") from None
    _write_layout_table(layouts, out)
    if spec.has_logs:
        from lmplace.study.real import LOG_COLUMNS, expand_log_trials

        store = ResultStore(out, COLUMNS + LOG_COLUMNS)
        tasks = expand_trials(spec, layouts, out) + expand_log_trials(spec, layouts, out)
    else:
        from lmplace.study.reflector import FIX_COLUMNS, reports_fix

        store = ResultStore(out, COLUMNS + (FIX_COLUMNS if reports_fix(spec.localizer)
                                            else []))
        tasks = expand_trials(spec, layouts, out)
    todo = [t for t in tasks if t.key not in store]
    skipped = len(tasks) - len(todo)
    if on_trial:
        on_trial(skipped, len(tasks))
    check_trial_memory(spec, executor)
    own = executor is None
    if own:
        executor = get_registry().create("executor", spec.executor, **spec.executor_options)
    done = skipped
    try:
        for _, result in executor.map_unordered(run_task, todo):
            layout = layout_of_key(result["key"])
            store.add(result["key"], [dict(row, layout=layout) for row in result["rows"]],
                      seconds=result["seconds"])
            done += 1
            if on_trial:
                on_trial(done, len(tasks))
    except (KeyboardInterrupt, SystemError) as exc:
        if not caused_by_interrupt(exc):
            raise
        stop = getattr(executor, "terminate", None)
        if stop is not None:
            stop()  # running trials are lost anyway; do not wait for them
        raise Interrupted(f"interrupted; {done} of {len(tasks)} trials done, "
                          f"{_resume_hint(spec, out)}") from None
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
        try:
            old = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError):
            raise InputError("unreadable (not the JSON lmplace writes); delete the folder or "
                             "use another --out", source=path) from None
        if isinstance(old, dict):
            old.pop("source", None)
        if json.loads(json.dumps(data)) != old:
            raise InputError("this folder holds results of a different spec; use another "
                             "--out or delete it", source=path)
    else:
        write_text_atomic(path, json.dumps(data, indent=2))
    write_text_atomic(out / "versions.yaml", yaml.safe_dump(versions(), sort_keys=False))


INPUTS = "inputs.json"


def input_files(spec: StudySpec) -> list[Path]:
    """Every input file a study reads: map files and the images their YAML names, logs,
    traffic files (a log, or a raster and its image), and existing files named by string
    options (masks, layouts)."""
    from lmplace._io import read_yaml

    found: dict[str, None] = {}

    def add(value) -> None:
        if isinstance(value, str) and value and len(value) < 4096:
            p = Path(value)
            if p.is_file():
                found[str(p.resolve())] = None

    def add_raster(value) -> None:
        """A file, and the image a ROS YAML names (maps, traffic rasters)."""
        add(value)
        if isinstance(value, str) and Path(value).suffix.lower() in (".yaml", ".yml") \
                and Path(value).is_file():
            try:
                doc = read_yaml(value)
            except InputError:
                doc = None  # the map reader reports it
            if isinstance(doc, dict) and isinstance(doc.get("image"), str):
                add(str(Path(value).parent / doc["image"]))

    for env in spec.environments:
        add_raster(env.map)
        add(getattr(env, "log", None))
        add_raster(getattr(env, "traffic", None))  # a CARMEN log or a ROS raster
        for value in (env.options or {}).values():
            add(value)
    for options in (spec.placer_options or {}).values():
        for value in (options or {}).values():
            add(value)
    return [Path(p) for p in found]


def record_inputs(spec: StudySpec, out: Path) -> dict[str, str]:
    """Write (first run) or check (resume) ``inputs.json``: the content hash of every input.

    Raises
    ------
    InputError
        An input file changed (or vanished) since the results in ``out`` were computed.
    """
    path = out / INPUTS
    now = {str(p): file_digest(p) for p in input_files(spec)}
    if path.exists():
        try:
            before = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError):
            before = None
        if not isinstance(before, dict):
            raise InputError("unreadable; delete it to accept the current input files",
                             source=path)
        for name, digest in before.items():
            if name not in now:
                raise InputError(f"input file {name} is gone (the study's results were "
                                 "computed with it); restore it or use another --out",
                                 source=path)
            if now[name] != digest:
                raise InputError(f"input file {name} changed since this study's results were "
                                 "computed; restore it, or use another --out to start over",
                                 source=path)
        now = {**before, **now}
    write_text_atomic(path, json.dumps(now, indent=2))
    return now


def check_trial_memory(spec: StudySpec, executor=None) -> None:
    """Refuse (ResourceError) a study whose workers' filters together exceed the budget,
    before any trial starts (the loaded maps are checked when they are loaded)."""
    from lmplace.resources import check_filter_memory

    workers = int(getattr(executor, "workers", None) or 1)
    particles = max([spec.particles, *(getattr(e, "tracking_particles", 0) or 0
                                       for e in spec.environments)])
    check_filter_memory(particles, workers=workers,
                        what=f"{workers} worker(s) running filters of {particles:,} particles")


def _write_layout_table(layouts: list[Layout], out: Path) -> None:
    rows = [{"environment": lay.environment, "placer": lay.placer, "count": lay.count,
             "seed_index": lay.seed_index, "avg_u_n": lay.avg_u_n,
             "site_ids": list(lay.site_ids), "same_as": lay.same_as} for lay in layouts]
    write_text_atomic(out / "layouts.json", json.dumps(rows))
