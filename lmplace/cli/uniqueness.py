"""``lmplace uniqueness``: per-state uniqueness of a map (paper eq. 5) as a CSV and a picture."""

from __future__ import annotations

import typer

from lmplace.cli._common import (
    EXECUTION_PANEL,
    MAP_PANEL,
    CandidatesOption,
    CellValueOption,
    EngineOption,
    NormalizationOption,
    console,
)
from lmplace.cli._groups import MapFlags, SensorFlags, with_groups

app = typer.Typer()

#: The finished rows of an engine that checkpoints (``--engine streaming``), in ``--out``.
CHECKPOINT_FILE = "uniqueness-rows.npz"


@app.command("uniqueness")
@with_groups
def uniqueness(
    map_path: str = typer.Argument(..., metavar="MAP", help="Map file (ROS map YAML, or any "
                                   "installed map kind)."),
    out: str = typer.Option(..., "--out", "-o", help="Folder for uniqueness.csv and "
                            "uniqueness.png."),
    landmarks: str = typer.Option(None, "--landmarks", help="Landmark layout (landmarks.yaml "
                                  "or landmarks.csv from `lmplace place`).",
                                  rich_help_panel=MAP_PANEL),
    *,
    grid: MapFlags,
    sensing: SensorFlags,
    normalization: str = NormalizationOption,
    candidates: str = CandidatesOption,
    cell_value: str = CellValueOption,
    engine: str = EngineOption,
    tau: float = typer.Option(None, "--tau", help="Fast and streaming engines: pairs below "
                              "this relative likelihood are dropped (default 1e-12).",
                              rich_help_panel=EXECUTION_PANEL),
    memory_limit_mb: float = typer.Option(None, "--memory-limit-mb", help="Refuse runs "
                                          "needing more (default: half the free RAM).",
                                          rich_help_panel=EXECUTION_PANEL),
) -> None:
    """Per-state uniqueness: uniqueness.csv (x, y, theta, U, U_n) and uniqueness.png.

    With --engine streaming (fine grids the fast engine refuses for memory) the finished rows
    are kept in uniqueness-rows.npz in the output folder, and a rerun continues from them.
    """
    from pathlib import Path

    from lmplace._io import output_folder
    from lmplace.cli._common import (
        SENSOR_FLAGS,
        check_plugin_options,
        progress_bar,
    )
    from lmplace.maps import load_map
    from lmplace.resources import set_memory_limit_mb
    from lmplace.uniqueness.figures import (
        check_reduction,
        plot_uniqueness,
        write_uniqueness_csv,
    )
    from lmplace.uniqueness.run import uniqueness_map
    from lmplace.validation import check_common_options

    check_common_options(headings=grid.headings, beams=sensing.beams)
    thresholds = grid.thresholds()
    set_memory_limit_mb(memory_limit_mb)  # the map loading checks it too
    output_folder(out)
    engine_options = {"tau": tau} if tau is not None else {}
    check_plugin_options("engine", engine, engine_options, {"tau": "--tau"})
    from lmplace.registry import get_registry

    if "checkpoint" in get_registry().get("engine", engine).options:
        # an engine that keeps its finished work (streaming): a rerun into the same folder
        # continues where a killed run stopped
        engine_options["checkpoint"] = str(Path(out) / CHECKPOINT_FILE)
    sensor_options = sensing.planning_options()
    check_plugin_options("sensor", sensing.sensor, sensor_options, SENSOR_FLAGS)

    sensor_model = get_registry().create("sensor", sensing.sensor, **sensor_options)
    check_reduction(cell_value, field="--cell-value")
    m = load_map(map_path, grid.map_kind, working_resolution_m=grid.resolution, **thresholds)
    ids = ()
    if landmarks:
        from lmplace.placement.landmarks import read_landmarks

        ids = tuple(int(i) for i in read_landmarks(landmarks, m))
    with progress_bar("screening pairs (rows of states)") as progress:
        run = uniqueness_map(m, sensor_model, n_theta=grid.headings, normalization=normalization,
                             engine=engine, landmark_ids=ids, landmarks_source=landmarks,
                             engine_options=engine_options, memory_limit_mb=memory_limit_mb,
                             progress=progress, candidates=candidates)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    res, prob = run.result, run.problem
    csv_path = write_uniqueness_csv(prob, res, out_dir / "uniqueness.csv")
    png_path = plot_uniqueness(prob, res.u_n, out_dir / "uniqueness.png", landmark_ids=ids,
                               title=f"{Path(map_path).name}: {len(ids)} landmarks",
                               reduce=cell_value)
    con = console
    pairs = getattr(run.engine, "n_pairs", None)
    con.print(f"states M = {len(prob.states):,}  candidates N = {len(prob.candidates):,}  "
              f"landmarks = {len(ids)}")
    con.print("(candidates: every site an ideal beam sees; `lmplace place` also drops clutter "
              "sites, which have no wall face to tape, unless --allow-clutter)")
    con.print(f"U_n average = {res.average:.4f}  minimum = {res.minimum:.4g}  "
              f"(normalization {prob.normalization})")
    extra = f", {pairs:,} pairs kept" if pairs is not None else ""
    con.print(f"engine {res.engine}: {run.seconds['total']:.2f} s (problem "
              f"{run.seconds['problem']:.2f} s, engine {run.seconds['engine']:.2f} s, evaluate "
              f"{run.seconds['evaluate']:.2f} s{extra})")
    con.print(f"wrote {csv_path} and {png_path}")
