"""Start-up stays cheap: the CLI's import, ``--version`` and ``-h`` load no heavy library.

Checked in a fresh interpreter through ``sys.modules`` (deterministic, not timed): the
libraries below are imported by the commands that use them, never at start-up
(docs/design.md, section 7; the times are in ``benchmarks/run.py --only cli``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

#: Imported only by the commands that need them (numba kernels, figures, scipy's trees and
#: special functions, the dask executor, ROS bags, Open3D maps).
HEAVY = ("numba", "matplotlib", "scipy", "dask", "distributed", "rosbags", "open3d")

PROBE = """
import contextlib, io, json, sys
import lmplace.cli
args = json.loads(sys.argv[1])
if args is not None:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        status = lmplace.cli.main(args)
    assert status == 0, (status, out.getvalue())
    assert out.getvalue(), "nothing printed"
print(json.dumps(sorted({name.partition(".")[0] for name in sys.modules})))
"""


def _top_level_modules(args: list[str] | None) -> set[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args)], env=env,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("args", [None, ["--version"], ["-h"], ["uniqueness", "-h"],
                                  ["place", "-h"], ["localize", "-h"], ["study", "-h"],
                                  ["maps", "-h"]],
                         ids=lambda a: "import" if a is None else " ".join(a))
def test_start_up_imports_no_heavy_library(args):
    loaded = _top_level_modules(args)
    assert "lmplace" in loaded
    heavy = sorted(set(HEAVY) & loaded)
    assert not heavy, f"`lmplace {' '.join(args or [])}` imported {heavy} at start-up"


def test_the_probe_sees_a_heavy_import():
    # the check above can fail: a command that computes imports numba
    loaded = _top_level_modules(None)
    assert "numba" not in loaded
    env_probe = PROBE.replace("import lmplace.cli", "import lmplace.cli, lmplace.sensing._kernels")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", env_probe, "null"], env=env,
                          capture_output=True, text=True, check=True)
    assert "numba" in json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_help_texts_preset_names_are_the_presets():
    from lmplace.cli import localize
    from lmplace.localization import presets

    assert localize.PRESET_NAMES == tuple(presets.PRESETS)
    assert localize.DEFAULT_PRESET == presets.DEFAULT_PRESET


def test_version_and_help_do_not_import_numpy():
    for args in (["--version"], ["-h"]):
        assert "numpy" not in _top_level_modules(args), args


@pytest.mark.parametrize("args", [["--version"], ["-q", "--version"]], ids=" ".join)
def test_version_is_answered_before_typer_and_rich(args):
    loaded = _top_level_modules(args)
    assert not {"typer", "rich", "click", "pluggy"} & loaded, sorted(loaded)


def test_version_fast_path_says_what_the_app_says():
    # the app's own --version (reached when another root option stands beside it) and the
    # console script's answer are the same line
    import contextlib
    import io

    import lmplace
    import lmplace.cli

    lines = []
    for args in (["--version"], ["--version", "--help"]):
        with contextlib.redirect_stdout(io.StringIO()) as out:
            assert lmplace.cli.main(args) == 0
        lines.append(out.getvalue())
    assert lines[0] == lines[1] == f"lmplace {lmplace.__version__}\n"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-m", "lmplace", "--version"], env=env,
                          capture_output=True, text=True, check=True)
    assert proc.stdout == lines[0]


#: numba's compiling decorators: each must cache its machine code on disk (``cache=True``), so
#: that a second run of a command loads the kernels instead of compiling them (benchmarks/
#: bench_cli.py counts the compilations of two runs against an empty cache: 56, then 0).
COMPILERS = {"njit", "jit", "vectorize", "guvectorize", "stencil", "generated_jit"}


def _uncached_compilations(source: str) -> list[int]:
    """Line numbers of numba compilations (``@njit``, ``@numba.njit(...)``, ``nb.jit(...)``)
    in ``source`` that do not pass ``cache=True``."""
    import ast

    def name(node) -> str | None:
        if isinstance(node, ast.Attribute):
            return node.attr
        if isinstance(node, ast.Name):
            return node.id
        return None

    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for deco in node.decorator_list:
                if not isinstance(deco, ast.Call) and name(deco) in COMPILERS:
                    lines.append(deco.lineno)  # bare @njit: no cache
        if isinstance(node, ast.Call) and name(node.func) in COMPILERS:
            cached = any(k.arg == "cache" and isinstance(k.value, ast.Constant)
                         and k.value.value is True for k in node.keywords)
            if not cached:
                lines.append(node.lineno)
    return sorted(lines)


def test_every_numba_kernel_is_cached_on_disk():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    files = [*(root / "lmplace").rglob("*.py"), *(root / "plugins").rglob("*.py")]
    kernels, uncached = 0, []
    for path in files:
        text = path.read_text(encoding="utf-8")
        if "numba" not in text:
            continue
        kernels += text.count("njit(")
        uncached += [f"{path.relative_to(root)}:{line}" for line in _uncached_compilations(text)]
    assert kernels > 30  # the scan sees the kernels
    assert not uncached, f"numba kernels without cache=True: {uncached}"


def test_the_cache_scan_sees_an_uncached_kernel():
    source = ("import numba\nfrom numba import njit\n"
              "@numba.njit(cache=True, parallel=True)\ndef a(x):\n    return x\n"
              "@njit\ndef b(x):\n    return x\n"
              "@numba.njit(parallel=True)\ndef c(x):\n    return x\n"
              "d = numba.njit(cache=False)(a.py_func)\n")
    assert _uncached_compilations(source) == [6, 9, 12]


#: Help pages that skip imports: rich.markdown (markdown-it), rich.traceback (attrs) and
#: pydantic are never needed to draw one; a core command's page needs no plugin and no other
#: command's module (lmplace.cli._help, lmplace.cli._app_for).
HELP_SKIPS = ("markdown_it", "attr", "pydantic")


@pytest.mark.parametrize("args", [["-h"], ["place", "-h"], ["uniqueness", "-h"],
                                  ["maps", "-h"], ["maps", "make", "-h"], ["study", "run", "-h"]],
                         ids=" ".join)
def test_help_imports_neither_markdown_nor_tracebacks_nor_pydantic(args):
    loaded = _top_level_modules(args)
    assert not set(HELP_SKIPS) & loaded, sorted(set(HELP_SKIPS) & loaded)


@pytest.mark.parametrize("command", ["place", "uniqueness", "localize", "check"])
def test_a_core_commands_help_loads_that_command_alone(command):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    probe = PROBE.replace("print(json.dumps(sorted({name.partition",
                          "print(json.dumps(sorted({name for name in sys.modules}))) #")
    proc = subprocess.run([sys.executable, "-c", probe, json.dumps([command, "-h"])], env=env,
                          capture_output=True, text=True, check=True)
    loaded = set(json.loads(proc.stdout.strip().splitlines()[-1]))
    cli_modules = {m for m in loaded if m.startswith("lmplace.cli.") and not m.startswith(
        "lmplace.cli._")}
    assert cli_modules == {f"lmplace.cli.{command}"}
    assert "pluggy" not in loaded and "importlib.metadata" not in loaded


#: The same page drawn the ordinary way: Typer's rich_utils with the real rich modules and
#: the whole app (every command, the plugins) built first.
FULL_HELP_PROBE = """
import contextlib, io, json, sys
import typer.rich_utils
import lmplace.cli
lmplace.cli.get_app()
with contextlib.redirect_stdout(io.StringIO()) as out:
    status = lmplace.cli.main(json.loads(sys.argv[1]))
