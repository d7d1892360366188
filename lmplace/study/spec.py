"""Study specification (TOML): what to compare, where, and how often.

A study composes map, sensor, objective, placer, localizer and executor plugins into the paper's
experiments (section VI). See ``docs/studies.md`` for the reference and a worked example. Every
key is checked when the spec is loaded; a bad one raises :class:`~lmplace.errors.InputError`
naming the file and the key. That includes the keys and types of every plugin table
(``[sensor]``, ``[localization.options]``, ``[localization.trajectory]``, environment
``options``, ``[placement.options.<placer>]``, ``[executor]``, a log environment's
``global_options``/``tracking_options``): each is checked against the options the chosen
plugin declares (:meth:`lmplace.registry.Registry.check_options`), before any work starts.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from lmplace.errors import InputError, UnknownPluginError
from lmplace.localization.presets import DEFAULT_PRESET, PRESETS

NO_LANDMARKS = "none"


@dataclass(frozen=True)
class Environment:
    """One map: a file (``map``, with ``kind``), a synthetic environment (``synthetic``), or a
    recorded CARMEN log (``log``: the map is built from it, trials run on its scans; see
    :mod:`lmplace.study.real`)."""

    name: str
    map: str | None = None
    synthetic: str | None = None
    kind: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    # -- log environments only (paper VI-C) --
    log: str | None = None
    scans: tuple[int, int] | None = None
    log_resolution_m: float = 0.1
    map_range_m: float = 40.0
    max_range_m: float | None = None
    landmark_radius_m: float = 0.4
    parts: int = 5
    modes: tuple[str, ...] = ("global", "tracking")
    simulate: bool = True
    simulate_tracking: bool = False
    update_min_m: float = 0.5
    update_min_deg: float = 30.0
    tracking_particles: int = 5000
    tracking_runs: int = 1
    global_options: dict[str, Any] = field(default_factory=dict)
    tracking_options: dict[str, Any] = field(default_factory=dict)
    #: a CORRECTION of the log: the sign of each odometry translation from the truth
    #: (:func:`lmplace.maps.carmen.odometry_sign_from_truth`, docs/real-data.md)
    odometry_sign_from_truth: bool = False
    # -- any environment: traffic weights and clutter sites (docs/installing.md) --
    traffic: str | None = None
    traffic_transform: str | None = None
    allow_clutter: bool = False


#: Fields of :class:`Environment` that only log environments use (left out of ``spec.json``
#: for the others, so folders of earlier studies still resume).
LOG_FIELDS = ("log", "scans", "log_resolution_m", "map_range_m", "max_range_m", "landmark_radius_m",
              "parts", "modes", "simulate", "simulate_tracking", "update_min_m",
              "update_min_deg", "tracking_particles", "tracking_runs", "global_options",
              "tracking_options", "odometry_sign_from_truth")
#: Log-environment fields added later, left out of ``spec.json`` at these defaults (earlier
#: studies resume).
LOG_NEWER_DEFAULTS = {"odometry_sign_from_truth": False}


#: Environment fields left out of ``spec.json`` at their defaults (earlier studies resume).
TRAFFIC_DEFAULTS = {"traffic": None, "traffic_transform": None, "allow_clutter": False}


def _traffic_fields(e, base: Path | None, log: str | None) -> dict[str, Any]:
    """``traffic`` (a CARMEN log or ROS raster; ``"log"``: the environment's own log),
    ``traffic_transform`` (``"x,y,yaw_deg"``) and ``allow_clutter`` of an environment."""
    from lmplace.maps.carmen import MapTransform

    traffic = e.str("traffic")
    if traffic == "log":
        if log is None:
            raise e.fail("traffic", "a file ('log' names the environment's own log, and this "
                         "environment has none)", traffic)
        traffic = log
    elif traffic is not None:
        resolved = Path(traffic) if base is None else (base / traffic)
        if not resolved.is_file():
            raise e.fail("traffic", "an existing CARMEN log or ROS raster (YAML)",
                         str(resolved))
        traffic = str(resolved.resolve())
    transform = e.str("traffic_transform")
    if transform is not None:
        MapTransform.parse(transform, field=e.key("traffic_transform"))
    return {"traffic": traffic, "traffic_transform": transform,
            "allow_clutter": e.bool("allow_clutter", False)}
#: Spec fields added after studies were first run, with their defaults: left out of
#: ``spec.json`` at these values.
NEWER_DEFAULTS = {"baseline_seeds": 1, "candidates": "visible", "amcl_options": {},
                  "placement_sensor": None, "placement_sensor_options": {},
                  "count_placer": "greedy"}


@dataclass(frozen=True)
class StudySpec:
    """A validated study specification (see ``docs/studies.md``)."""

    name: str
    seed: int
    environments: tuple[Environment, ...]
    sensor: str = "likelihood-field"
    sensor_options: dict[str, Any] = field(default_factory=dict)
    resolution_m: float = 0.5
    n_theta: int = 4
    engine: str = "fast"
    normalization: str = "self"
    objective: str = "avg"
    placers: tuple[str, ...] = ("greedy", "contour", "space", "random", "min-u")
    counts: tuple[int, ...] | str = "auto"
    epsilon: float = 1.0
    placer_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    curve_landmarks: int = 0
    baseline_seeds: int = 1
    candidates: str = "visible"
    #: the sensor the layouts are placed (and their uniqueness computed) with, when not the
    #: trials' ``sensor`` (``[placement.sensor]``; docs/reflectors.md)
    placement_sensor: str | None = None
    placement_sensor_options: dict[str, Any] = field(default_factory=dict)
    #: the placer whose own stop fixes ``counts = "auto"``
    count_placer: str = "greedy"
    localizer: str = "mcl"
    preset: str = "paper"
    localizer_options: dict[str, Any] = field(default_factory=dict)
    #: the filter options of ``amcl_params`` (also in ``localizer_options``): log trials take
    #: them under their environment's mode options
    amcl_options: dict[str, Any] = field(default_factory=dict)
    particles: int = 10000
    trajectories: int = 10
    runs: int = 1
    steps: int = 10
    report_steps: tuple[int, ...] = (2, 3, 4, 5, 10)
    radius_m: float = 1.5
    trajectory_options: dict[str, Any] = field(default_factory=dict)
    executor: str = "process"
    executor_options: dict[str, Any] = field(default_factory=dict)
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        for env in data["environments"]:
            if env.get("log") is None:
                for key in LOG_FIELDS:
                    env.pop(key, None)
            for key, default in {**TRAFFIC_DEFAULTS, **LOG_NEWER_DEFAULTS}.items():
                if env.get(key) == default:
                    env.pop(key, None)
        # The scans a log trial integrates follow from its options (AMCL's trigger with an
        # AMCL motion model): recorded where it is not lmplace's distance rule, so a folder
        # run under the other rule does not resume.
        for env, entry in zip(self.environments, data["environments"], strict=True):
            if env.log is not None:
                rules = {m: log_update_rule(log_options(self, env, m)) for m in env.modes}
                if any(r != "distance" for r in rules.values()):
                    entry["update_rule"] = rules
        # Keys at their defaults are left out, so folders of earlier studies still resume.
        for key, default in NEWER_DEFAULTS.items():
            if data.get(key) == default:
                data.pop(key)
        return data

    @property
    def has_logs(self) -> bool:
        return any(env.log is not None for env in self.environments)


def log_options(spec: StudySpec, env: Environment, mode: str) -> dict[str, Any]:
    """The filter options of a log trial: the spec's preset for ``mode``, updated by
    ``amcl_params``' filter options, updated by the environment's ``{mode}_options``."""
    from lmplace.localization.presets import preset_options

    own = env.global_options if mode == "global" else env.tracking_options
    return preset_options(spec.preset, mode, **{**spec.amcl_options, **own})


def log_update_rule(options: dict[str, Any]) -> str:
    """``"nav2"`` (AMCL's trigger, :func:`lmplace.localization.amcl.nav2_update_indices`)
    when the options run one of AMCL's motion models (``amcl_params``, ``preset = "amcl"``),
    else ``"distance"``: what ``lmplace localize --log`` does."""
    from lmplace.localization.motion import AMCL_MOTION_MODELS

    return "nav2" if str(options.get("motion_model", "thrun")) in AMCL_MOTION_MODELS \
        else "distance"


#: Size bound of a study spec file.
MAX_SPEC_BYTES = 1_000_000
#: Largest whole number a spec may give (seeds, counts): numpy's int64.
MAX_INT = 2**63 - 1
#: Environment names become folder names under the output folder.
_PLAIN_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$")


class _Reader:
    """Typed access to a TOML table with errors naming the dotted key."""

    def __init__(self, table: dict, path: str, prefix: str = ""):
        self.table, self.path, self.prefix = table, path, prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, name: str, expected: str, value: Any = None) -> InputError:
        got = "" if value is None else f", got {value!r}"
        return InputError(f"expected {expected}{got}", source=self.path, field=self.key(name))

    def get(self, name: str, default: Any = None) -> Any:
        self.used.add(name)
        return self.table.get(name, default)

    def str(self, name: str, default: str | None = None, choices=None) -> str | None:
        value = self.get(name, default)
        if value is None:
            return None
        if not isinstance(value, str) or not value:
            raise self.fail(name, "a non-empty string", value)
        if choices is not None and value not in choices:
            raise self.fail(name, "one of " + ", ".join(map(repr, choices)), value)
        return value

    def int(self, name: str, default: int, minimum: int = 0) -> int:
        value = self.get(name, default)
        if (isinstance(value, bool) or not isinstance(value, int) or value < minimum
                or value > MAX_INT):  # a 400-digit number overflows numpy later
            raise self.fail(name, f"a whole number in {minimum}..{MAX_INT}",
                            str(value)[:40] if isinstance(value, int) else value)
        return value

    def float(self, name: str, default: float, *, positive: bool = True) -> float:
        value = self.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or (isinstance(value, int) and value.bit_length() > 1000) \
                or not math.isfinite(value) or (positive and value <= 0) or value < 0:
            raise self.fail(name, "a number > 0" if positive else "a number >= 0",
                            str(value)[:40] if isinstance(value, int) else value)
        return float(value)

    def table_(self, name: str) -> _Reader:
        value = self.get(name, {})
        if not isinstance(value, dict):
            raise self.fail(name, "a table", value)
        return _Reader(value, self.path, f"{self.key(name)}.")

    def options(self, name: str) -> dict[str, Any]:
        value = self.get(name, {})
        if not isinstance(value, dict):
            raise self.fail(name, "a table of options", value)
        return dict(value)

    def bool(self, name: str, default: bool) -> bool:
        value = self.get(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, "true or false", value)
        return value

    def int_list(self, name: str, default, minimum: int = 1) -> tuple[int, ...]:
        value = self.get(name, default)
        if not isinstance(value, list | tuple) or not value or any(
                isinstance(v, bool) or not isinstance(v, int) or v < minimum for v in value):
            raise self.fail(name, f"a non-empty list of whole numbers >= {minimum}", value)
        return tuple(value)

    def check_unknown(self) -> None:
        for name in self.table:
            if name not in self.used:
                raise InputError("unknown key", source=self.path, field=self.key(name))


def load_spec(path: Path | str, *, registry=None) -> StudySpec:
    """Read and validate a study spec; relative map paths resolve against the spec's folder."""
    from lmplace._io import read_text

    path = Path(path)
    text = read_text(path, max_bytes=MAX_SPEC_BYTES, what="study spec")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({str(exc)[:120]})", source=path) from None
    except RecursionError:
        raise InputError("not valid TOML (nested too deeply)", source=path) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"not valid TOML ({str(exc)[:80]})", source=path) from None
    return parse_spec(doc, source=str(path), base=path.parent, registry=registry)


def parse_spec(doc: dict, *, source: str = "<spec>", base: Path | None = None,
               registry=None) -> StudySpec:
    """Validate a spec given as a dict (the TOML document)."""
    from lmplace.registry import get_registry

    registry = registry or get_registry()
    r = _Reader(doc, source)
    name = r.str("name", "study")
    seed = r.int("seed", 0)

    envs = r.get("environments")
    if not isinstance(envs, list) or not envs:
        raise r.fail("environments", "a non-empty array of tables ([[environments]])", envs)
    environments = []
    env_keys: list[set] = []  # the keys each environment table sets
    for i, table in enumerate(envs):
        if not isinstance(table, dict):
            raise r.fail(f"environments[{i}]", "a table", table)
        e = _Reader(table, source, f"environments[{i}].")
        synthetic = e.str("synthetic")
        map_path = e.str("map")
        log_path = e.str("log")
        if sum(v is not None for v in (synthetic, map_path, log_path)) != 1:
            raise e.fail("map", "exactly one of 'map' (a file), 'synthetic' (a kind) or 'log' "
                         "(a CARMEN log)")
        if log_path is not None:
            environments.append(_log_environment(e, log_path, base))
            env_keys.append(set(table))
            e.check_unknown()
            continue
        if synthetic is not None:
            from lmplace.maps.synthetic import ENVIRONMENTS

            if synthetic not in ENVIRONMENTS:
                raise e.fail("synthetic", "one of " + ", ".join(ENVIRONMENTS), synthetic)
        if map_path is not None:
            resolved = Path(map_path) if base is None else (base / map_path)
            if not resolved.exists():
                raise e.fail("map", "an existing map file", str(resolved))
            map_path = str(resolved.resolve())
        kind = e.str("kind")
        if kind is not None:
            _check_plugin(registry, "map", kind, source, e.key("kind"))
        env_name = e.str("name", None)
        if env_name is None:  # derived from the map file: reduced by the one path rule
            from lmplace._io import safe_file_name

            env_name = synthetic or safe_file_name(Path(map_path).stem)
        map_options = e.options("options")
        _check_map_options(registry, kind, map_path, map_options, source, e.key("options."))
        environments.append(Environment(env_name, map_path, synthetic, kind, map_options,
                                        **_traffic_fields(e, base, None)))
        e.check_unknown()
    names = [env.name for env in environments]
    for i, env_name in enumerate(names):
        if not _PLAIN_NAME.match(env_name) or env_name in (".", ".."):
            raise r.fail(f"environments[{i}].name", "a plain name (letters, digits, '.', '-', "
                         "'_'; it names folders inside the output folder)", env_name[:60])
    if len(set(names)) != len(names):
        raise r.fail("environments", "unique environment names", names)

    s = r.table_("sensor")
    sensor = s.str("plugin", "likelihood-field")
    _check_plugin(registry, "sensor", sensor, source, s.key("plugin"))
    sensor_options = {k: v for k, v in s.table.items() if k != "plugin"}
    s.used.update(sensor_options)
    registry.check_options("sensor", sensor, sensor_options, source=source, prefix="sensor.")

    u = r.table_("uniqueness")
    resolution_m = u.float("resolution_m", 0.5)
    n_theta = u.int("n_theta", 4, minimum=1)
    engine = u.str("engine", "fast")
    _check_plugin(registry, "engine", engine, source, u.key("engine"))
    normalization = u.str("normalization", "self", choices=("self", "bound"))
    u.check_unknown()

    p = r.table_("placement")
    objective = p.str("objective", "avg")
    _check_plugin(registry, "objective", objective, source, p.key("objective"))
    placers_value = p.get("placers", ["none", "greedy", "contour", "space", "random", "min-u"])
    if not isinstance(placers_value, list) or not placers_value or not all(
            isinstance(v, str) for v in placers_value):
        raise p.fail("placers", "a non-empty list of placer names", placers_value)
    for pl in placers_value:
        if pl != NO_LANDMARKS:
            _check_plugin(registry, "placer", pl, source, p.key("placers"))
    counts_value = p.get("counts", "auto")
    counts: tuple[int, ...] | str
    if counts_value == "auto":
        from lmplace.placement.place import check_stop_rule

        # "auto" is the greedy stop rule's count: an objective it cannot end needs counts
        check_stop_rule(objective, None, source=source,
                        labels={"objective": p.key("objective"), "count": p.key("counts")})
        counts = "auto"
    else:
        counts = p.int_list("counts", counts_value)
    epsilon = p.float("epsilon", 1.0, positive=False)
    curve = p.int("curve_landmarks", 0)
    n_baseline_seeds = p.int("baseline_seeds", 1, minimum=1)
    from lmplace.uniqueness.problem import CANDIDATE_SETS

    candidates = p.str("candidates", "visible", choices=CANDIDATE_SETS)
    placement_sensor_options = p.options("sensor")
    placement_sensor = placement_sensor_options.pop("plugin", None)
    if "sensor" in p.table:
        if not isinstance(placement_sensor, str) or not placement_sensor:
            raise p.fail("sensor.plugin", "a sensor plugin name", placement_sensor)
        _check_plugin(registry, "sensor", placement_sensor, source, p.key("sensor.plugin"))
        registry.check_options("sensor", placement_sensor, placement_sensor_options,
                               source=source, prefix=p.key("sensor."))
    count_placer = p.str("count_placer", "greedy")
    if count_placer not in placers_value and count_placer != "greedy":
        raise p.fail("count_placer", "a placer listed in 'placers'", count_placer)
    options = p.options("options")
    for pl, opts in options.items():
        if pl not in placers_value:
            raise p.fail(f"options.{pl}", "options only for placers listed in 'placers'", pl)
        if not isinstance(opts, dict):
            raise p.fail(f"options.{pl}", "a table", opts)
        if pl != NO_LANDMARKS:
            registry.check_options("placer", pl, opts, source=source,
                                   prefix=p.key(f"options.{pl}."))
    p.check_unknown()

    loc = r.table_("localization")
    localizer = loc.str("plugin", "mcl")
    _check_plugin(registry, "localizer", localizer, source, loc.key("plugin"))
    preset = loc.str("preset", DEFAULT_PRESET, choices=tuple(PRESETS))
    particles = loc.int("particles", 10000, minimum=1)
    trajectories = loc.int("trajectories", 10, minimum=1)
    runs = loc.int("runs", 1, minimum=1)
    steps = loc.int("steps", 10, minimum=1)
    report_steps = loc.int_list("report_steps", [s for s in (2, 3, 4, 5, 10) if s <= steps])
    if max(report_steps) > steps:
        raise loc.fail("report_steps", f"steps <= steps ({steps})", list(report_steps))
    radius_m = loc.float("radius_m", 1.5)
    localizer_options = loc.options("options")
    registry.check_options("localizer", localizer, localizer_options, source=source,
                           prefix=loc.key("options."))
    amcl_path = loc.str("amcl_params")
    if amcl_path is not None:  # the user's AMCL under what the spec sets explicitly
        from lmplace.localization.amcl import read_amcl_params
        from lmplace.localization.option_order import amcl_layers, resolve_options

        params = read_amcl_params(Path(amcl_path) if base is None else base / amcl_path)
        amcl = amcl_layers(params)
        # explicit (the spec's own keys) > AMCL > preset (applied per trial kind by the
        # runner) > default: lmplace.localization.option_order
        localizer_options = resolve_options(explicit=localizer_options,
                                            amcl=amcl.filter).values
        sensor_options = resolve_options(explicit=sensor_options, amcl=amcl.sensor).values
        registry.check_options("sensor", sensor, sensor_options, source=source,
                               prefix="sensor.")
        particles = resolve_options(
            explicit={"n_particles": particles} if "particles" in loc.table else None,
            amcl=amcl.run).values["n_particles"]
        amcl_options = params.filter_options()
        # log environments: AMCL's update thresholds and particle count where they set none
        update_m, update_deg = params.update_thresholds()
        logs = iter(env_keys)
        for i, env in enumerate(environments):
            if env.log is None:
                continue
            keys = next(logs)
            environments[i] = replace(env, **{
                k: v for k, v in (("update_min_m", update_m), ("update_min_deg", update_deg),
                                  ("tracking_particles", params.max_particles))
                if k not in keys})
    else:
        amcl_options = {}
    trajectory_options = loc.options("trajectory")
    trajectory_option_set().check(trajectory_options, owner="random trajectories",
                                  source=source, prefix=loc.key("trajectory."))
    for i, env in enumerate(environments):
        if env.log is not None:
            for mode in ("global", "tracking"):
                registry.check_options("localizer", localizer, getattr(env, f"{mode}_options"),
                                       source=source,
                                       prefix=f"environments[{i}].{mode}_options.")
    loc.check_unknown()

    x = r.table_("executor")
    executor = x.str("plugin", "process")
    _check_plugin(registry, "executor", executor, source, x.key("plugin"))
    executor_options = {k: v for k, v in x.table.items() if k != "plugin"}
    x.used.update(executor_options)
    registry.check_options("executor", executor, executor_options, source=source,
                           prefix="executor.")
    r.check_unknown()

    return StudySpec(
        name=name, seed=seed, environments=tuple(environments), sensor=sensor,
        sensor_options=sensor_options, resolution_m=resolution_m, n_theta=n_theta,
        engine=engine, normalization=normalization, objective=objective,
        placers=tuple(placers_value), counts=counts, epsilon=epsilon, placer_options=options,
        curve_landmarks=curve, baseline_seeds=n_baseline_seeds, candidates=candidates,
        placement_sensor=placement_sensor, placement_sensor_options=placement_sensor_options,
        count_placer=count_placer,
        localizer=localizer, preset=preset, localizer_options=localizer_options,
        amcl_options=amcl_options, particles=particles, trajectories=trajectories, runs=runs,
        steps=steps,
        report_steps=tuple(sorted(set(report_steps))), radius_m=radius_m,
        trajectory_options=trajectory_options, executor=executor,
        executor_options=executor_options, source=source,
    )


def _log_environment(e: _Reader, log_path: str, base: Path | None) -> Environment:
    """A ``log = "..."`` environment (paper VI-C; keys in docs/studies.md)."""
    resolved = Path(log_path) if base is None else (base / log_path)
    if not (resolved.is_file() or resolved.is_dir()):
        raise e.fail("log", "an existing CARMEN log file, ROS 1 .bag or ROS 2 bag folder",
                     str(resolved))
    stem = resolved.name
    for suffix in (".gz", ".log", ".txt"):
        stem = stem.removesuffix(suffix)
    name = e.str("name", None)
    if name is None:  # derived from the log's file name: reduced by the one path rule
        from lmplace._io import safe_file_name

        name = safe_file_name(stem, fallback="log")
    for key in ("kind", "options"):
        if key in e.table:
            raise e.fail(key, "no map 'kind'/'options' with 'log' (the map is built from it)")
    modes = e.get("modes", ["global", "tracking"])
    if not isinstance(modes, list) or not modes or any(m not in ("global", "tracking")
                                                        for m in modes):
        raise e.fail("modes", "a non-empty list of 'global' and/or 'tracking'", modes)
    scans = e.get("scans")
    if scans is not None:
        if not (isinstance(scans, list) and len(scans) == 2 and all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in scans)
                and scans[0] < scans[1]):
            raise e.fail("scans", "[start, stop] with 0 <= start < stop (scan indices)", scans)
        scans = (scans[0], scans[1])
    max_range = e.get("max_range_m")
    max_range_m = None if max_range is None else e.float("max_range_m", 10.0)
    options = {}
    for mode in ("global", "tracking"):
        options[mode] = e.options(f"{mode}_options")
    return Environment(
        name=name, log=str(resolved.resolve()), scans=scans,
        log_resolution_m=e.float("resolution_m", 0.1), map_range_m=e.float("map_range_m", 40.0),
        max_range_m=max_range_m, landmark_radius_m=e.float("landmark_radius_m", 0.4),
        parts=e.int("parts", 5, minimum=1), modes=tuple(dict.fromkeys(modes)),
        simulate=e.bool("simulate", True), simulate_tracking=e.bool("simulate_tracking", False),
        update_min_m=e.float("update_min_m", 0.5, positive=False),
        update_min_deg=e.float("update_min_deg", 30.0),
        tracking_particles=e.int("tracking_particles", 5000, minimum=1),
        tracking_runs=e.int("tracking_runs", 1, minimum=1),
        global_options=options["global"], tracking_options=options["tracking"],
        odometry_sign_from_truth=_sign_correction(e, resolved),
        **_traffic_fields(e, base, str(resolved.resolve())))


