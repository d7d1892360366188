"""``lmplace place``: choose landmark sites and write the layout, figures and trace."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import typer

from lmplace.cli._common import (
    EXECUTION_PANEL,
    INSTALLER_PANEL,
    MAP_PANEL,
    PLACEMENT_PANEL,
    CandidatesOption,
    CellValueOption,
    EngineOption,
    NormalizationOption,
    console,
    is_quiet,
    progress_bar,
)
from lmplace.cli._groups import MapFlags, MountFlags, SensorFlags, with_groups
from lmplace.errors import InputError

app = typer.Typer()

MapsArgument = typer.Argument(..., metavar="MAP",
                              help="Map file(s) (ROS map YAML, or files of a plugin map kind); "
                                   "several maps go to one subfolder each.")


@app.command("place")
@with_groups
def place_command(
    map_paths: list[Path] = MapsArgument,
    out: Path = typer.Option(..., "--out", "-o", help="Output folder."),
    mask_forbidden: Path = typer.Option(None, "--mask-forbidden",
                                        help="ROS mask (YAML): occupied pixels forbidden.",
                                        rich_help_panel=MAP_PANEL),
    mask_mountable: Path = typer.Option(None, "--mask-mountable",
                                        help="ROS mask (YAML): only occupied pixels mountable.",
                                        rich_help_panel=MAP_PANEL),
    traffic: Path = typer.Option(None, "--traffic", help="Weight states by robot traffic: a "
                                 "CARMEN log or a ROS raster (YAML, dark = busy).",
                                 rich_help_panel=MAP_PANEL),
    map_transform: str = typer.Option(None, "--map-transform",
                                      help="With a --traffic log: x,y,yaw_deg from the log's "
                                           "frame to the map's.", rich_help_panel=MAP_PANEL),
    traffic_kernel: float = typer.Option(0.5, "--traffic-kernel",
                                         help="Std of the traffic kernel around each logged "
                                              "pose, metres.", rich_help_panel=MAP_PANEL),
    *,
    grid: MapFlags,
    sensing: SensorFlags,
    placer: str = typer.Option("greedy", "--placer", help="Placer plugin (lmplace plugins).",
                               rich_help_panel=PLACEMENT_PANEL),
    objective: str = typer.Option("avg", "--objective",
                                  help="Objective plugin (avg, min, robust-avg, worst-one).",
                                  rich_help_panel=PLACEMENT_PANEL),
    min_visible: int = typer.Option(None, "--min-visible",
                                    help="coverage: landmarks every place must see (default "
                                         "3; docs/reflectors.md).",
                                         rich_help_panel=PLACEMENT_PANEL),
    max_gdop: float = typer.Option(None, "--max-gdop",
                                   help="coverage: a covered place also needs the position "
                                        "DOP of what it sees at most this.",
                                        rich_help_panel=PLACEMENT_PANEL),
    tie_sensor: str = typer.Option(None, "--tie-sensor",
                                   help="coverage: break ties (and swap) by this sensor's "
                                        "uniqueness (default likelihood-field with --sensor "
                                        "reflector; none: lowest site id, no swaps).",
                                        rich_help_panel=PLACEMENT_PANEL),
    tie_share: float = typer.Option(None, "--tie-share",
                                    help="coverage: gains within this share of the best count "
                                         "as tied (0..1; default 0).",
                                         rich_help_panel=PLACEMENT_PANEL),
    swap_rounds: int = typer.Option(None, "--swap-rounds",
                                    help="coverage: after coverage, at most N rounds of swaps "
                                         "that keep the covered share and raise the laser's "
                                         "average uniqueness (default 12 with --sensor "
                                         "reflector and a laser --tie-sensor, else 0; 0: "
                                         "off; minutes of CPU on a floor).",
                                         rich_help_panel=PLACEMENT_PANEL),
    swap_shortlist: int = typer.Option(None, "--swap-shortlist",
                                       help="coverage swaps: candidates scored exactly per "
                                            "removed reflector, half of them the nearest "
                                            "(default 24).",
                                            rich_help_panel=PLACEMENT_PANEL),
    swap_pairs: int = typer.Option(None, "--swap-pairs",
                                   help="coverage swaps: when single swaps stop, pair moves "
                                        "of each reflector with its N nearest (default 0: "
                                        "single swaps only; 4 measured; costly).",
                                        rich_help_panel=PLACEMENT_PANEL),
    miss_rate: float = typer.Option(None, "--miss-rate",
                                    help="robust-avg: probability that a landmark is missing "
                                         "(0 < P < 1).", rich_help_panel=PLACEMENT_PANEL),
    miss_samples: int = typer.Option(None, "--miss-samples",
                                     help="robust-avg: estimate from this many seeded draws of "
                                          "missing landmarks instead of the exact expectation "
                                          "(for large layouts; --seed seeds them).",
                                          rich_help_panel=PLACEMENT_PANEL),
    epsilon: float = typer.Option(None, "--epsilon",
                                  help="Gradient stop threshold (greedy; default 1).",
                                  rich_help_panel=PLACEMENT_PANEL),
    count: int = typer.Option(None, "--count", help="Place exactly this many (a budget).",
                              rich_help_panel=PLACEMENT_PANEL),
    max_count: int = typer.Option(None, "--max-count", help="Place at most this many.",
                                  rich_help_panel=PLACEMENT_PANEL),
    extend_to: int = typer.Option(None, "--extend-to",
                                  help="Greedy: keep picking past the stop to this many, for "
                                       "the trace (the layout keeps the stop point).",
                                       rich_help_panel=PLACEMENT_PANEL),
    radius: float = typer.Option(None, "--radius", help="contour/random: exclusion radius, m.",
                                 rich_help_panel=PLACEMENT_PANEL),
    region: float = typer.Option(None, "--region", help="space: region side, m.",
                                 rich_help_panel=PLACEMENT_PANEL),
    existing: Path = typer.Option(None, "--existing",
                                  help="Installed landmarks to keep (landmarks.yaml/.csv).",
                                  rich_help_panel=PLACEMENT_PANEL),
    allow_clutter: bool = typer.Option(False, "--allow-clutter",
                                       help="Keep sites on clutter (few occupied pixels, no "
                                            "wall face) as candidates.",
                                            rich_help_panel=PLACEMENT_PANEL),
    normalization: str = NormalizationOption,
    cell_value: str = CellValueOption,
    candidates: str = CandidatesOption,
    tolerance: bool = typer.Option(False, "--tolerance",
                                   help="Write each landmark's tolerance_m: how far it may "
                                        "move along its wall before the objective drops 1 %.",
                                        rich_help_panel=INSTALLER_PANEL),
    mounting: MountFlags,
    seed: int = typer.Option(0, "--seed", help="Seed of random choices (baselines).",
                             rich_help_panel=EXECUTION_PANEL),
    engine: str = EngineOption,
    resume: bool = typer.Option(False, "--resume",
                                help="Continue from the checkpoint in --out (same inputs); "
                                     "finished maps are not redone.",
                                     rich_help_panel=EXECUTION_PANEL),
    checkpoint_every: float = typer.Option(1.0, "--checkpoint-every",
                                           help="Rewrite checkpoint.json at most every this "
                                                "many seconds (0: after every pick).",
                                                rich_help_panel=EXECUTION_PANEL),
    executor: str = typer.Option(None, "--executor",
                                 help="Run the maps on an executor plugin: serial, process, "
                                      "dask (default: in this process).",
                                      rich_help_panel=EXECUTION_PANEL),
    address: str = typer.Option(None, "--address",
                                help="dask: scheduler address, e.g. tcp://127.0.0.1:8786.",
                                rich_help_panel=EXECUTION_PANEL),
    workers: int = typer.Option(None, "--workers",
                                help="process/dask LocalCluster: worker processes.",
                                rich_help_panel=EXECUTION_PANEL),
) -> None:
    """Place landmarks; write landmarks.yaml/.csv, placement.png, trace.csv and trace.png.

    Several maps are placed independently, each into OUT/<map name>/, with summary.csv.
    """
    from lmplace._io import output_folder
    from lmplace.placement.place import PlaceJob, map_jobs
    from lmplace.registry import get_registry
    from lmplace.validation import (
        check_at_most,
        check_common_options,
        check_number,
        check_seed,
        check_whole,
    )

    check_common_options(headings=grid.headings, beams=sensing.beams)
    check_seed(seed)
    coverage_placer = placer in COVERAGE_PLACERS
    if objective == "coverage" or tie_sensor is not None or tie_share is not None or \
            swap_rounds is not None or swap_shortlist is not None or \
            swap_pairs is not None or (
            not coverage_placer and (min_visible is not None or max_gdop is not None)):
        from lmplace.cli.coverage import place_for_coverage

        flags = {k: v for k, v in locals().items()
                 if k not in ("place_for_coverage", "grid", "sensing", "mounting")}
        return place_for_coverage(**flags, **asdict(grid), **asdict(sensing),
                                  **asdict(mounting))
    thresholds = grid.thresholds()
    for option, value in (("--count", count), ("--max-count", max_count),
                          ("--extend-to", extend_to)):
        check_whole(value, option, minimum=0)
    check_at_most(count, "--count", max_count, "--max-count")
    check_number(radius, "--radius", positive=True)
    check_number(region, "--region", positive=True)
    objective_options = _objective_options(objective, miss_rate, miss_samples, seed, count)
    output_folder(out)
    from lmplace.uniqueness.figures import check_reduction

    check_reduction(cell_value, field="--cell-value")

    options = {k: v for k, v in {"epsilon": epsilon, "count": count, "max_count": max_count,
                                 "extend_to": extend_to, "radius_m": radius,
                                 "region_m": region, "min_visible": min_visible,
                                 "max_gdop": max_gdop}.items() if v is not None}
    _check_placer_options(placer, options)
    placer_options = options
    get_registry().create("placer", placer, **options)  # bad values fail before any map is read
    if engine is not None:
        get_registry().get("engine", engine)  # an unknown name fails before "compiling kernels"
    if (address or workers is not None) and executor is None:
        raise InputError("expected --executor process or dask with --address/--workers",
                         field="executor")
    job_options = dict(
        placer=placer, placer_options=placer_options, objective=objective,
        objective_options=objective_options, tolerance=tolerance,
        sensor=sensing.sensor, sensor_options=sensing.planning_options(),
        map_kind=grid.map_kind, map_options=thresholds, resolution_m=grid.resolution,
        n_theta=grid.headings,
        engine=engine,
        normalization=normalization,
        mask_forbidden=None if mask_forbidden is None else str(mask_forbidden),
        mask_mountable=None if mask_mountable is None else str(mask_mountable),
        existing=None if existing is None else str(existing), resume=resume,
        checkpoint_every_s=checkpoint_every, allow_clutter=allow_clutter,
        traffic=None if traffic is None else str(traffic), map_transform=map_transform,
        traffic_kernel_m=traffic_kernel, candidates=candidates, cell_value=cell_value,
        mounting=asdict(mounting.options(
            _laser_resolution(mounting.laser_resolution_deg, traffic))))
    from lmplace.cli._common import SENSOR_FLAGS, check_plugin_options

    check_plugin_options("sensor", sensing.sensor, job_options["sensor_options"], SENSOR_FLAGS)
    if len(map_paths) == 1:
        jobs = [PlaceJob(map_path=str(map_paths[0]), out=str(out), seed=seed, **job_options)]
    else:
        jobs = map_jobs(map_paths, out, seed=seed, **job_options)
    _run_jobs(jobs, out, placer=placer, count=options.get("count"), executor=executor,
              address=address, workers=workers)


def _run_jobs(jobs, out: Path, *, placer: str, count: int | None, executor: str | None,
              address: str | None, workers: int | None) -> None:
    """Run the place jobs (here, or on ``executor``) and print their summaries."""
    from lmplace.placement.place import run_place_job

    cold = not kernels_cached()
    if cold and not is_quiet():
        typer.echo(COMPILING, err=True)
    if len(jobs) == 1 and executor is None:
        with progress_bar(f"placing ({placer})", count) as advance:
            if cold:
                advance(0, status=COMPILING)
            summary = run_place_job(jobs[0], progress=lambda e: advance(e.picks,
                                                                        status=pick_status(e)))
        console.print(_summary_line(summary))
        return
    summaries = _run_on_executor(jobs, executor or "serial", address, workers)
    if len(jobs) == 1:
        console.print(_summary_line(summaries[0]))
        return
    from lmplace.placement.place import write_summary

    write_summary(summaries, out / "summary.csv")
    console.print(_summary_table(summaries))
    for summary in summaries:
        if summary.note:
            console.print(f"{Path(summary.out).name}: nothing placed: {summary.note}")
    earlier = sum(s.already_done for s in summaries)
    console.print(f"{len(summaries)} maps" + (f" (* {earlier} finished earlier, not redone)"
                                              if earlier else "")
                  + f"; wrote {out}/summary.csv")


#: Said once before the first pick when the compiled kernels are not cached yet.
COMPILING = ("compiling kernels, once: the first pick on this machine takes a minute or two; "
             "later runs reuse the compiled code")


def kernels_cached() -> bool:
    """Whether numba's on-disk cache holds the uniqueness kernels (a first run compiles them:
    about 90 s on a busy 2-core machine before the first pick). Looks for the cache index
    files beside the module, or under ``NUMBA_CACHE_DIR`` when set."""
    import numba

    import lmplace.uniqueness._kernels as kernels

    roots = [Path(numba.config.CACHE_DIR)] if numba.config.CACHE_DIR else [
        Path(kernels.__file__).parent / "__pycache__"]
    return any(next(root.rglob("_kernels.*.nbi"), None) is not None for root in roots
               if root.is_dir())


#: A log whose beams are farther apart than this (degrees) is not taken to size the stripes
#: (a decimated or simulated scan, not the laser that sees the tape).
MAX_LOG_LASER_DEG = 5.0


def _laser_resolution(given: float | None, traffic: Path | None) -> float | None:
    """The real laser's beam spacing (degrees) that sizes the stripes: ``--laser-resolution-deg``,
    else a ``--traffic`` log's or bag's (``angle_increment``), else None (the default of
    :class:`~lmplace.placement.mounts.MountOptions`); says which in one line."""
    from lmplace.cli._common import say
    from lmplace.placement.mounts import (
        DEFAULT_LASER_RESOLUTION_DEG,
        laser_resolution_deg_of_log,
    )
    from lmplace.validation import check_number

    if given is not None:
        check_number(given, "--laser-resolution-deg", positive=True)
        return float(given)
    if traffic is not None and traffic.suffix.lower() not in (".yaml", ".yml") \
            and traffic.exists():  # a missing file: the traffic weights report it
        deg = laser_resolution_deg_of_log(traffic)
        if deg <= MAX_LOG_LASER_DEG:
            say(f"stripes sized for the laser of {traffic.name}: beams {deg:.3g}° apart")
            return deg
        say(f"the laser of {traffic.name} has beams {deg:.3g}° apart, too coarse to size a "
            f"stripe; stripes sized for {DEFAULT_LASER_RESOLUTION_DEG:g}° "
            "(--laser-resolution-deg for yours)")
        return None
    say(f"stripes sized for a laser with beams {DEFAULT_LASER_RESOLUTION_DEG:g}° apart "
        "(--laser-resolution-deg for yours)")
    return None


def pick_status(event) -> str:
    """Where a greedy placement is (:class:`~lmplace.placement.place.PickProgress`): with a
    count the average U_n; in automatic mode also the pick's gain × N against epsilon."""
    mean = f"avg U_n {event.mean_u_n:.4f}"
    if event.count is not None or event.epsilon is None:
        return mean
    relation = ">=" if event.gain_times_n >= event.epsilon else "<"
    return (f"pick {event.picks}: gain×N {event.gain_times_n:.3g} {relation} "
            f"ε {event.epsilon:g}, {mean}")