assert "markdown_it" in sys.modules
sys.stdout.write(json.dumps([status, out.getvalue()]))
"""


@pytest.mark.parametrize("args", [["-h"], [], ["-q", "-h"], ["place", "-h"],
                                  ["uniqueness", "--help"],
                                  ["-q", "localize", "-h"], ["maps", "-h"],
                                  ["maps", "make", "-h"], ["study", "run", "-h"]],
                         ids=lambda a: " ".join(a) or "no-args")
def test_the_quick_help_is_the_same_text(args, tmp_path):
    # twice: the root page's first drawing builds the whole app and caches its list of
    # commands, the second is drawn from that list (lmplace.cli._listing)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "COLUMNS": "100",
           "LMPLACE_CACHE_DIR": str(tmp_path)}
    quick = [subprocess.run([sys.executable, "-m", "lmplace", *args], env=env,
                            capture_output=True, text=True, check=False) for _ in range(2)]
    full = subprocess.run([sys.executable, "-c", FULL_HELP_PROBE, json.dumps(args)],
                          env={**env, "LMPLACE_CACHE_DIR": ""}, capture_output=True,
                          text=True, check=True)
    status, text = json.loads(full.stdout)
    assert "╭─ Options" in text
    for run in quick:
        assert run.returncode == status == (2 if not args else 0)  # no args: help, exit 2
        assert run.stdout == text
    assert bool(list(tmp_path.glob("commands-*.json"))) == (args in ([], ["-h"], ["-q", "-h"]))


def test_the_deferred_rich_classes_are_the_real_ones():
    probe = """
