"""``lmplace plugins``: list installed implementations."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from lmplace.hookspecs import KINDS
from lmplace.registry import get_registry

app = typer.Typer()


@app.command("plugins")
def plugins(
    kind: str = typer.Option(None, "--kind", "-k",
                             help=f"Only this kind ({', '.join(KINDS)})."),
) -> None:
    """List plugins: kind, name, summary, distribution and version."""
    entries = get_registry().entries(kind)
    table = Table(show_edge=False, header_style="bold")
    for column in ("kind", "name", "summary", "distribution", "version"):
        table.add_column(column)
    for e in entries:
        table.add_row(e.kind, e.name, e.summary, e.distribution, e.version)
    Console(width=160).print(table)
