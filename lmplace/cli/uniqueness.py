"""``lmplace uniqueness``: per-state uniqueness of a map (paper eq. 5) as a CSV and a picture."""

from __future__ import annotations

import typer

app = typer.Typer()


@app.command("uniqueness")
def uniqueness(
    map_path: str = typer.Argument(..., metavar="MAP", help="Map file (ROS map YAML, or any "
                                   "installed map kind)."),
    out: str = typer.Option(..., "--out", "-o", help="Folder for uniqueness.csv and "
                            "uniqueness.png."),
    map_kind: str = typer.Option(None, "--map-kind", help="Map kind (default: from the "
                                 "suffix; see `lmplace plugins --kind map`)."),
    landmarks: str = typer.Option(None, "--landmarks", help="Landmark layout (landmarks.yaml "
                                  "or landmarks.csv from `lmplace place`)."),
    engine: str = typer.Option("fast", "--engine", help="fast or reference (eq. 5 over all "
                               "pairs; slow)."),
    resolution: float = typer.Option(0.5, "--resolution", help="Working resolution, metres."),
    headings: int = typer.Option(4, "--headings", help="Headings per free cell."),
    fov_deg: float = typer.Option(180.0, "--fov-deg", help="Field of view, degrees."),
    beams: int = typer.Option(61, "--beams", help="Beams per scan."),
    max_range: float = typer.Option(10.0, "--max-range", help="Range limit, metres."),
    normalization: str = typer.Option("self", "--normalization", help="self (posterior of "
                                      "the true state) or bound (the paper's)."),
    tau: float = typer.Option(1e-12, "--tau", help="Fast engine: pairs below this relative "
                              "likelihood are dropped."),
    memory_limit_mb: float = typer.Option(None, "--memory-limit-mb", help="Refuse runs "
                                          "needing more (default: half the free RAM)."),
    sensor_name: str = typer.Option("likelihood-field", "--sensor", help="Sensor plugin (see "
                                    "`lmplace plugins --kind sensor`; the fast engine needs a "
                                    "likelihood field)."),
) -> None:
    """Per-state uniqueness: uniqueness.csv (x, y, theta, U, U_n) and uniqueness.png."""
    from pathlib import Path

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from lmplace.maps import load_map
    from lmplace.registry import get_registry
    from lmplace.uniqueness.figures import plot_uniqueness, write_uniqueness_csv
    from lmplace.uniqueness.run import uniqueness_map

    sensor = get_registry().create("sensor", sensor_name, fov_deg=fov_deg, n_beams=beams,
                                   max_range_m=max_range)
    m = load_map(map_path, map_kind, working_resolution_m=resolution)
    ids = ()
    if landmarks:
        from lmplace.placement.landmarks import read_landmarks

        ids = tuple(int(i) for i in read_landmarks(landmarks, m))
    err = Console(stderr=True)
    with Progress(TextColumn("screening pairs"), BarColumn(),
                  TextColumn("{task.percentage:>3.0f}%"), TimeRemainingColumn(), console=err,
                  transient=True,
                  disable=not err.is_terminal) as bar:
        task = bar.add_task("screen", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        run = uniqueness_map(m, sensor, n_theta=headings, normalization=normalization,
                             engine=engine, landmark_ids=ids, landmarks_source=landmarks,
                             engine_options={"tau": tau} if engine == "fast" else None,
                             memory_limit_mb=memory_limit_mb, progress=progress)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    res, prob = run.result, run.problem
    csv_path = write_uniqueness_csv(prob, res, out_dir / "uniqueness.csv")
    png_path = plot_uniqueness(prob, res.u_n, out_dir / "uniqueness.png", landmark_ids=ids,
                               title=f"{Path(map_path).name}: U_n (min over headings), "
                                     f"{len(ids)} landmarks")
    con = Console()
    pairs = getattr(run.engine, "n_pairs", None)
    con.print(f"states M = {len(prob.states):,}  candidates N = {len(prob.candidates):,}  "
              f"landmarks = {len(ids)}")
    con.print(f"U_n average = {res.average:.4f}  minimum = {res.minimum:.4g}  "
              f"(normalization {prob.normalization})")
    extra = f", {pairs:,} pairs kept" if pairs is not None else ""
    con.print(f"engine {res.engine}: {run.seconds['total']:.2f} s (problem "
              f"{run.seconds['problem']:.2f} s, engine {run.seconds['engine']:.2f} s, evaluate "
              f"{run.seconds['evaluate']:.2f} s{extra})")
    con.print(f"wrote {csv_path} and {png_path}")
