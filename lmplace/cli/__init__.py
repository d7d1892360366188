"""The ``lmplace`` command: one Typer app per command group, assembled with ``add_typer``.

Commands are thin: they parse options, call a library function that returns a value, then print
or write files. Any :class:`lmplace.errors.LmplaceError` becomes one line on stderr and exit 2,
a usage error Click's message and exit 2, an interrupt one line and exit 130 (:func:`main`).
"""

from __future__ import annotations

import errno
import signal
import sys
import threading
import warnings
from typing import TYPE_CHECKING, Any

from lmplace import __version__
from lmplace.errors import LmplaceError

if TYPE_CHECKING:
    import typer

#: The root options that may stand beside ``--version``: ``lmplace --version`` (and
#: ``lmplace -q --version``) is answered before Typer and rich are imported (docs/design.md,
#: section 7); anything else goes through the app, whose ``--version`` says the same.
_VERSION_ONLY = frozenset({"--version", "--quiet", "-q"})

_root_app: typer.Typer | None = None


def _make_root_app() -> typer.Typer:
    """The root app with its ``--version`` and ``--quiet`` options, no commands yet."""
    import typer

    from lmplace.cli._help import group_class, hide_flag_types

    hide_flag_types()
    root = typer.Typer(
        name="lmplace",
        cls=group_class(),
        help="Place artificial landmarks so Monte Carlo localization stops confusing "
        "look-alike places, and measure the gain.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )

    def _version_callback(value: bool) -> None:
        if value:
            typer.echo(_version_line())
            raise typer.Exit()

    @root.callback()
    def _root(
        version: bool = typer.Option(False, "--version", callback=_version_callback,
                                     is_eager=True, help="Print the version and exit."),
        quiet: bool = typer.Option(False, "--quiet", "-q",
                                   help="No progress bars and no summaries (errors still show)."),
    ) -> None:
        """lmplace: landmark placement for laser Monte Carlo localization."""
        from lmplace.cli._common import set_quiet

        set_quiet(root=quiet, command=False)

    return root


def _version_line() -> str:
    return f"lmplace {__version__}"


def _root() -> typer.Typer:
    global _root_app
    if _root_app is None:
        _root_app = _make_root_app()
    return _root_app


def __getattr__(name: str) -> Any:
    # ``lmplace.cli.app``: the root app, built on first access (importing this package does
    # not import Typer).
    if name == "app":
        return _root()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: ``-h`` works as ``--help`` on every group and command (click passes the setting down).
CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"]}


#: The core commands by name, in the help's order, each the module whose ``app`` adds it;
#: ``maps`` and ``study`` are groups that plugins extend (``"maps convert"``).
CORE_COMMANDS = {"plugins": "plugins", "maps": "maps", "uniqueness": "uniqueness",
                 "place": "place", "localize": "localize", "sheet": "sheet", "check": "check",
                 "study": "study", "explore": "explore"}
_GROUPS = ("maps", "study")


def _command_app(name: str) -> typer.Typer:
    import importlib

    return importlib.import_module(f"lmplace.cli.{CORE_COMMANDS[name]}").app


def _assemble() -> None:
    from lmplace.cli._help import group_class

    app = _root()
    app.info.context_settings = {**(app.info.context_settings or {}), **CONTEXT_SETTINGS}
    groups = {}
    for name in CORE_COMMANDS:
        sub = _command_app(name)
        if name in _GROUPS:
            groups[name] = sub
            app.add_typer(sub, name=name, cls=group_class())
        else:
            app.add_typer(sub)
    _add_plugin_commands(groups)
    _add_quiet_option(app)


_single_apps: dict[str, typer.Typer] = {}


def _app_for(args: list[str]) -> typer.Typer:
    """The app that runs ``args``: for a core command that is not a group (``lmplace place
    ...``, ``lmplace uniqueness -h``) a root app holding that command alone, so neither the
    other commands' modules nor the plugins are imported before the command needs them; else
    the whole app (:func:`get_app`); without a command (``lmplace -h``) the root page's app
    (:func:`_root_page_app`). The root options and the command's own are the same in all
    (docs/design.md, section 7, start-up)."""
    name = next((a for a in args if not a.startswith("-")), None)
    if name is None and not _assembled:
        return _root_page_app()
    if name not in CORE_COMMANDS or name in _GROUPS or _assembled:
        return get_app()
    if name not in _single_apps:
        app = _make_root_app()
        app.info.context_settings = {**(app.info.context_settings or {}), **CONTEXT_SETTINGS}
        app.add_typer(_command_app(name))
        _add_quiet_option(app)
        _single_apps[name] = app
    return _single_apps[name]


def _root_page_app() -> typer.Typer:
    """The app for arguments without a command (``lmplace -h``, ``lmplace``, ``lmplace -q``):
    a root app whose commands are the cached list of the whole app's, when that list still
    describes this installation, else the whole app, whose list is then cached
    (:mod:`lmplace.cli._listing`; docs/design.md, section 7, start-up)."""
    from lmplace.cli import _listing

    commands = _listing.read_listing()
    if commands is None:
        import typer.main

        app = get_app()
        _listing.write_listing(typer.main.get_command(app))
        return app
    app = _make_root_app()
    app.info.context_settings = {**(app.info.context_settings or {}), **CONTEXT_SETTINGS}
    app.info.cls = _listing.listed_group_class(app.info.cls, commands)
    return app


def _add_plugin_commands(groups: dict[str, typer.Typer]) -> None:
    """Add the commands of the ``command`` plugin kind (``lmplace_register_commands``).

    ``"name"``: a command group (a Typer app, or a zero-argument factory returning one);
    ``"group name"``: a command function added to the core group ``group``.
    """
    import typer

    from lmplace.errors import LmplaceError
    from lmplace.registry import get_registry

    for entry in get_registry().entries("command"):
        group, _, command = entry.name.partition(" ")
        if command:
            if group not in groups or isinstance(entry.factory, typer.Typer):
                raise LmplaceError(
                    f"plugin {entry.plugin} ({entry.distribution}) registered command "
                    f"{entry.name!r}: expected 'GROUP NAME' with GROUP one of "
                    f"{', '.join(groups)} and a command function")
            groups[group].command(command.strip(), help=entry.summary or None)(entry.factory)
            continue
        if group in CORE_COMMANDS:
            raise LmplaceError(
                f"plugin {entry.plugin} ({entry.distribution}) registered command "
                f"{entry.name!r}: that name is a core command; choose another")
        sub = entry.factory if isinstance(entry.factory, typer.Typer) else entry.factory()
        _root().add_typer(sub, name=entry.name, help=entry.summary or None)


def _with_quiet(callback):
    """``callback`` with a ``--quiet``/``-q`` flag added to its signature."""
    import functools
    import inspect

    import typer

    sig = inspect.signature(callback)
    if "quiet" in sig.parameters or getattr(callback, "_lmplace_quiet", False):
        return callback

    @functools.wraps(callback)
    def wrapper(*args, quiet: bool = False, **kwargs):
        from lmplace.cli._common import set_quiet

        set_quiet(command=quiet)
        return callback(*args, **kwargs)

    option = inspect.Parameter(
        "quiet", inspect.Parameter.KEYWORD_ONLY, annotation=bool,
        default=typer.Option(False, "--quiet", "-q", help="No progress bars and no summaries "
                             "(errors still show)."))
    params = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    wrapper.__signature__ = sig.replace(parameters=[*params, option])
    wrapper._lmplace_quiet = True
    return wrapper


def _add_quiet_option(typer_app: typer.Typer) -> None:
    """Give every command of ``typer_app`` and its sub-apps ``--quiet``/``-q``, and the
    command class that converts values without pydantic when it can
    (:func:`lmplace.cli._coercion.command_class`)."""
    from typer.core import TyperCommand

    from lmplace.cli._coercion import command_class

    for info in typer_app.registered_commands:
        info.callback = _with_quiet(info.callback)
        if info.cls in (None, TyperCommand):  # a command's own class is left alone
            info.cls = command_class()
    for group in typer_app.registered_groups:
        _add_quiet_option(group.typer_instance)


_assembled = False


def get_app() -> typer.Typer:
    """The fully assembled Typer app (built once)."""
    global _assembled
    if not _assembled:
        _assemble()
        _assembled = True
    return _root()


def _click_exceptions() -> tuple[type, type, type]:
    """``(ClickException, Abort, Exit)`` of the click that Typer runs on: Typer >= 0.20 vendors
    its own as ``typer._click`` (a separately installed ``click`` is a different class tree)."""
    import typer

    try:
        from typer._click import exceptions as ce
    except ImportError:  # older Typer on the real click
        from click import exceptions as ce
    return ce.ClickException, getattr(ce, "Abort", typer.Abort), getattr(ce, "Exit", typer.Exit)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """lmplace's own warnings as one ``warning:`` line; others as Python prints them."""
    import typer

    from lmplace.errors import LmplaceWarning, shorten

    if issubclass(category, LmplaceWarning):
        typer.echo(f"warning: {shorten(str(message))}", err=True)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning


def _os_error_line(exc: OSError) -> str:
    name = f"{exc.filename}: " if exc.filename else ""
    if exc.errno == errno.ENOSPC:
        return (f"error: {name}no space left on device; free some space and run the same "
                "command again (a study resumes where it stopped)")
    return f"error: {name}{exc.strerror or exc}"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lmplace`` console script; returns the exit status.

    Usage errors print Click's message and return 2; an :class:`LmplaceError` (bad input,
    resources) one ``error:`` line and 2; an interrupt (Ctrl-C, or SIGTERM) one line and 130;
    an operating-system error on a file (a full disk) one line and 1 (docs/reliability.md).
    ``lmplace --version`` is answered before Typer is imported.
    """
    args = sys.argv[1:] if argv is None else list(argv)
    if "--version" in args and _VERSION_ONLY.issuperset(args):
        sys.stdout.write(_version_line() + "\n")
        sys.stdout.flush()
        return 0
    import typer

    from lmplace.errors import Interrupted, caused_by_interrupt, shorten

    click_error, click_abort, click_exit = _click_exceptions()
    if not args or "-h" in args or "--help" in args:
        from lmplace.cli._help import load_rich_utils

        load_rich_utils()
    previous_term = _install_sigterm()
    warnings.showwarning = _show_warning
    try:
        status = _app_for(args)(args=argv, prog_name="lmplace", standalone_mode=False)
    except click_exit as exc:
        status = exc.exit_code
    except (click_abort, KeyboardInterrupt):
        status = 130
    except click_error as exc:
        exc.show()
        return exc.exit_code
    except Interrupted as exc:
        typer.echo(shorten(str(exc)), err=True)
        return 130
    except LmplaceError as exc:
        typer.echo(f"error: {shorten(str(exc))}", err=True)
        return 2
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, FileExistsError,
            PermissionError) as exc:
        typer.echo(shorten(_os_error_line(exc)), err=True)
        return 2
    except OSError as exc:
        typer.echo(shorten(_os_error_line(exc)), err=True)
        return 1
    except RecursionError:
        typer.echo("error: input nested too deeply", err=True)
        return 2
    except Exception as exc:
        if not caused_by_interrupt(exc):  # Ctrl-C inside a compiled callback
            raise
        status = 130
    finally:
        from lmplace.resources import set_memory_limit_mb

        set_memory_limit_mb(None)  # --memory-limit-mb holds for one command
        warnings.showwarning = _default_showwarning
        _restore_sigterm(previous_term)
    if not isinstance(status, int) or isinstance(status, bool):
        status = 0
    if status == 130:
        # Typer turns Ctrl-C into Exit(130) without a word.
        typer.echo("interrupted", err=True)
    return status


def _install_sigterm():
    """SIGTERM as an interrupt, so ``kill`` unwinds like Ctrl-C (files closed, workers
    stopped); only in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def _on_term(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, _on_term)
    except (ValueError, OSError):
        return None


def _restore_sigterm(previous) -> None:
    if previous is not None:
        try:
            signal.signal(signal.SIGTERM, previous)
        except (ValueError, OSError):
            pass


def run() -> None:  # pragma: no cover - console script shim
    sys.exit(main())
