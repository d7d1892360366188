"""``lmplace localize``: global localization over random trajectories, or MCL on a real log."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import typer

from lmplace.cli._common import (
    EXECUTION_PANEL,
    FILTER_PANEL,
    LOG_PANEL,
    MAP_PANEL,
    SENSOR_PANEL,
    BaseFrameOption,
    FovOption,
    IncidenceOption,
    MapArgument,
    MapKindOption,
    OdomTopicOption,
    ResolutionOption,
    ScanTopicOption,
    SeparationOption,
    TruthTopicOption,
    console,
    load_map,
    progress_bar,
)
from lmplace.errors import InputError

#: The presets' names and the default one, for the help text without importing
#: lmplace.localization.presets at start-up (it imports numpy through its amcl preset);
#: tests/cli/test_startup.py checks them against the presets.
PRESET_NAMES = ("paper", "plain", "amcl")
DEFAULT_PRESET = "paper"

app = typer.Typer()


def _alphas(text: str | None):
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) and v >= 0 for v in values):
        raise InputError(f"expected four numbers >= 0 (a1,a2,a3,a4), got {text!r}",
                         field="--alphas")
    return values


def _write_csv(path: Path, rows: list[dict]) -> None:
    from lmplace._io import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                             for k, v in r.items()})


@app.command("localize")
def localize(
    map_path: Path = MapArgument,
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the CSV and the figure."),
    map_kind: str = MapKindOption,
    resolution: float = ResolutionOption,
    landmarks: Path = typer.Option(None, "--landmarks", help="Landmark layout (landmarks.yaml "
                                   "or .csv) installed in the map.", rich_help_panel=MAP_PANEL),
    sensor_name: str = typer.Option("likelihood-field", "--sensor", help="Sensor plugin "
                                    "(see `lmplace plugins --kind sensor`).",
                                    rich_help_panel=SENSOR_PANEL),
    fov_deg: float = FovOption,
    beams: int = typer.Option(61, "--beams", help="Simulated beams per scan (logs: the log's).",
                              rich_help_panel=SENSOR_PANEL),
    max_range: float = typer.Option(None, "--max-range", help="Laser range limit, metres "
                                    "(default: the sensor's, 10).", rich_help_panel=SENSOR_PANEL),
    range_noise: float = typer.Option(0.05, "--range-noise", help="Simulated range noise std, m.",
                                      rich_help_panel=SENSOR_PANEL),
    fn_rate: float = typer.Option(0.05, "--fn-rate", help="Landmark false negatives (simulated "
                                  "detections).", rich_help_panel=SENSOR_PANEL),
    fp_rate: float = typer.Option(0.01, "--fp-rate", help="Landmark false positives (simulated "
                                  "detections).", rich_help_panel=SENSOR_PANEL),
    incidence_limit_deg: float = IncidenceOption,
    min_separation_deg: float = SeparationOption,
    particles: int = typer.Option(10000, "--particles", help="Particles.",
                                  rich_help_panel=FILTER_PANEL),
    amcl_params: Path = typer.Option(None, "--amcl-params", help="Your AMCL parameters (nav2 "
                                     "params YAML or ROS 1 amcl YAML): weighting, sigma_hit, "
                                     "z_hit/z_rand, beams, alphas, KLD particle counts, update "
                                     "thresholds (docs/localization.md).",
                                     rich_help_panel=FILTER_PANEL),
    localizer_name: str = typer.Option("mcl", "--localizer", help="Localizer plugin (see "
                                       "`lmplace plugins --kind localizer`); it gets the "
                                       "preset's options and the filter flags.",
                                       rich_help_panel=FILTER_PANEL),
    preset: str = typer.Option(DEFAULT_PRESET, "--preset", help="Filter settings: "
                               + ", ".join(PRESET_NAMES) + " (docs/localization.md). amcl: nav2's "
                               "likelihood_field weighting (1 + sum p^3, z_hit = z_rand = "
                               "0.5), nav2's beam rule (every floor((n-1)/59)-th beam, invalid "
                               "ones skipped), nav2's differential motion model (alphas 0.2), "
                               "nav2's estimate (mean of the heaviest cluster) and on logs "
                               "nav2's update trigger (|dx| or |dy| or |dtheta|); lmplace's: "
                               "the fixed --particles count and the --update-min-m/-deg "
                               "thresholds (--amcl-params adds nav2's KLD counts, thresholds "
                               "and recovery).", rich_help_panel=FILTER_PANEL),
    alphas: str = typer.Option(None, "--alphas", help="Odometry noise a1,a2,a3,a4.",
                               rich_help_panel=FILTER_PANEL),
    resampler: str = typer.Option(None, "--resampler", help="systematic (default), "
                                  "stratified, residual or multinomial.",
                                  rich_help_panel=FILTER_PANEL),
    resample_neff: float = typer.Option(None, "--resample-neff", help="Resample only when "
                                        "N_eff < this fraction of the particles.",
                                        rich_help_panel=FILTER_PANEL),
    beam_step: int = typer.Option(None, "--beam-step", help="Use every n-th beam (default 1).",
                                  rich_help_panel=FILTER_PANEL),
    max_beams: int = typer.Option(None, "--max-beams", help="At most this many beams "
                                  "(default: the preset's).", rich_help_panel=FILTER_PANEL),
    temperature: float = typer.Option(None, "--temperature", help="Divide the scan "
                                      "log-likelihood by this (default: the preset's).",
                                      rich_help_panel=FILTER_PANEL),
    z_rand: float = typer.Option(None, "--z-rand", help="Weight of the uniform beam component "
                                 "(z_hit = 1 - z_rand; default: the preset's).",
                                 rich_help_panel=FILTER_PANEL),
    log: Path = typer.Option(None, "--log", help="Run on a recorded log instead of simulated "
                             "trajectories: a CARMEN log (corrected poses are the truth), a ROS "
                             "1 .bag or a ROS 2 bag folder.", rich_help_panel=LOG_PANEL),
    scan_topic: str = ScanTopicOption,
    odom_topic: str = OdomTopicOption,
    truth_topic: str = TruthTopicOption,
    base_frame: str = BaseFrameOption,
    map_transform: str = typer.Option(None, "--map-transform",
                                      help="x,y,yaw_deg from the log's frame to the map's.",
                                      rich_help_panel=LOG_PANEL),
    mode: str = typer.Option(None, "--mode", help="With --log: tracking (default) or global.",
                             rich_help_panel=LOG_PANEL),
    source: str = typer.Option("real", "--source", help="With --log: real scans (landmark "
                               "detections simulated on them) or sim (scans simulated at the "
                               "log's poses).", rich_help_panel=LOG_PANEL),
    update_min_m: float = typer.Option(0.5, "--update-min-m", help="With --log: integrate a "
                                       "scan after this much travel, metres.",
                                       rich_help_panel=LOG_PANEL),
    update_min_deg: float = typer.Option(30.0, "--update-min-deg", help="With --log: ... or "
                                         "this much turn, degrees.", rich_help_panel=LOG_PANEL),
    landmark_radius: float = typer.Option(0.4, "--landmark-radius", help="With --log: a real "
                                          "beam ending this close to a landmark is a landmark "
                                          "beam, metres.", rich_help_panel=LOG_PANEL),
    odometry_sign_from_truth: bool = typer.Option(
        False, "--odometry-sign-from-truth", help="With --log: a CORRECTION of the log, not "
        "its reading: where the truth steps backward and the odometry forward (or the other "
        "way), negate the odometry's translation (for logs whose odometry never reverses, "
        "e.g. Freiburg 079; `lmplace maps check-log`).", rich_help_panel=LOG_PANEL),
    trajectories: int = typer.Option(10, "--trajectories", help="Random trajectories.",
                                     rich_help_panel=EXECUTION_PANEL),
    steps: int = typer.Option(10, "--steps", help="Measurement steps per trajectory.",
                              rich_help_panel=EXECUTION_PANEL),
    runs: int = typer.Option(1, "--runs", help="Filter runs per trajectory.",
                             rich_help_panel=EXECUTION_PANEL),
    seed: int = typer.Option(0, "--seed", help="Seed of trajectories and filter.",
                             rich_help_panel=EXECUTION_PANEL),
    radius: float = typer.Option(1.5, "--radius", help="Radius of the 'near the truth' "
                                 "fraction, metres.", rich_help_panel=EXECUTION_PANEL),
    converged: float = typer.Option(1.0, "--converged", help="Error (m) the mean pose must "
                                    "stay below to count as converged.",
                                    rich_help_panel=EXECUTION_PANEL),
) -> None:
    """Localize along random trajectories (paper Fig. 4) or a real log (--log, Fig. 8)."""
    from lmplace._io import output_folder
    from lmplace.cli._common import read_amcl, reflector_options, resolve_sensor_options
    from lmplace.resources import check_filter_memory

    _check_flags(seed=seed, beams=beams, radius=radius, converged=converged, log=log,
                 mode=mode, source=source, map_transform=map_transform,
                 sign_from_truth=odometry_sign_from_truth,
                 counts={"--trajectories": trajectories, "--steps": steps,
                         "--particles": particles, "--runs": runs, "--beam-step": beam_step,
                         "--max-beams": max_beams})
    mode = mode or "tracking"
    refl = reflector_options(sensor_name, incidence_limit_deg, min_separation_deg)
    check_filter_memory(particles)
    output_folder(out)
    amcl = None if amcl_params is None else read_amcl(amcl_params, planning=False)
    run = _run_options(dict(n_particles=particles, update_min_m=update_min_m,
                            update_min_deg=update_min_deg), amcl)
    particles = run.values["n_particles"]
    if run.sources["n_particles"] == "amcl":
        # AMCL allocates max_particles at start: estimate it before any filter exists
        check_filter_memory(particles, what=f"a filter of {particles:,} particles "
                            f"(max_particles of {amcl_params})")
    given = _filter_flags(resampler=resampler, beam_step=beam_step,
                          resample_neff_ratio=resample_neff, max_beams=max_beams,
                          temperature=temperature, alphas=_alphas(alphas), z_rand=z_rand)
    opts, make_localizer = _filter(localizer_name, preset, "simulated" if log is None
                                   else mode, given, amcl)
    m = load_map(map_path, map_kind, resolution)
    ids = _landmark_ids(landmarks, m)
    sensor_options = resolve_sensor_options(dict(
        range_noise_m=range_noise, false_negative_rate=fn_rate, false_positive_rate=fp_rate,
        fov_deg=fov_deg, n_beams=beams, max_range_m=max_range), amcl)
    if log is None:
        sensor = _sensor(sensor_name, {**(
            sensor_options.values if sensor_name == "likelihood-field"
            # another sensor keeps its own defaults (a reflector scanner's 360°, 30 m, 2 cm):
            # it gets only the sensor flags given
            else sensor_options.from_("explicit")), **refl})
        out.mkdir(parents=True, exist_ok=True)
        _simulated(m, sensor, ids, out, trajectories, steps, particles, runs, seed, radius,
                   opts, make_localizer)
        return
    recorded = _read_log(log, map_transform, dict(
        scan_topic=scan_topic, odom_topic=odom_topic, truth_topic=truth_topic,
        base_frame=base_frame), odometry_sign_from_truth)
    sensor = _sensor(sensor_name, {**_log_sensor_options(sensor_options.values, recorded,
                                                         fov_deg), **refl})
    out.mkdir(parents=True, exist_ok=True)
    _on_log(m, sensor, ids, recorded, Path(log).name, out, opts=opts, mode=mode,
            particles=particles, seed=seed, radius=radius, converged=converged,
            trial=dict(source=source, update_min_m=run.values["update_min_m"],
                       update_min_deg=run.values["update_min_deg"],
                       landmark_radius_m=landmark_radius, make_localizer=make_localizer))


def _check_flags(*, seed, beams, radius, converged, log, mode, source, map_transform,
                 sign_from_truth, counts: dict) -> None:
    """The flags' values and combinations, each refused in one line naming the flag."""
    from lmplace.localization.trials import LOG_MODES, LOG_SOURCES
    from lmplace.validation import (
        check_common_options,
        check_number,
        check_seed,
        check_whole,
        requires,
    )

    check_common_options(beams=beams)
    check_seed(seed)
    for option, value in counts.items():
        check_whole(value, option)
    check_number(radius, "--radius", positive=True)
    check_number(converged, "--converged", positive=True)
    requires({"--mode": mode, "--map-transform": map_transform,
              "--odometry-sign-from-truth": sign_from_truth or None}, "--log",
             log is not None)
    if log is not None:
        if (mode or "tracking") not in LOG_MODES:
            raise InputError(f"expected tracking or global, got {mode!r}", field="--mode")
        if source not in LOG_SOURCES:
            raise InputError(f"expected real or sim, got {source!r}", field="--source")