def _summary_line(summary) -> str:
    line = summary.line()
    if summary.already_done:
        return line + " (finished earlier; nothing redone)"
    if summary.resumed_picks:
        return line + f" (resumed after {summary.resumed_picks} checkpointed picks)"
    return line


def _run_on_executor(jobs, name: str, address: str | None, workers: int | None):
    from lmplace.placement.place import place_maps
    from lmplace.registry import get_registry

    executor_options = {k: v for k, v in {"address": address, "workers": workers}.items()
                        if v is not None}
    executor_obj = get_registry().create("executor", name, **executor_options)
    try:
        with progress_bar(f"placing {len(jobs)} map{'s' * (len(jobs) > 1)} ({name})",
                          len(jobs)) as advance:
            return place_maps(jobs, executor_obj, on_done=lambda done, _total: advance(done))
    finally:
        executor_obj.close()


def _summary_table(summaries):
    from rich.table import Table

    from lmplace.placement.place import summary_rows

    table = Table(show_edge=False, header_style="bold")
    for column in ("map", "placer", "landmarks", "%", "avg U_n", "min U_n", "s"):
        table.add_column(column, justify="left" if column in ("map", "placer") else "right")
    for row, summary in zip(summary_rows(summaries), summaries, strict=True):
        table.add_row(row["folder"] + ("*" if summary.already_done else ""),
                      row["placer"], str(row["landmarks"]),
                      f"{row['percent_of_candidates']:.1f}",
                      f"{row['avg_u_n_before']:.3f}→{row['avg_u_n_after']:.3f}",
                      f"{row['min_u_n_before']:.3g}→{row['min_u_n_after']:.3g}",
                      f"{row['seconds']:.1f}")
    return table


