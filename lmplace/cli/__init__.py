"""The ``lmplace`` command: one Typer app per command group, assembled with ``add_typer``.

Commands are thin: they parse options, call a library function that returns a value, then print
or write files. Any :class:`lmplace.errors.LmplaceError` becomes one line on stderr and exit 2.
"""

from __future__ import annotations

import sys

import click
import typer

from lmplace import __version__
from lmplace.errors import LmplaceError

app = typer.Typer(
    name="lmplace",
    help="Place artificial landmarks so Monte Carlo localization stops confusing look-alike "
    "places, and measure the gain.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"lmplace {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version_callback,
                                 is_eager=True, help="Print the version and exit."),
) -> None:
    """lmplace: landmark placement for laser Monte Carlo localization."""


def _assemble() -> None:
    from lmplace.cli import localize, maps, place, plugins, sheet, study, uniqueness

    app.add_typer(plugins.app)
    app.add_typer(maps.app, name="maps")
    app.add_typer(uniqueness.app)
    app.add_typer(place.app)
    app.add_typer(localize.app)
    app.add_typer(sheet.app)
    app.add_typer(study.app, name="study")
    app.add_typer(__import__("lmplace.cli.explore", fromlist=["app"]).app)
    _add_plugin_commands()


def _add_plugin_commands() -> None:
    from lmplace.registry import get_registry

    for entry in get_registry().entries("command"):
        sub = entry.factory() if callable(entry.factory) and not isinstance(
            entry.factory, typer.Typer) else entry.factory
        app.add_typer(sub, name=entry.name, help=entry.summary or None)


_assembled = False


def get_app() -> typer.Typer:
    """The fully assembled Typer app (built once)."""
    global _assembled
    if not _assembled:
        _assemble()
        _assembled = True
    return app


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lmplace`` console script; returns the exit status."""
    try:
        get_app()(args=argv, prog_name="lmplace", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        typer.echo("aborted", err=True)
        return 130
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except LmplaceError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        name = exc.filename or ""
        typer.echo(f"error: {name}: {exc.strerror or exc}", err=True)
        return 2
    return 0


def run() -> None:  # pragma: no cover - console script shim
    sys.exit(main())
