"""``lmplace place``: choose landmark sites and write the layout, figures and trace."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import typer

from lmplace.cli._common import (
    BeamsOption,
    FovOption,
    HeadingsOption,
    MapArgument,
    MapKindOption,
    MaxRangeOption,
    ResolutionOption,
    console,
    load_map,
    make_sensor,
    progress_bar,
)

app = typer.Typer()


@app.command("place")
def place_command(
    map_path: Path = MapArgument,
    out: Path = typer.Option(..., "--out", help="Output folder."),
    placer: str = typer.Option("greedy", "--placer", help="Placer plugin (lmplace plugins)."),
    objective: str = typer.Option("avg", "--objective", help="Objective plugin (avg, min)."),
    epsilon: float = typer.Option(None, "--epsilon",
                                  help="Gradient stop threshold (greedy; default 1)."),
    count: int = typer.Option(None, "--count", help="Place exactly this many (a budget)."),
    max_count: int = typer.Option(None, "--max-count", help="Place at most this many."),
    extend_to: int = typer.Option(None, "--extend-to",
                                  help="Greedy: keep picking past the stop to this many, for "
                                       "the trace (the layout keeps the stop point)."),
    radius: float = typer.Option(None, "--radius", help="contour/random: exclusion radius, m."),
    region: float = typer.Option(None, "--region", help="space: region side, m."),
    mask_forbidden: Path = typer.Option(None, "--mask-forbidden",
                                        help="ROS mask (YAML): occupied pixels forbidden."),
    mask_mountable: Path = typer.Option(None, "--mask-mountable",
                                        help="ROS mask (YAML): only occupied pixels mountable."),
    existing: Path = typer.Option(None, "--existing",
                                  help="Installed landmarks to keep (landmarks.yaml/.csv)."),
    seed: int = typer.Option(0, "--seed", help="Seed of random choices (baselines)."),
    engine: str = typer.Option("fast", "--engine", help="Uniqueness engine: fast, reference."),
    normalization: str = typer.Option("self", "--normalization", help="self or bound."),
    cell_value: str = typer.Option(
        "mean", "--cell-value", help="What a cell of the figure shows: mean (default) or min "
        "of U_n over its headings."),
    candidates: str = typer.Option(
        "visible", "--candidates", help="Candidate sites: visible (hit by an ideal beam; N of "
        "the stop rule) or occupied (every occupied cell, the paper's set)."),
    map_kind: str = MapKindOption,
    resolution: float = ResolutionOption,
    headings: int = HeadingsOption,
    fov_deg: float = FovOption,
    beams: int = BeamsOption,
    max_range: float = MaxRangeOption,
) -> None:
    """Place landmarks; write landmarks.yaml/.csv, placement.png, trace.csv and trace.png."""
    from lmplace.placement import place, read_landmarks, read_mask
    from lmplace.placement.figures import placement_figure, trace_figure
    from lmplace.placement.landmarks import layout_records, write_landmarks
    from lmplace.uniqueness.figures import check_reduction

    check_reduction(cell_value, field="--cell-value")

    map_ = load_map(map_path, map_kind, resolution)
    sensor = make_sensor(fov_deg, beams, max_range)
    options = {k: v for k, v in {"epsilon": epsilon, "count": count, "max_count": max_count,
                                 "extend_to": extend_to, "radius_m": radius,
                                 "region_m": region}.items() if v is not None}
    forbidden = read_mask(mask_forbidden, map_) if mask_forbidden else None
    mountable = read_mask(mask_mountable, map_) if mask_mountable else None
    existing_ids = read_landmarks(existing, map_) if existing else ()
    from lmplace.registry import get_registry

    entry = get_registry().get("placer", placer)
    placer_obj = entry.factory(**_filter_options(entry.factory, options))
    with progress_bar(f"placing ({placer})") as advance:
        if hasattr(placer_obj, "on_pick"):
            placer_obj.on_pick = lambda k, _value: advance(k)
        result = place(map_, placer=placer_obj, objective=objective, sensor=sensor,
                       engine=engine, n_theta=headings, normalization=normalization,
                       forbidden=forbidden, mountable=mountable, existing_ids=existing_ids,
                       seed=seed, candidates=candidates)
    placement = result.placement
    out.mkdir(parents=True, exist_ok=True)
    kept = placement.landmark_ids[: placement.stop_count]
    ids = (*placement.existing_ids, *kept)
    records = layout_records(kept, result.problem.positions(ids),
                             existing_ids=placement.existing_ids,
                             gains=placement.gains[: placement.stop_count])
    write_landmarks(records, out, meta={
        "map": str(map_path), "working_resolution_m": resolution, "placer": placer,
        "objective": placement.info.get("objective", objective),
        "objective_before": float(result.before.average if objective == "avg"
                                  else result.before.minimum),
        "objective_after": float(result.after.average if objective == "avg"
                                 else result.after.minimum)})
    _write_trace(placement, out / "trace.csv")
    placement_figure(result, out / "placement.png", reduce=cell_value)
    trace_figure(placement, out / "trace.png",
                 objective_label="minimum U_n" if placement.info.get("objective") == "min"
                 else "average U_n")
    n = placement.n_candidates
    k = len(kept)
    console.print(
        f"{placer}: {k} landmarks ({100 * k / max(n, 1):.1f} % of {n} candidates"
        f"{f', {len(placement.existing_ids)} existing kept' if placement.existing_ids else ''})"
        f", avg U_n {result.before.average:.4f} -> {result.after.average:.4f}, "
        f"min U_n {result.before.minimum:.3g} -> {result.after.minimum:.3g}, "
        f"{result.seconds:.1f} s; wrote {out}/landmarks.yaml")


def _filter_options(factory, options: dict) -> dict:
    """Options the placer's factory accepts (baselines take no epsilon, greedy no radius)."""
    import inspect

    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return options
    if any(p.kind is p.VAR_KEYWORD for p in params.values()) and "radius_m" not in params:
        # e.g. MinUniquenessPlacer(**options) forwards to GreedyPlacer.
        from lmplace.placement.greedy import GreedyPlacer

        params = inspect.signature(GreedyPlacer).parameters
    return {k: v for k, v in options.items() if k in params}


def _write_trace(placement, path: Path) -> None:
    n = max(placement.n_candidates, 1)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["landmarks", "percent_of_candidates", "objective", "gain",
                         "site_id", "kept"])
        for k, value in enumerate(placement.objective_trace):
            site = placement.landmark_ids[k - 1] if k > 0 else ""
            gain = placement.gains[k - 1] if k > 0 else np.nan
            writer.writerow([k, f"{100 * k / n:.4f}", f"{value:.9g}",
                             "" if k == 0 else f"{gain:.9g}", site,
                             int(k <= placement.stop_count)])
