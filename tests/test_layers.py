"""Layering of ``lmplace/``: no import cycles and no upward imports (docs/design.md, section 6).

Every import of a ``lmplace`` module is read from the source with :mod:`ast`, the ones inside
functions (lazy imports) included, and checked against the layer order of the data flow. A
module may import its own layer and the layers below it, never a layer above; and no chain of
imports may lead back to where it started. Plugin distributions (``lmplace_open3d``,
``lmplace_example``, ...) sit above every layer: the core never imports them.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "lmplace"

#: Layers, lowest first; a module belongs to the longest prefix listed (docs/design.md, sec. 6).
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("core", ("lmplace", "lmplace.errors", "lmplace.types", "lmplace.geometry",
              "lmplace.options", "lmplace.hookspecs", "lmplace.registry", "lmplace.interfaces")),
    ("maps", ("lmplace.maps",)),
    ("sensing", ("lmplace.sensing",)),
    ("uniqueness", ("lmplace.uniqueness",)),
    ("placement", ("lmplace.placement",)),
    ("localization", ("lmplace.localization",)),
    ("study", ("lmplace.study",)),
    ("interface", ("lmplace.cli", "lmplace.explore", "lmplace.testing", "lmplace.__main__")),
]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def layer_of(module: str) -> int:
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    assert rank is not None, f"{module} is in no layer: add it to LAYERS and docs/design.md"
    return rank


def imports_of(module: str, *, lazy: bool = True) -> list[tuple[str, int]]:
    """``(imported lmplace module, line)`` for every import in ``module``: the module-level
    ones, and with ``lazy`` those inside functions too (``if TYPE_CHECKING:`` blocks count)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    nodes = ast.walk(tree) if lazy else _module_level(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.append((sub if sub in MODULES else base, node.lineno))
    return out


def _module_level(tree: ast.Module):
    """Nodes outside function bodies (what runs when the module is imported)."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        yield node
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            todo.extend(ast.iter_child_nodes(node))


def test_every_module_is_in_a_layer():
    for module in MODULES:
        layer_of(module)


def test_no_plugin_distribution_is_imported_by_the_core():
    bad = [f"{m}:{line} imports {name}" for m in MODULES for name, line in imports_of(m)
           if name.split(".")[0].startswith("lmplace_")]
    assert not bad, "the core must not import plugins (they add to it through hooks):\n" + \
        "\n".join(bad)


def test_no_upward_imports():
    bad = []
    for module in MODULES:
        own = layer_of(module)
        for name, line in imports_of(module):
            if name.split(".")[0] != "lmplace":
                continue
            assert name in MODULES, f"{module}:{line} imports {name}, which does not exist"
            if layer_of(name) > own:
                bad.append(f"{module}:{line} ({LAYERS[own][0]}) imports {name} "
                           f"({LAYERS[layer_of(name)][0]})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


#: Cycles closed by a lazy import (inside a function), harmless at run time, left to the
#: branches that own the modules; any other cycle fails. Remove an entry when it is gone.
KNOWN_LAZY_CYCLES: set[frozenset[str]] = set()  # none left; keep it that way


def _cycles(lazy: bool) -> list[list[str]]:
    graph = {m: sorted({n for n, _ in imports_of(m, lazy=lazy) if n in MODULES and n != m})
             for m in MODULES}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in graph[m]:
            if state.get(n) == 1:
                cycles.append([*stack[stack.index(n):], n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m)
    return cycles


def test_no_import_cycles_at_module_level():
    cycles = _cycles(lazy=False)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_import_cycles_with_lazy_imports():
    cycles = [c for c in _cycles(lazy=True) if frozenset(c) not in KNOWN_LAZY_CYCLES]
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("source, expected", [
    ("from lmplace.localization.motion import wrap_angle", "lmplace.localization.motion"),
    ("def f():\n    from lmplace.uniqueness import _kernels", "lmplace.uniqueness._kernels"),
    ("import lmplace.maps.grid", "lmplace.maps.grid"),
])
def test_the_import_reader_sees_lazy_and_submodule_imports(tmp_path, monkeypatch, source,
                                                           expected):
    fake = ROOT / "maps" / "zz_probe.py"
    monkeypatch.setitem(MODULES, "lmplace.maps.zz_probe", fake)
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: source)
    assert [n for n, _ in imports_of("lmplace.maps.zz_probe")] == [expected]
    if expected.startswith("lmplace.localization"):
        assert layer_of(expected) > layer_of("lmplace.maps.zz_probe"), "an upward import"