def _objective_options(objective: str, miss_rate, miss_samples, seed: int,
                       count: int | None) -> dict:
    """Options of the objective plugin from ``--miss-rate`` / ``--miss-samples``; refused,
    in one line, with another objective or out of range."""
    from lmplace.placement.place import check_stop_rule
    from lmplace.validation import check_number, check_whole

    check_stop_rule(objective, count, labels={"objective": "--objective", "count": "--count"})
    if objective != "robust-avg":
        for flag, value in (("--miss-rate", miss_rate), ("--miss-samples", miss_samples)):
            if value is not None:
                raise InputError(f"{flag} applies only to --objective robust-avg (got "
                                 f"--objective {objective})", field=flag)
        return {}
    if miss_rate is None:
        raise InputError("--objective robust-avg needs --miss-rate P (0 < P < 1), the "
                         "probability that a landmark is missing", field="--miss-rate")
    p = check_number(miss_rate, "--miss-rate")
    if not 0.0 < p < 1.0:
        raise InputError(f"expected a probability 0 < P < 1, got {miss_rate:g}",
                         field="--miss-rate")
    options = {"miss_rate": p}
    if miss_samples is not None:
        options.update(samples=check_whole(miss_samples, "--miss-samples", minimum=1),
                       seed=seed)
    return options


#: The flags of placer options, for messages naming what the user typed.
PLACER_FLAGS = {"epsilon": "--epsilon", "count": "--count", "max_count": "--max-count",
                "extend_to": "--extend-to", "radius_m": "--radius", "region_m": "--region",
                "min_visible": "--min-visible", "max_gdop": "--max-gdop"}
#: Placers of the coverage rule: --min-visible/--max-gdop are their options (docs/reflectors.md)
COVERAGE_PLACERS = ("coverage", "coverage-uniqueness")


def _check_placer_options(placer: str, options: dict) -> None:
    """Refuse, in one line naming the flag, an option the chosen placer does not take
    (``--radius`` with greedy, ``--epsilon`` with a baseline)."""
    from lmplace.cli._common import check_plugin_options

    check_plugin_options("placer", placer, options, PLACER_FLAGS)

