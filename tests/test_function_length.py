"""No function over :data:`MAX_LINES` lines in the packages a maintainer reads first
(docs/design.md, section 4), and no kernel record read by position.

A function's length is its whole span in the source (``def`` to its last line, docstring
included), read with :mod:`ast`. The few numba kernels that stay longer are listed in
:data:`ALLOWED` with the reason; an entry that no longer needs its exemption fails too, so
the list stays short and true.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 80
#: Packages checked (the CLI is checked once its commands are thin; add "lmplace/cli" then).
PACKAGES = ("lmplace/uniqueness",)
#: ``module:function`` -> why it may be longer than :data:`MAX_LINES`.
ALLOWED = {
    "lmplace/uniqueness/_screening.py:emit_rows":
        "numba kernel: eight hand-unrolled independent sums per heading hide the add latency; "
        "a helper per group would pass the accumulators through memory",
    "lmplace/uniqueness/_kernels.py:_gather":
        "numba kernel: effects (a) and (b) share the touched-pair list and its counts in one "
        "pass over the inverted index and the disc; it is the innermost loop of every greedy "
        "step",
    "lmplace/uniqueness/_kernels.py:candidate_bounds":
        "numba kernel (prange body): the proof that kept values stay bounds lives in its "
        "docstring next to the code it justifies",
    "lmplace/uniqueness/_kernels.py:_candidate_one":
        "numba kernel: per-row values, tie keys and the record are written in the one pass "
        "over the touched rows the value needs anyway",
}


def _functions(package: str):
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                rel = path.relative_to(ROOT).as_posix()
                yield f"{rel}:{node.name}", node.end_lineno - node.lineno + 1


@pytest.mark.parametrize("package", PACKAGES)
def test_no_function_is_longer_than_the_limit(package):
    long = {name: n for name, n in _functions(package) if n > MAX_LINES}
    unexplained = {name: n for name, n in long.items() if name not in ALLOWED}
    assert not unexplained, f"functions over {MAX_LINES} lines: {unexplained}"
    stale = [name for name in ALLOWED if name.startswith(package) and name not in long]
    assert not stale, f"allowed but no longer long (drop from ALLOWED): {stale}"


def test_the_check_sees_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    tree = ast.parse(f"def f():\n{body}\n")
    node = tree.body[0]
    assert node.end_lineno - node.lineno + 1 > MAX_LINES


#: Kernel records of lmplace.uniqueness (``st``, ``geo``, ``par``, ``dyn``, ``cache``,
#: ``store``, ``live``, ``scratch`` and the engine's / session's copies of them).
RECORD_INDEX = re.compile(
    r"\b(st|geo|par|dyn|cache|store|live|scratch|_st|_par|_geo|_inv|_disc|_live|_scratch|"
    r"arrays|params|grid|_slots\(\))\[[0-9]+\]")


def test_kernel_records_are_read_by_name():
    hits = []
    for path in sorted((ROOT / "lmplace/uniqueness").rglob("*.py")):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if RECORD_INDEX.search(line):
                hits.append(f"{path.name}:{i}: {line.strip()}")
    assert not hits, "kernel records read by position:\n" + "\n".join(hits)


def test_the_record_check_sees_a_positional_read():
    assert RECORD_INDEX.search("    c_r = par[2]")
    assert not RECORD_INDEX.search("    c_r = par.c_r")
