"""``lmplace check``: a reflector layout against the integrator's rules (coverage, GDOP,
ambiguous places); docs/reflectors.md."""

from __future__ import annotations

from pathlib import Path

import typer

from lmplace.cli._common import (
    IncidenceOption,
    MapKindOption,
    ResolutionOption,
    SeparationOption,
    console,
)

app = typer.Typer()


@app.command("check")
def check_command(
    layout: Path = typer.Argument(..., metavar="LAYOUT",
                                  help="Layout file: landmarks.yaml/.csv, or a list with x, y "
                                       "and optionally normal_x, normal_y, height_m."),
    map_path: Path = typer.Option(..., "--map", help="The map (ROS map YAML)."),
    sensor: str = typer.Option("reflector", "--sensor", help="Sensor plugin (a reflector "
                               "scanner)."),
    min_visible: int = typer.Option(3, "--min-visible", help="Reflectors every place must "
                                    "see."),
    max_gdop: float = typer.Option(None, "--max-gdop", help="Largest position DOP a covered "
                                   "place may have."),
    max_range: float = typer.Option(None, "--max-range", help="Reflector range, metres "
                                    "(default: the sensor's, 30)."),
    fov_deg: float = typer.Option(None, "--fov-deg", help="Field of view, degrees (default: "
                                  "the sensor's, 360)."),
    incidence_limit_deg: float = IncidenceOption,
    min_separation_deg: float = SeparationOption,
    out: Path = typer.Option(None, "--out", "-o", help="Also write coverage.csv here."),
    dxf: Path = typer.Option(None, "--dxf", help="Also write the layout as a DXF drawing over "
                             "the map's walls (needs ezdxf: pip install 'lmplace[dxf]')."),
    map_kind: str = MapKindOption,
    resolution: float = ResolutionOption,
) -> None:
    """Check a reflector layout: coverage, GDOP and ambiguous places."""
    from lmplace.cli._common import (
        SENSOR_FLAGS,
        check_plugin_options,
        load_map,
        reflector_options,
    )
    from lmplace.localization.layout_check import check_layout
    from lmplace.registry import get_registry
    from lmplace.validation import check_number, check_whole

    check_whole(min_visible, "--min-visible", minimum=1)
    check_number(max_gdop, "--max-gdop", positive=True)
    options = {k: v for k, v in {"max_range_m": max_range, "fov_deg": fov_deg}.items()
               if v is not None}
    check_plugin_options("sensor", sensor, options, SENSOR_FLAGS)
    options.update(reflector_options(sensor, incidence_limit_deg, min_separation_deg))
    sensor_obj = get_registry().create("sensor", sensor, **options)
    m = load_map(map_path, map_kind, resolution)
    result = check_layout(m, sensor_obj, layout, min_visible=min_visible, max_gdop=max_gdop)
    for line in result.lines():
        console.print(line)
    if out is not None:
        from lmplace.placement.coverage import write_coverage_csv

        out.mkdir(parents=True, exist_ok=True)
        write_coverage_csv(result.coverage, out / "coverage.csv")
        console.print(f"wrote {out / 'coverage.csv'}")
    if dxf is not None:
        from lmplace.placement.dxf import write_layout_dxf

        grid = getattr(m, "grid", None)
        if grid is None:
            from lmplace.errors import InputError

            raise InputError("DXF export needs an occupancy-grid map", field="--dxf")
        written = write_layout_dxf(dxf, grid, result.reflectors, report=result.coverage)
        console.print(f"wrote {written}")
