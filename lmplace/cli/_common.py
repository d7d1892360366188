"""Options and helpers shared by command groups (map loading, sensor options, progress)."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

console = Console(stderr=False)

MapArgument = typer.Argument(..., help="Map file (ROS map YAML, or a file of a plugin map kind).")
MapKindOption = typer.Option(None, "--map-kind", help="Map plugin (default: by file type).")
ResolutionOption = typer.Option(0.5, "--resolution", help="Working resolution, metres.")
HeadingsOption = typer.Option(4, "--headings", help="Headings per cell (n_theta).")
FovOption = typer.Option(180.0, "--fov-deg", help="Laser field of view, degrees.")
BeamsOption = typer.Option(61, "--beams", help="Beams per scan.")
MaxRangeOption = typer.Option(10.0, "--max-range", help="Laser range limit, metres.")


def load_map(path: Path, kind: str | None, resolution_m: float):
    from lmplace.maps import load_map as _load

    return _load(path, kind=kind, working_resolution_m=resolution_m)


def make_sensor(fov_deg: float, n_beams: int, max_range_m: float, **extra):
    from lmplace.registry import get_registry

    return get_registry().create("sensor", "likelihood-field", fov_deg=fov_deg,
                                 n_beams=n_beams, max_range_m=max_range_m, **extra)


@contextmanager
def progress_bar(description: str, total: int | None = None):
    """A rich progress bar; yields ``advance(done, total=None, status=None)`` (``status``:
    text shown after the description, e.g. where an open-ended loop is)."""
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(description, total=total)

        def advance(done: int, new_total: int | None = None, status: str | None = None) -> None:
            extra = {"description": f"{description} · {status}"} if status else {}
            bar.update(task, completed=done, total=new_total if new_total else total, **extra)

        yield advance