def _filter_flags(*, z_rand, **flags) -> dict:
    """The localizer options of the filter flags given (``--z-rand`` sets ``z_hit`` too)."""
    given = {k: v for k, v in flags.items() if v is not None}
    if z_rand is not None:
        given.update(z_hit=1.0 - z_rand, z_rand=z_rand)
    return given


def _filter(localizer_name: str, preset: str, kind: str, given: dict, amcl):
    """``(options, factory)`` of the localizer: its options in the one order (flags > AMCL
    file > preset, lmplace.localization.option_order), checked before any map is read."""
    from lmplace.localization.option_order import resolve_options
    from lmplace.localization.presets import preset_options

    filters = resolve_options(explicit=given, amcl=None if amcl is None else amcl.filter,
                              preset=preset_options(preset, kind))
    opts = _for_localizer(localizer_name, filters.values, filters.from_("explicit", "amcl"))
    labels = {k: _filter_label(k, filters.sources[k], preset) for k in opts}
    return opts, _localizer(localizer_name, opts, labels)


def _landmark_ids(landmarks: Path | None, m) -> tuple[int, ...]:
    if landmarks is None:
        return ()
    from lmplace.placement.landmarks import read_landmarks

    return tuple(int(i) for i in read_landmarks(landmarks, m))


def _run_options(flags: dict, amcl):
    """Particles and update thresholds: a flag given > the AMCL file's > the flag's default
    (docs/localization.md, "Your AMCL parameters")."""
    from lmplace.cli._common import given_flags
    from lmplace.localization.option_order import resolve_options

    parameters = {"n_particles": "particles"}
    given = given_flags()
    return resolve_options(
        explicit={k: v for k, v in flags.items() if parameters.get(k, k) in given},
        amcl=None if amcl is None else amcl.run, default=flags)


