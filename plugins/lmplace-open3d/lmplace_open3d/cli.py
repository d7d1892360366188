"""``lmplace maps convert``: added to the core ``maps`` group through the command hook.

The core CLI does not import this package (docs/design.md, section 6); installing the plugin
adds the command.
"""

from __future__ import annotations

import typer


def convert(
    grid_path: str = typer.Argument(..., metavar="GRID", help="Occupancy grid (ROS map YAML)."),
    to: str = typer.Option(..., "--to", help="points (PLY/PCD/XYZ) or mesh (PLY/OBJ/STL)."),
    out: str = typer.Option(..., "--out", "-o", help="File to write; the suffix picks the "
                            "format."),
    height: float = typer.Option(2.0, "--height", help="Wall height, metres."),
) -> None:
    """Extrude a grid's walls to a point cloud or mesh (lmplace-open3d)."""
    from lmplace._io import output_file
    from lmplace.cli._common import say
    from lmplace.maps.ros import read_ros_map
    from lmplace.validation import check_number
    from lmplace_open3d.convert import convert_grid

    check_number(height, "--height", positive=True, maximum=1e4)
    output_file(out)
    grid = read_ros_map(grid_path)
    path = convert_grid(grid, to, out, height_m=height)
    kind = "open3d-points" if to == "points" else "open3d-mesh"
    say(f"wrote {path} ({int(grid.occupied.sum())} occupied cells extruded to "
        f"{height:g} m); load it with --map-kind {kind}")
