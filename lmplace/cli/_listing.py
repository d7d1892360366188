"""The root help page (``lmplace -h``, ``lmplace``) from a cached list of the commands.

The root page shows each command's name and short help, nothing of its options; building the
whole app for it imports every command module and scans the plugins' entry points
(``importlib.metadata``, pluggy, the plugin modules): about 0.1 s of the page's 0.35 s. So
the whole app's list of commands (core and plugins', in the page's order: name, help, short
help, panel, hidden, deprecated) is written to a small JSON file the first time the page is
drawn, and later pages are drawn from it by a root group whose commands are those entries
(:func:`listed_root`), with Typer's own renderer: the same text.

The file is used only while it still describes this installation. Its stamp holds

* the interpreter, ``sys.path``, ``LMPLACE_DISABLE_PLUGINS`` and the versions of lmplace and
  Typer;
* every distribution's metadata folder on ``sys.path`` (``*.dist-info``, ``*.egg-info``): its
  name, its modification time and its ``entry_points.txt``'s, so installing, upgrading or
  removing a plugin (or any package) is noticed;
* each source file of lmplace and of the plugin packages that drawing the page loaded, by
  modification time and size, so an edited command or plugin is noticed.

Any difference, an unreadable file or one of another format is a miss: the whole app is built
(and its errors reported) as without the file, which is then rewritten. Nothing is written
when the folder cannot be (docs/design.md, section 7, start-up).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from typing import Any

#: The folder of lmplace's caches: this variable, else ``$XDG_CACHE_HOME/lmplace``, else
#: ``~/.cache/lmplace``; set to an empty string to use no file.
CACHE_DIR_ENV = "LMPLACE_CACHE_DIR"
#: The format of the file (a different one is a miss).
FORMAT = 1
#: ``lmplace.registry.DISABLE_ENV`` (not imported: the registry imports pluggy).
DISABLE_ENV = "LMPLACE_DISABLE_PLUGINS"
_FIELDS = ("name", "help", "short_help", "rich_help_panel", "hidden", "deprecated")


def cache_dir() -> str | None:
    """The folder of lmplace's caches, or ``None`` when ``LMPLACE_CACHE_DIR`` is empty."""
    folder = os.environ.get(CACHE_DIR_ENV)
    if folder is not None:
        return folder or None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "lmplace")


def cache_file() -> str | None:
    """The listing's file for this interpreter and ``sys.path`` (several environments sharing
    a cache folder each keep their own)."""
    folder = cache_dir()
    if folder is None:
        return None
    where = hashlib.sha256(json.dumps([sys.executable, sys.path]).encode()).hexdigest()[:16]
    return os.path.join(folder, f"commands-{where}.json")


def _mtime(path: str) -> int | None:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def distributions_stamp() -> list[list[Any]]:
    """``[folder, name, mtime_ns, entry_points.txt mtime_ns]`` of every distribution's
    metadata folder on ``sys.path``, in path order."""
    stamp = []
    for folder in sys.path:
        try:
            names = sorted(os.listdir(folder or "."))
        except OSError:
            continue
        for name in names:
            if name.endswith((".dist-info", ".egg-info")):
                path = os.path.join(folder, name)
                stamp.append([folder, name, _mtime(path),
                              _mtime(os.path.join(path, "entry_points.txt"))])
    return stamp


def _files_stamp(files: list[str]) -> list[list[Any]]:
    stamp = []
    for path in files:
        try:
            st = os.stat(path)
        except OSError:
            stamp.append([path, None, None])
        else:
            stamp.append([path, st.st_mtime_ns, st.st_size])
    return stamp


def _environment() -> list[Any]:
    import typer

    from lmplace import __version__

    return [FORMAT, sys.version, __version__, typer.__version__,
            os.environ.get(DISABLE_ENV, "")]


def read_listing() -> list[dict[str, Any]] | None:
    """The cached commands of the root page, or ``None`` when there is no file or it no
    longer describes this installation."""
    path = cache_file()
    if path is None:
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        if data["environment"] != _environment() \
                or data["distributions"] != distributions_stamp():
            return None
        files = [row[0] for row in data["files"]]
        if data["files"] != _files_stamp(files):
            return None
        commands = data["commands"]
        if not all(isinstance(c, dict) and set(c) == set(_FIELDS) for c in commands):
            return None
        return commands
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return None


def _source_files(plugin_modules: list[str]) -> list[str]:
    """The source files of the loaded modules of lmplace and of the plugins' packages."""
    tops = {"lmplace", *(m.partition(".")[0] for m in plugin_modules)}
    files = set()
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__file__", None)
        if path and name.partition(".")[0] in tops:
            files.add(path)
    return sorted(files)


def _plain(value: Any) -> Any:
    """Typer's ``DefaultPlaceholder`` (an unset panel) as its value."""
    return getattr(value, "value", value) if type(value).__name__ == "DefaultPlaceholder" \
        else value


def write_listing(click_group) -> None:
    """Write the commands of ``click_group`` (the whole app's root) with this installation's
    stamp; silently nothing when the folder cannot be written."""
    path = cache_file()
    if path is None:
        return
    from lmplace.registry import get_registry

    plugin_modules = [getattr(p, "__name__", "") for p in get_registry().pm.get_plugins()]
    commands = []
    for name in click_group.list_commands(None):
        command = click_group.commands[name]
        entry = {"name": name, "help": command.help, "short_help": command.short_help,
                 "rich_help_panel": _plain(getattr(command, "rich_help_panel", None)),
                 "hidden": command.hidden, "deprecated": command.deprecated}
        if not all(isinstance(v, str | bool | None) for v in entry.values()):
            return  # a value the file cannot hold as it is: draw from the whole app
        commands.append(entry)
    data = {"environment": _environment(), "distributions": distributions_stamp(),
            "files": _files_stamp(_source_files(plugin_modules)), "commands": commands}
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        temporary = f"{path}.{os.getpid()}.tmp"
        with open(temporary, "w", encoding="utf-8") as fh:
            json.dump(data, fh)
        os.replace(temporary, path)  # a reader sees the old file or the new, never half
    except OSError:
        pass


def listed_group_class(base: type, commands: list[dict[str, Any]]) -> type:
    """``base`` (the root's click group class) whose commands are ``commands``' entries:
    each a command that has the name and help of the real one, for the page only."""
    from typer.core import TyperCommand

    class ListedCommand(TyperCommand):
        """A command of the root page drawn from the listing; the page shows only these
        attributes, and a run with a command name goes through the whole app."""

        def invoke(self, ctx):  # pragma: no cover - lmplace.cli._app_for never routes here
            raise RuntimeError(f"{self.name!r} is a listed command: run the whole app")

    def listed(entry: dict[str, Any]):
        command = ListedCommand(entry["name"])
        command.help, command.short_help = entry["help"], entry["short_help"]
        command.rich_help_panel = entry["rich_help_panel"]
        command.hidden, command.deprecated = entry["hidden"], entry["deprecated"]
        return command

    class ListedGroup(base):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            for entry in commands:
                self.commands[entry["name"]] = listed(entry)

    return ListedGroup
