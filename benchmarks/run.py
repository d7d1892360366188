"""Run every benchmark and print one table per section: ``python benchmarks/run.py``.

Each ``benchmarks/bench_*.py`` module defines ``TITLE`` (str) and ``run(quick: bool) ->
list[dict]`` (one dict per table row, same keys; a ``note`` key is printed under the table).
``--only NAME`` runs the section of that module name, or else the sections whose module name
contains NAME; ``--quick`` shrinks sizes.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

HERE = Path(__file__).resolve().parent


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="run the section of this file name, or else "
                        "the sections whose file name contains it")
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    args = parser.parse_args(argv)
    console = Console(width=200)
    sys.path.insert(0, str(HERE))
    paths = sorted(HERE.glob("bench_*.py"))
    exact = [p for p in paths if p.stem == args.only]
    for path in exact or paths:
        if args.only and args.only not in path.stem:
            continue
        module = _load(path)
        start = time.perf_counter()
        rows = module.run(quick=args.quick)
        notes = [r.pop("note") for r in rows if "note" in r]
        table = Table(title=f"{module.TITLE}  ({time.perf_counter() - start:.0f} s)",
                      header_style="bold", show_edge=False)
        keys = list(dict.fromkeys(k for row in rows for k in row))  # every row's keys
        for key in keys:
            table.add_column(key, justify="right")
        for row in rows:
            table.add_row(*(_fmt(row.get(k, "")) for k in keys))
        console.print(table)
        for note in dict.fromkeys(n for n in notes if n):
            console.print(f"  note: {note}")
        console.print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
