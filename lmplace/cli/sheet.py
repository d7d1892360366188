"""``lmplace sheet``: the installer's sheet of a layout (PDF, HTML, figures, exports)."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from lmplace.cli._common import (
    BeamsOption,
    FovOption,
    HeadingsOption,
    MapKindOption,
    MaxRangeOption,
    console,
    load_map,
    make_sensor,
)
from lmplace.cli._groups import MountFlags, with_groups

app = typer.Typer()


@app.command("sheet")
@with_groups
def sheet_command(
    layout: Path = typer.Argument(..., help="Landmark layout (landmarks.yaml or .csv)."),
    map_path: Path = typer.Option(..., "--map", help="The map the layout was made on (ROS "
                                  "map YAML)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder."),
    map_kind: str = MapKindOption,
    resolution: float = typer.Option(None, "--resolution",
                                     help="Working resolution, metres (default: the layout's "
                                          "working_resolution_m, else 0.5)."),
    mask_radius: float = typer.Option(0.0, "--mask-radius",
                                      help="Also mark mask pixels within this distance of "
                                           "each mount point, metres."),
    frame_id: str = typer.Option("map", "--frame-id", help="frame_id of the RViz markers."),
    pdf: bool = typer.Option(True, "--pdf/--no-pdf", help="Write sheet.pdf (vector overview, "
                             "table, four cards per page)."),
    paper: str = typer.Option("a4", "--paper", help="Paper size of sheet.pdf: a4 or letter."),
    *,
    mounting: MountFlags,
    headings: int = HeadingsOption,
    fov_deg: float = FovOption,
    beams: int = BeamsOption,
    max_range: float = MaxRangeOption,
) -> None:
    """Write the installer's sheet (sheet.pdf, sheet.html), RViz markers, a mount mask and
    GeoJSON."""
    from lmplace.errors import InputError
    from lmplace.placement.landmarks import matched_layout, read_layout
    from lmplace.placement.sheet import PAPER_IN, build_sheet, write_sheet
    from lmplace.validation import check_number

    check_number(mask_radius, "--mask-radius", minimum=0.0, maximum=1000.0, optional=False)
    paper = paper.lower()
    if paper not in PAPER_IN:
        raise InputError(f"expected one of {', '.join(PAPER_IN)}, got {paper!r}",
                         field="--paper")

    if resolution is None:
        wres = read_layout(layout).meta.get("working_resolution_m")
        resolution = float(wres) if isinstance(wres, (int, float)) else 0.5
    map_ = load_map(map_path, map_kind, resolution)
    options = mounting.options()
    matched = matched_layout(layout, map_)
    from lmplace.placement.sheet import is_reflector_layout

    resize = mounting.laser_resolution_deg is not None or mounting.detection_range is not None
    if is_reflector_layout(matched):
        if resize:
            console.print("a reflector layout: --laser-resolution-deg and --detection-range "
                          "size stripes of tape, not reflectors; the layout's reflectors kept")
    elif resize:
        matched = _resize_stripes(matched, options, max_range)
    sheet = build_sheet(map_, matched,
                        sensor=make_sensor(fov_deg, beams, max_range), n_theta=headings,
                        options=options)
    paths = write_sheet(sheet, out, mask_radius_m=mask_radius, frame_id=frame_id,
                        paper=paper if pdf else None)
    n_mounts = sum(e.mount is not None for e in sheet.entries)
    console.print(f"sheet: {len(sheet.entries)} landmarks ({n_mounts} with a mount point); wrote "
                  + (f"{paths['pdf']} ({paper}), " if pdf else "")
                  + f"{paths['html']}, markers.yaml/.json, mount_mask.yaml, landmarks.geojson")
    for note in sheet.notes:
        console.print(f"note: {note}")


def _resize_stripes(layout, options, max_range_m: float):
    """The layout's mounts with the stripe of another laser (:func:`resized_stripes`), saying
    so in one line."""
    import dataclasses

    from lmplace.placement.mounts import resized_stripes

    mounts = [r.mount for r in layout.records]
    if all(m is None for m in mounts):
        return layout
    old = sorted({round(m.width_m, 3) for m in mounts if m is not None})
    new = resized_stripes(mounts, options, max_range_m)
    records = [dataclasses.replace(r, mount=m) for r, m in zip(layout.records, new, strict=True)]
    console.print(f"stripes resized for beams {math.degrees(options.laser_resolution_rad):g}° "
                  f"apart: {options.stripe_width_m(max_range_m):.2f} m (the layout's: "
                  f"{', '.join(f'{w:g}' for w in old)} m); mount points kept")
    return dataclasses.replace(layout, records=records)
