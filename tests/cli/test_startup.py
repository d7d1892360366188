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