def _filter_label(option: str, source: str, preset: str) -> str:
    """How the user set a localizer option, for a message refusing it."""
    if source == "explicit":
        return FILTER_FLAGS[option]
    if source == "amcl":
        return f"{option} (from --amcl-params)"
    return f"{option} (from --preset {preset}; --preset plain sets none)"


#: CLI flags of localizer options, for messages naming what the user typed.
FILTER_FLAGS = {"resampler": "--resampler", "beam_step": "--beam-step",
                "resample_neff_ratio": "--resample-neff", "max_beams": "--max-beams",
                "temperature": "--temperature", "z_hit": "--z-rand", "z_rand": "--z-rand",
                "alphas": "--alphas"}


def _localizer(name: str, options: dict, labels: dict):
    """The factory ``make(map, sensor, ids, **options)`` of the localizer plugin ``name``,
    after its options are checked (before any map is read): an unknown name or an option it
    does not take is one line naming the flag (or the preset) it came from."""
    from lmplace.cli._common import check_plugin_options
    from lmplace.registry import get_registry

    check_plugin_options("localizer", name, options, labels)
    return get_registry().get("localizer", name).factory


def _for_localizer(name: str, opts: dict, given: dict) -> dict:
    """The options for the localizer ``name``: all of them, unless its factory says it takes
    no preset (``factory.uses_presets = False``, as ``reflector``, which has no MCL settings):
    then only the options given explicitly (a flag it does not take is still refused)."""
    from lmplace.errors import UnknownPluginError
    from lmplace.registry import get_registry

    try:
        factory = get_registry().get("localizer", name).factory
    except UnknownPluginError:
        return opts  # refused with the known names by _localizer
    if getattr(factory, "uses_presets", True):
        return opts
    return {k: v for k, v in opts.items() if k in given}


