"""No function in ``lmplace/cli`` is longer than 80 lines (docs/design.md, section 7: commands
are thin — parse, call a library function returning a value, print).

Read with :mod:`ast`: a function's length runs from its ``def`` (decorators excluded) to its
last line, signature and docstring included. A typer command's signature declares one option
per parameter, so it is counted apart: the limit is on the body below the signature.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2] / "lmplace" / "cli"

#: Most lines a function body may have.
MAX_LINES = 80

#: ``"module:function" -> why`` for the functions allowed to be longer (keep it short).
ALLOWED: dict[str, str] = {}


def function_lengths(path: Path):
    """``(qualified name, body lines)`` of every function in ``path``; the body starts below
    the signature (a command's options are declarations, not logic)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []

    def visit(node, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                first = child.body[0].lineno
                out.append((f"{path.stem}:{prefix}{child.name}",
                            child.end_lineno - first + 1))
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")

    visit(tree, "")
    return out


LENGTHS = [item for p in sorted(ROOT.glob("*.py")) for item in function_lengths(p)]


def test_the_check_reads_every_cli_module():
    names = {name.split(":")[0] for name, _ in LENGTHS}
    assert {"place", "localize", "uniqueness", "_common"} <= names


@pytest.mark.parametrize("name, lines", LENGTHS, ids=[n for n, _ in LENGTHS])
def test_no_function_is_over_80_lines(name, lines):
    if name in ALLOWED:
        return
    assert lines <= MAX_LINES, (f"{name} has {lines} lines (limit {MAX_LINES}): split it, or "
                                "add it to ALLOWED with the reason")


def test_the_allow_list_names_long_functions_only():
    lengths = dict(LENGTHS)
    for name, why in ALLOWED.items():
        assert why and lengths.get(name, 0) > MAX_LINES, f"{name}: not needed in ALLOWED"


def test_a_long_function_is_caught(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES + 1))
    path = tmp_path / "long.py"
    path.write_text(f"def f(\n    a,\n):\n{body}\n")
    assert function_lengths(path) == [("long:f", MAX_LINES + 1)]
