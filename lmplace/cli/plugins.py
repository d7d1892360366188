"""``lmplace plugins``: list installed implementations, and the options each one takes."""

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
    name: str = typer.Option(None, "--name", "-n",
                             help="With --kind: the options this plugin takes (name, type, "
                                  "default, help)."),
) -> None:
    """List plugins: kind, name, summary, distribution and version (or one plugin's options)."""
    from lmplace.cli._common import console
    from lmplace.errors import InputError
    from lmplace.options import describe_type

    registry = get_registry()
    table = Table(show_edge=False, header_style="bold")
    if name is not None:
        if kind is None:
            raise InputError("--name needs --kind (e.g. --kind sensor --name likelihood-field)",
                             field="--name")
        entry = registry.get(kind, name)
        for column in ("option", "type", "default", "help"):
            table.add_column(column)
        for o in entry.options:
            table.add_row(o.name, describe_type(o.type),
                          "(required)" if o.required else repr(o.default), o.help)
        console.print(f"{entry.label} ({entry.distribution}): {entry.summary}")
        if entry.options.open:
            console.print("(also takes options it does not declare)")
    else:
        for column in ("kind", "name", "summary", "distribution", "version"):
            table.add_column(column)
        for e in registry.entries(kind):
            table.add_row(e.kind, e.name, e.summary, e.distribution, e.version)
    Console(width=160, quiet=console.quiet).print(table)
