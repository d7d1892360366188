"""``lmplace maps``: make, show, convert and build maps."""

from __future__ import annotations

import typer

app = typer.Typer(help="Make, inspect and build maps.", no_args_is_help=True)
