"""``lmplace explore``: a live placement explorer in the browser (docs/explorer.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from lmplace.cli._common import (
    BeamsOption,
    FovOption,
    IncidenceOption,
    MapArgument,
    MaxRangeOption,
    SeparationOption,
    load_map,
    make_sensor,
    progress_bar,
)
from lmplace.cli._groups import MapFlags, MountFlags, with_groups

app = typer.Typer()


@app.command("explore")
@with_groups
def explore_command(
    map_path: Path = MapArgument,
    landmarks: Path = typer.Option(None, "--landmarks",
                                   help="Starting layout (landmarks.yaml/.csv); editable."),
    existing: Path = typer.Option(None, "--existing",
                                  help="Installed landmarks to keep (landmarks.yaml/.csv)."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0: any free port)."),
    out: Path = typer.Option(Path("explore-out"), "--out", "-o",
                             help="Folder Export writes landmarks.yaml/.csv into."),
    objective: str = typer.Option("avg", "--objective",
                                  help="What Suggest and Auto maximize (avg, min)."),
    epsilon: float = typer.Option(1.0, "--epsilon", help="Auto's gradient stop threshold."),
    normalization: str = typer.Option("self", "--normalization", help="self or bound."),
    tau: float = typer.Option(1e-12, "--tau", help="Fast engine pruning threshold."),
    verbose: bool = typer.Option(False, "--verbose", help="Log every request to stderr."),
    *,
    mounting: MountFlags,
    grid: MapFlags,
    fov_deg: float = FovOption,
    beams: int = BeamsOption,
    max_range: float = MaxRangeOption,
    sensor_name: str = typer.Option(
        "likelihood-field", "--sensor", help="likelihood-field (the laser), or a landmark-only "
        "sensor (reflector): then a layer of reflectors seen and ambiguous places is added; "
        "U_n, Suggest and Auto stay the laser's."),
    min_visible: int = typer.Option(3, "--min-visible", help="Reflector layer: reflectors "
                                    "every place must see."),
    reflector_range: float = typer.Option(None, "--reflector-range",
                                          help="Reflector layer: the scanner's reflector "
                                               "range, metres (default: the sensor's, 30)."),
    incidence_limit_deg: float = IncidenceOption,
    min_separation_deg: float = SeparationOption,
) -> None:
    """Try layouts live in the browser: http://127.0.0.1:PORT/ until Ctrl-C."""
    from lmplace.errors import InputError
    from lmplace.explore import build_explorer, make_server
    from lmplace.placement.landmarks import read_landmarks

    reflector = _reflector_sensor(sensor_name, min_visible, reflector_range,
                                  incidence_limit_deg, min_separation_deg)
    server = make_server(None, out, port=port, verbose=verbose)  # a busy port fails first
    try:
        map_ = load_map(map_path, grid.map_kind, grid.resolution, **grid.thresholds())
        sensor = make_sensor(fov_deg, beams, max_range)
        existing_ids = tuple(int(s) for s in read_landmarks(existing, map_)) if existing else ()
        start = tuple(int(s) for s in read_landmarks(landmarks, map_)) if landmarks else ()
        with progress_bar("screening pairs") as advance:
            try:
                state = build_explorer(
                    map_, sensor, objective=objective, n_theta=grid.headings,
                    normalization=normalization, existing_ids=existing_ids, landmark_ids=start,
                    epsilon=epsilon, tau=tau, progress=lambda done, total: advance(done, total),
                    meta={"map": str(map_path), "working_resolution_m": grid.resolution},
                    mount_options=mounting.options(),
                    reflector_sensor=reflector, min_visible=min_visible)
            except InputError as exc:  # name the layout file a bad starting site came from
                if exc.field != "landmarks" or landmarks is None:
                    raise
                raise InputError(exc.detail, source=landmarks) from None
        server.state = state
        snap = state.snapshot()
        typer.echo(f"explorer at {server.url} (Ctrl-C to stop); {len(snap['landmarks'])} "
                   f"landmarks, average U_n {snap['average']:.4f}; Export writes to {out}/")
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: one line, status 130 (docs/reliability.md)
        from lmplace.errors import Interrupted

        raise Interrupted(f"stopped; the layout was exported only when you clicked Export "
                          f"(into {out}/)") from None
    finally:
        server.server_close()


def _reflector_sensor(name: str, min_visible: int, range_m, incidence_limit_deg,
                      min_separation_deg):
    """The reflector layer's sensor for ``--sensor NAME`` (None for a beam sensor, the
    explorer's own); the reflector flags refused in one line without a landmark-only sensor."""
    from lmplace.cli._common import landmark_only, reflector_options
    from lmplace.errors import InputError
    from lmplace.registry import get_registry
    from lmplace.validation import check_number, check_whole

    registry = get_registry()
    check_whole(min_visible, "--min-visible", minimum=1)
    if not landmark_only(name):
        if name != "likelihood-field":
            raise InputError(f"expected likelihood-field or a landmark-only sensor "
                             f"(reflector), got {name!r}", field="--sensor")
        for flag, value in (("--reflector-range", range_m),
                            ("--incidence-limit-deg", incidence_limit_deg),
                            ("--min-separation-deg", min_separation_deg)):
            if value is not None:
                raise InputError(f"{flag} is for the reflector layer: add --sensor reflector",
                                 field=flag)
        return None
    options = reflector_options(name, incidence_limit_deg, min_separation_deg)
    if range_m is not None:
        options["max_range_m"] = check_number(range_m, "--reflector-range", positive=True)
    return registry.create("sensor", name, **options)