def _sensor(name: str, options: dict):
    from lmplace.registry import get_registry

    return get_registry().create("sensor", name, **options)


def _simulated(m, sensor, ids, out, trajectories, steps, particles, runs, seed, radius, opts,
               make_localizer):
    from lmplace.localization.figures import fraction_figure
    from lmplace.localization.runs import simulate_global, summarize_fraction

    with progress_bar("global localization", trajectories * runs) as advance:
        rows = simulate_global(m, sensor, ids, n_trajectories=trajectories, n_steps=steps,
                               n_particles=particles, runs=runs, seed=seed, radius_m=radius,
                               progress=lambda done, total: advance(done),
                               make_localizer=make_localizer, **opts)
    _write_csv(out / "localization.csv", rows)
    steps_, mean, std = summarize_fraction(rows)
    label = f"{len(ids)} landmarks" if ids else "no landmarks"
    fig = fraction_figure({label: (steps_, mean, std)}, radius_m=radius,
                          title=f"global localization, {particles} particles")
    from lmplace._io import save_figure

    save_figure(fig, out / "fraction.png", dpi=120)
    for s, mu, sd in zip(steps_, mean, std, strict=True):
        if s in (1, 2, 3, 4, 5, 10) or s == steps_[-1]:
            console.print(f"step {s:3d}: fraction within {radius:g} m = {mu:.3f} ± {sd:.3f}")
    console.print(f"wrote {out / 'localization.csv'} and {out / 'fraction.png'}")