import sys
from lmplace.cli._help import load_rich_utils
load_rich_utils()
import typer.rich_utils as ru
assert "rich.markdown" not in sys.modules and "rich.traceback" not in sys.modules
md = ru.Markdown("*x*")
import rich.markdown, rich.traceback
assert type(md) is rich.markdown.Markdown
assert ru.Traceback.from_exception.__func__ is rich.traceback.Traceback.from_exception.__func__
print("ok")
"""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                          text=True, check=False)
    assert proc.stdout.strip() == "ok", proc.stderr


def _parsed(command: str, args: list[str], *, typer_conversion: bool):
    """``(params, error)`` of ``lmplace COMMAND ARGS`` parsed by the command's click command,
    with lmplace's as-is conversion (lmplace.cli._coercion) or with Typer's own."""
    import typer.main

    import lmplace.cli as cli

    click_command = typer.main.get_command(cli._app_for([command])).commands[command]
    if typer_conversion:
        for param in click_command.params:
            param._runtime_param = None  # Typer builds its pydantic conversion
    try:
        ctx = click_command.make_context(command, list(args))
    except Exception as exc:  # a usage error: its message
        return None, (type(exc).__name__, exc.format_message())
    return ctx.params, None


@pytest.mark.parametrize("command, args", [
    ("uniqueness", ["m.yaml", "-o", "out"]),
    ("uniqueness", ["m.yaml", "-o", "out", "--resolution", "0.25", "--headings", "8",
                    "--beams", "21", "--tau", "1e-9", "--amcl-params", "p.yaml"]),
    ("uniqueness", ["m.yaml", "-o", "out", "--beams", "2x1"]),
    ("uniqueness", ["m.yaml", "-o", "out", "--resolution", "abc"]),
    ("uniqueness", ["m.yaml"]),
    ("place", ["m.yaml", "-o", "out"]),
    ("place", ["m.yaml", "-o", "out", "--count", "3", "--beams", "-5", "--max-range", "inf"]),
    ("localize", ["m.yaml", "-o", "out", "--particles", "1.5"]),
    ("check", ["m.yaml", "landmarks.yaml"]),
], ids=lambda v: v if isinstance(v, str) else " ".join(v))
def test_values_are_typers_without_pydantic(command, args):
    fast = _parsed(command, args, typer_conversion=False)
    typer_own = _parsed(command, args, typer_conversion=True)
    assert fast == typer_own
    if fast[0] is not None:
        assert {type(v) for v in fast[0].values()} == {type(v) for v in typer_own[0].values()}


def test_a_command_run_with_default_values_imports_no_pydantic(tmp_path):
    from lmplace.testing import write_ascii_map

    map_yaml = write_ascii_map(["#########", "#.......#", "#..#....#", "#.......#",
                                "#########"], tmp_path / "map.yaml")
    probe = PROBE.replace("assert out.getvalue()", "pass  #")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    args = ["-q", "uniqueness", str(map_yaml), "-o", str(tmp_path / "out")]
    proc = subprocess.run([sys.executable, "-c", probe, json.dumps(args)], env=env,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "pydantic" not in json.loads(proc.stdout.strip().splitlines()[-1])
    assert (tmp_path / "out" / "uniqueness.csv").is_file()