def _sign_correction(e: _Reader, log_path: Path) -> bool:
    """``odometry_sign_from_truth``: true or false; true needs a log with truth poses (a CARMEN
    log's corrected poses, a bag's truth topic or ``/tf`` from the map frame)."""
    value = e.bool("odometry_sign_from_truth", False)
    if value:
        from lmplace.maps.logs import read_log_quietly

        # the trials read the same cached log; the warning is said once at expansion
        truth = read_log_quietly(str(log_path.resolve())).info.get("truth")
        if truth == "odometry":
            raise e.fail("odometry_sign_from_truth", "false for a log without truth poses (the "
                         "correction takes the sign from the truth; the bag has none)", value)
    return value


def _check_plugin(registry, kind: str, name: str, source: str, key: str) -> None:
    try:
        registry.get(kind, name)
    except UnknownPluginError as exc:
        raise InputError(str(exc), source=source, field=key) from None


def trajectory_option_set():
    """Options of ``[localization.trajectory]``: the keywords of
    :func:`~lmplace.localization.trajectories.random_trajectory` (after its positional
    arguments) and of :func:`~lmplace.localization.trajectories.random_path` it forwards to."""
    from lmplace.localization.trajectories import random_path, random_trajectory
    from lmplace.options import OptionSet, options_from

    own = options_from(random_trajectory, skip=5)  # map, sensor, landmark_ids, n_steps, rng
    path = options_from(random_path, skip=3)  # map, n_steps, rng
    return OptionSet(own.options + tuple(o for o in path if o.name not in own), path.open)


def _check_map_options(registry, kind: str | None, map_path: str | None, options: dict,
                       source: str, prefix: str) -> None:
    """Environment ``options`` against the map kind's declared options (the host passes
    ``working_resolution_m`` itself). Synthetic environments are occupancy grids; a file's kind
    is chosen from its suffix as :func:`lmplace.maps.load_map` does (an ambiguous suffix is
    reported when the map is loaded)."""
    from lmplace.maps import kinds_for_suffix

    if kind is None:
        claimed = (["occupancy-grid"] if map_path is None
                   else kinds_for_suffix(Path(map_path).suffix, registry))
        if len(claimed) != 1:
            return
        kind = claimed[0]
    entry = registry.get("map", kind)
    entry.options.without("working_resolution_m").check(options, owner=entry.label,
                                                        source=source, prefix=prefix)
    if kind == "occupancy-grid":  # thresholds overriding the map YAML's (docs/maps.md)
        from lmplace.maps.ros import check_threshold_overrides

        check_threshold_overrides(options.get("occupied_thresh"), options.get("free_thresh"),
                                  fields=(prefix + "occupied_thresh", prefix + "free_thresh"),
                                  source=source)
