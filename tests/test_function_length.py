"""No function over :data:`MAX_LINES` lines in the packages a maintainer reads first, and no
kernel record read by position.

Packages: ``lmplace/uniqueness`` (docs/design.md, section 4: the engine a new maintainer reads)
and ``lmplace/cli`` (section 7: commands are thin — parse, call a library function returning a
value, print). Read with :mod:`ast`: a function's length is its body, from the first line
below the signature (the docstring included) to its last line. The signature is counted apart:
a typer command declares one option per parameter, and declarations are not logic. The few
functions that stay longer are listed in :data:`ALLOWED` with the reason; an entry that no
longer needs its exemption fails too, so the list stays short and true.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Most lines a function body may have.
MAX_LINES = 80
#: Packages checked (paths below the project root).
PACKAGES = ("lmplace/uniqueness", "lmplace/cli")
#: ``"path:qualified.name"`` -> why it may be longer than :data:`MAX_LINES`.
ALLOWED = {
    "lmplace/uniqueness/_screening.py:filter_masks":
        "numba kernel (prange body): the tile bound's probe windows and the vector pass share "
        "the thread's table, sums and bounds in one loop over the rows; helpers would pass "
        "that per-thread state through memory in the screening's hottest loop",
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


def function_lengths(path: Path, name: str) -> list[tuple[str, int]]:
    """``("name:qualified.function", body lines)`` of every function in ``path`` (methods and
    nested functions by their qualified names)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []

    def visit(node, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                out.append((f"{name}:{prefix}{child.name}",
                            child.end_lineno - child.body[0].lineno + 1))
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(tree, "")
    return out


def package_lengths(package: str) -> dict[str, int]:
    return {fn: n for path in sorted((ROOT / package).rglob("*.py"))
            for fn, n in function_lengths(path, path.relative_to(ROOT).as_posix())}


LENGTHS = {package: package_lengths(package) for package in PACKAGES}


@pytest.mark.parametrize("package", PACKAGES)
def test_no_function_is_longer_than_the_limit(package):
    long = {name: n for name, n in LENGTHS[package].items() if n > MAX_LINES}
    unexplained = {name: n for name, n in long.items() if name not in ALLOWED}
    assert not unexplained, (f"functions over {MAX_LINES} lines: {unexplained}: split them, "
                             "or add them to ALLOWED with the reason")


@pytest.mark.parametrize("package", PACKAGES)
def test_the_allow_list_names_long_functions_only(package):
    stale = [name for name in ALLOWED if name.startswith(package + "/")
             and LENGTHS[package].get(name, 0) <= MAX_LINES]
    assert not stale, f"allowed but not (or no longer) long, drop from ALLOWED: {stale}"
    assert all(why.strip() for why in ALLOWED.values()), "every entry says why"


def test_every_allowed_entry_is_in_a_checked_package():
    assert all(name.split(":")[0].startswith(PACKAGES) for name in ALLOWED)


def test_the_check_reads_every_package():
    files = {name.split(":")[0] for lengths in LENGTHS.values() for name in lengths}
    assert {"lmplace/cli/place.py", "lmplace/cli/localize.py", "lmplace/cli/_common.py",
            "lmplace/uniqueness/fast.py", "lmplace/uniqueness/_kernels.py"} <= files


def test_a_long_function_is_caught(tmp_path):
    """The signature is not counted, the body (docstring included) is."""
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    path = tmp_path / "long.py"
    path.write_text('class C:\n    def f(\n        a,\n    ):\n        """Doc."""\n'
                    + "\n".join("    " + line for line in body.splitlines()) + "\n")
    assert function_lengths(path, "long") == [("long:C.f", MAX_LINES + 1)]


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