def _read_log(path: Path, map_transform: str | None, topics: dict, sign_from_truth: bool):
    """The recorded log in the map's frame, with the odometry correction if asked for."""
    from lmplace.cli._common import read_recorded_log, say
    from lmplace.maps.carmen import MapTransform

    log = read_recorded_log(path, **topics)
    if sign_from_truth:
        from lmplace.maps.logs import odometry_sign_from_truth

        log = odometry_sign_from_truth(log)
        say(f"correction: the sign of {log.info['odometry_sign_from_truth']:,} odometry "
            "translations taken from the truth (--odometry-sign-from-truth)")
    if map_transform:
        log = log.transformed(MapTransform.parse(map_transform))
    return log


def _log_sensor_options(options: dict, log, fov_deg: float) -> dict:
    """The resolved sensor options with the log's beams and field of view (``--fov-deg``
    where the log's bearings span none)."""
    from lmplace.localization.trials import log_sensor_options

    model = {k: v for k, v in options.items() if k not in ("fov_deg", "n_beams", "max_range_m")}
    log_fov = math.degrees(float(log.bearings_rad[-1] - log.bearings_rad[0])) or fov_deg
    return log_sensor_options(model, log.n_beams, log_fov, options.get("max_range_m"))


def _on_log(m, sensor, ids, log, name: str, out: Path, *, opts, mode, particles, seed, radius,
            converged, trial) -> None:
    from lmplace._io import save_figure
    from lmplace.localization.figures import error_figure
    from lmplace.localization.runs import localize_log

    with progress_bar(f"{mode} on {name}", None) as advance:
        result = localize_log(m, sensor, log, mode=mode, n_particles=particles, seed=seed,
                              landmark_ids=ids, radius_m=radius, converged_m=converged,
                              progress=lambda t: advance(t + 1), **trial, **opts)
    _write_csv(out / "localization.csv", result.trace.rows())
    fig = error_figure({mode: result.trace.error_m}, converged_at={mode: result.converged_at},
                       title=f"{name}: {mode}, {particles} particles")
    save_figure(fig, out / "error.png", dpi=120)
    console.print(f"{len(result.trace)} updates of {result.n_scans} scans, {particles} "
                  f"particles, {mode}: {result.line()}")
    console.print(f"wrote {out / 'localization.csv'} and {out / 'error.png'}")
