"""``lmplace maps``: make, show and build maps.

Plugins add commands to this group through the command hook: lmplace-open3d adds
``lmplace maps convert`` (a grid's walls to a point cloud or mesh).
"""

from __future__ import annotations

import typer

from lmplace.cli._common import (
    BaseFrameOption,
    OdomTopicOption,
    ScanTopicOption,
    TruthTopicOption,
    read_recorded_log,
    say,
)

app = typer.Typer(help="Make, inspect and build maps (plugins add more: lmplace-open3d adds "
                  "'maps convert').", no_args_is_help=True)


@app.command("make")
def make(
    kind: str = typer.Argument(..., help="Synthetic environment: symmetric, office, irregular, "
                               "corridor."),
    out: str = typer.Option(..., "--out", "-o", help="Folder for map.yaml + map.pgm."),
) -> None:
    """Write a synthetic environment as a ROS map (DIR/map.yaml + DIR/map.pgm)."""
    from pathlib import Path

    from lmplace._io import output_folder
    from lmplace.maps.ros import write_ros_map
    from lmplace.maps.synthetic import make_environment

    output_folder(out)
    grid = make_environment(kind)
    path = write_ros_map(grid, Path(out) / "map.yaml")
    say(f"wrote {path} ({grid.shape[1]} x {grid.shape[0]} cells at "
               f"{grid.resolution_m:g} m)")


@app.command("show")
def show(
    map_path: str = typer.Argument(..., metavar="MAP", help="Map file (ROS map YAML)."),
    out: str = typer.Option(..., "--out", "-o", help="Figure to write (PNG, SVG, PDF)."),
    map_kind: str = typer.Option(None, "--map-kind", help="Map kind (default: from the "
                                 "suffix; see `lmplace plugins --kind map`)."),
    resolution: float = typer.Option(0.5, "--resolution", help="Working resolution, metres."),
) -> None:
    """Draw the native map and its working grid; print the counts."""
    from pathlib import Path

    from lmplace._io import output_file, save_figure
    from lmplace.errors import InputError
    from lmplace.maps import load_map
    from lmplace.maps.figures import map_figure, summary_lines
    output_file(out)
    m = load_map(map_path, map_kind, working_resolution_m=resolution)
    if not hasattr(m, "summary") or not hasattr(m, "working"):
        raise InputError(f"maps show draws occupancy grids, got map kind {m.kind!r}",
                         source=map_path, field="map kind")
    fig = map_figure(m, title=str(map_path))
    out_path = save_figure(fig, Path(out), dpi=120)  # base -> base.png, as Matplotlib names it
    for line in summary_lines(m.summary()):
        say(line)
    say(f"wrote {out_path}")


@app.command("from-log")
def from_log(
    log_path: str = typer.Argument(..., metavar="LOG", help="CARMEN log with corrected poses "
                                   "(plain or .gz), or a ROS 1 .bag / ROS 2 bag folder."),
    resolution: float = typer.Option(..., "--resolution", help="Cell size, metres."),
    out: str = typer.Option(..., "--out", "-o", help="Folder for map.yaml + map.pgm."),
    max_range: float = typer.Option(10.0, "--max-range", help="Returns within this end in a "
                                    "hit; longer ones clear free space up to it (metres)."),
    map_transform: str = typer.Option(None, "--map-transform", help="x,y,yaw_deg applied to "
                                      "the log's poses first (p_map = Rot(yaw) p_log + t)."),
    skip_malformed: bool = typer.Option(False, "--skip-malformed",
                                        help="Skip malformed log lines instead of failing."),
    scan_topic: str = ScanTopicOption,
    odom_topic: str = OdomTopicOption,
    truth_topic: str = TruthTopicOption,
    base_frame: str = BaseFrameOption,
) -> None:
    """Build a ROS map from a log with corrected poses (hit/pass counts, inverse sensor model)."""
    from pathlib import Path

    from lmplace._io import output_folder
    from lmplace.maps.carmen import MapTransform, build_map_from_log
    from lmplace.maps.ros import write_ros_map

    output_folder(out)
    log = read_recorded_log(log_path, scan_topic=scan_topic, odom_topic=odom_topic,
                            truth_topic=truth_topic, base_frame=base_frame,
                            skip_malformed=skip_malformed)
    if map_transform:
        log = log.transformed(MapTransform.parse(map_transform))
    grid = build_map_from_log(log, resolution, max_range_m=max_range)
    path = write_ros_map(grid, Path(out) / "map.yaml")
    skipped = f", {log.skipped} malformed lines skipped" if log.skipped else ""
    say(f"read {len(log)} scans from {log_path}{skipped}")
    say(f"wrote {path} ({grid.shape[1]} x {grid.shape[0]} cells at {resolution:g} m: "
               f"{int(grid.occupied.sum())} occupied, {int(grid.free.sum())} free)")


@app.command("check-log")
def check_log(
    log_path: str = typer.Argument(..., metavar="LOG", help="CARMEN log with corrected poses "
                                   "(plain or .gz), or a ROS 1 .bag / ROS 2 bag folder with "
                                   "truth."),
    scan_topic: str = ScanTopicOption,
    odom_topic: str = OdomTopicOption,
    truth_topic: str = TruthTopicOption,
    base_frame: str = BaseFrameOption,
) -> None:
    """Check a log's odometry against its truth: backward steps, increments far off the truth
    (docs/localization.md, "Odometry against the truth")."""
    from lmplace.maps.bags import BagTopics
    from lmplace.maps.logs import check_log as check

    result = check(log_path, topics=BagTopics(scan_topic=scan_topic, odom_topic=odom_topic,
                                              truth_topic=truth_topic, base_frame=base_frame))
    typer.echo(f"{log_path}:")
    for line in result.report().splitlines():
        typer.echo(f"  {line}")
