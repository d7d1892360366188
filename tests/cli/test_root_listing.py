"""The root page (``lmplace -h``) drawn from the cached list of commands (lmplace.cli._listing):
the same bytes as the whole app's page, and a new list whenever a plugin is installed, changed
or removed. Fresh processes; each checks whether the whole app was built (pluggy imported)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

#: ``lmplace ARGS`` in this interpreter: exit status, the page, and whether the plugins were
#: scanned (pluggy, importlib.metadata) or a command module imported.
PROBE = """
import contextlib, io, json, sys
import lmplace.cli
with contextlib.redirect_stdout(io.StringIO()) as out:
    status = lmplace.cli.main(json.loads(sys.argv[1]))
commands = sorted(m for m in sys.modules if m.startswith("lmplace.cli.")
                  and not m.startswith("lmplace.cli._"))
print(json.dumps([status, out.getvalue(), "pluggy" in sys.modules,
                  "importlib.metadata" in sys.modules, commands]))
"""

PLUGIN = '''
"""A test plugin: the command group ``hello``."""
import typer

from lmplace import hookimpl

hello = typer.Typer(help="{help}")


@hello.command("hi")
def hi() -> None:
    """Say hi."""
    typer.echo("hi")


@hookimpl
def lmplace_register_commands(register):
    register("hello", hello, summary="{help}")
'''


def _run(args, *, site, cache, cwd):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = [str(site), root, os.path.join(root, "plugins", "lmplace-open3d"),
            os.path.join(root, "plugins", "lmplace-example"), *sys.path]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path), "LMPLACE_CACHE_DIR": str(cache),
           "COLUMNS": "100"}
    proc = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args)], env=env, cwd=cwd,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    status, page, scanned, metadata, commands = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"status": status, "page": page, "scanned": scanned or metadata,
            "commands": commands}


def _install(site, help_text):
    (site / "lmplace_hello_test.py").write_text(textwrap.dedent(PLUGIN.format(help=help_text)),
                                                encoding="utf-8")
    info = site / "lmplace_hello_test-0.1.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lmplace-hello-test\n"
                                   "Version: 0.1\n", encoding="utf-8")
    (info / "entry_points.txt").write_text("[lmplace]\nhello = lmplace_hello_test\n",
                                           encoding="utf-8")


def _uninstall(site):
    import shutil

    shutil.rmtree(site / "lmplace_hello_test-0.1.dist-info")
    (site / "lmplace_hello_test.py").unlink()


@pytest.fixture
def folders(tmp_path):
    site, cache, cwd = tmp_path / "site", tmp_path / "cache", tmp_path / "cwd"
    for folder in (site, cwd):
        folder.mkdir()
    return {"site": site, "cache": cache, "cwd": cwd}


def test_the_second_page_comes_from_the_list_and_is_the_same(folders):
    first = _run(["-h"], **folders)
    assert first["scanned"] and first["status"] == 0
    assert list(folders["cache"].glob("commands-*.json"))
    second = _run(["-h"], **folders)
    assert not second["scanned"] and second["commands"] == []
    assert second["page"] == first["page"]
    assert "│ uniqueness " in second["page"] and "│ maps " in second["page"]
    # no arguments: the same page, from the list too (Typer's no_args_is_help: status 2)
    bare = _run([], **folders)
    whole = _run([], **{**folders, "cache": ""})
    assert whole["scanned"] and not bare["scanned"]
    assert bare["page"] == whole["page"] and bare["status"] == whole["status"] == 2


def test_a_plugin_installed_changed_or_removed_is_on_the_next_page(folders):
    site = folders["site"]
    before = _run(["-h"], **folders)
    assert "hello" not in before["page"]
    _install(site, "Say hello (a test plugin).")
    installed = _run(["-h"], **folders)
    assert installed["scanned"]  # a new distribution: the plugins scanned again
    assert "│ hello " in installed["page"] and "Say hello (a test plugin)." in installed["page"]
    again = _run(["-h"], **folders)
    assert not again["scanned"] and again["page"] == installed["page"]
    # the plugin's module edited in place (its distribution's metadata unchanged)
    module = site / "lmplace_hello_test.py"
    stat = module.stat()
    _install(site, "Greet the world, changed.")
    os.utime(module, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    changed = _run(["-h"], **folders)
    assert changed["scanned"] and "Greet the world, changed." in changed["page"]
    _uninstall(site)
    removed = _run(["-h"], **folders)
    assert removed["scanned"] and "hello" not in removed["page"]
    assert removed["page"] == before["page"]
    assert not _run(["-h"], **folders)["scanned"]


def test_a_disabled_plugin_or_another_format_is_a_miss(folders, monkeypatch):
    _run(["-h"], **folders)
    monkeypatch.setenv("LMPLACE_DISABLE_PLUGINS", "example")
    assert _run(["-h"], **folders)["scanned"]
    assert not _run(["-h"], **folders)["scanned"]
    monkeypatch.delenv("LMPLACE_DISABLE_PLUGINS")
    assert _run(["-h"], **folders)["scanned"]
    (path,) = folders["cache"].glob("commands-*.json")
    data = json.loads(path.read_text(encoding="utf-8"))
    data["environment"][0] += 1
    path.write_text(json.dumps(data), encoding="utf-8")
    assert _run(["-h"], **folders)["scanned"]
    path.write_text("{not json", encoding="utf-8")
    assert _run(["-h"], **folders)["status"] == 0


def test_no_folder_or_an_unwritable_one_draws_the_whole_app(folders):
    blocker = folders["cwd"] / "a-file"
    blocker.write_text("x", encoding="utf-8")
    for cache in (blocker / "sub", ""):  # cannot be made; no cache at all
        folders = {**folders, "cache": cache}
        runs = [_run(["-h"], **folders) for _ in range(2)]
        assert all(r["scanned"] and r["status"] == 0 for r in runs)
        assert runs[0]["page"] == runs[1]["page"]


def test_the_disable_variable_is_the_registrys():
    from lmplace.cli._listing import DISABLE_ENV
    from lmplace.registry import DISABLE_ENV as registry_env

    assert DISABLE_ENV == registry_env
