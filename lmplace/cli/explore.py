"""``lmplace explore``: a live placement explorer in the browser (docs/explorer.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from lmplace.cli._common import (
    BeamsOption,
    FovOption,
    MapArgument,
    MaxRangeOption,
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
) -> None:
    """Try layouts live in the browser: http://127.0.0.1:PORT/ until Ctrl-C."""
    from lmplace.errors import InputError
    from lmplace.explore import build_explorer, make_server
    from lmplace.placement.landmarks import read_landmarks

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
                    mount_options=mounting.options())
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
