"""Robust layouts on the three synthetic maps (docs/results.md, "Robust layouts").

For each map: the plain greedy layout (``avg``, Algorithm 1's stop rule), then at the same count
``robust-avg`` (miss rate 0.1, the seeded sampled estimate: the exact expectation is too slow
on these maps, docs/placement.md) and ``worst-one``, each with ``lmplace place``. Then every
layout is scored by simulation: in each of ``--draws`` seeded draws every landmark is removed
with probability 0.1 (draw ``j`` removes the ``i``-th pick when ``u[j, i] < 0.1``: the same
numbers for every layout, so differences are paired), and the average U_n is evaluated with the
fast engine; plus the exact average after losing the most important landmark.

Run: ``.venv/bin/python benchmarks/robust_layouts.py --out /tmp/robust-layouts``
(about 10 minutes on one core); prints the markdown table. ``--samples J`` sets
``--miss-samples`` (layout folder ``robust-avg-sJ``); ``--reuse`` keeps layouts already made.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

MAPS = ("symmetric", "office", "irregular")
MISS_RATE = 0.1


def lmplace(*args: str) -> None:
    cmd = [str(Path(sys.executable).parent / "lmplace"), *args]
    print("$ lmplace " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def place(folder: Path, reuse: bool, *args: str) -> float:
    """``lmplace place ... --out folder`` (skipped with ``reuse`` when done); its seconds."""
    done = folder / "seconds.txt"
    if reuse and done.exists() and (folder / "landmarks.yaml").exists():
        return float(done.read_text())
    start = time.perf_counter()
    lmplace("place", *args, "--out", str(folder))
    seconds = time.perf_counter() - start
    done.write_text(f"{seconds:.3f}")
    return seconds


def layout_ids(folder: Path, map_) -> list[int]:
    from lmplace.placement.landmarks import read_landmarks

    return [int(i) for i in read_landmarks(folder / "landmarks.yaml", map_)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--samples", type=int, default=8, help="robust-avg --miss-samples")
    parser.add_argument("--maps", nargs="*", default=list(MAPS))
    parser.add_argument("--reuse", action="store_true",
                        help="keep layouts an earlier run wrote into --out")
    args = parser.parse_args()
    from lmplace.maps import load_map
    from lmplace.placement.problem import build_placement_problem
    from lmplace.registry import get_registry
    from lmplace.uniqueness.objectives import AverageUniqueness

    rows = []
    for name in args.maps:
        folder = args.out / name
        map_path = folder / "map" / "map.yaml"
        if not map_path.exists():
            lmplace("maps", "make", name, "--out", str(folder / "map"))
        robust = f"robust-avg-s{args.samples}"
        seconds = {"avg": place(folder / "avg", args.reuse, str(map_path))}
        map_ = load_map(str(map_path), working_resolution_m=0.5)
        n = len(layout_ids(folder / "avg", map_))
        seconds[robust] = place(folder / robust, args.reuse, str(map_path), "--objective",
                                "robust-avg", "--miss-rate", str(MISS_RATE), "--miss-samples",
                                str(args.samples), "--count", str(n))
        seconds["worst-one"] = place(folder / "worst-one", args.reuse, str(map_path),
                                     "--objective", "worst-one", "--count", str(n))
        sensor = get_registry().create("sensor", "likelihood-field")
        engine = build_placement_problem(map_, sensor, objective=AverageUniqueness(),
                                         engine="fast").engine
        u = np.random.default_rng(2026).random((args.draws, n))
        results = {}
        for layout in seconds:
            ids = layout_ids(folder / layout, map_)
            intact = engine.evaluate(ids).average
            sims = np.array([engine.evaluate([i for i, x in zip(ids, u[j], strict=True)
                                              if x >= MISS_RATE]).average
                             for j in range(args.draws)])
            worst = min(engine.evaluate([i for i in ids if i != l]).average for l in ids)
            results[layout] = {"ids": ids, "intact": intact, "sims": sims.tolist(),
                               "worst_one": worst, "seconds": seconds[layout]}
        base = np.array(results["avg"]["sims"])
        for layout, r in results.items():
            sims = np.array(r["sims"])
            diff = sims - base
            rows.append({"map": name, "layout": layout, "n": n, "intact": r["intact"],
                         "mean": float(sims.mean()),
                         "se": float(sims.std(ddof=1) / np.sqrt(len(sims))),
                         "diff": float(diff.mean()),
                         "diff_se": float(diff.std(ddof=1) / np.sqrt(len(diff))),
                         "p10": float(np.percentile(sims, 10)),
                         "worst_one": r["worst_one"], "seconds": r["seconds"]})
        (folder / "robust.json").write_text(json.dumps(results, indent=1))
    print("\n| map | layout | landmarks | avg U_n intact | avg U_n, 10 % missing (mean ± s.e.) "
          "| vs avg layout (paired) | 10th percentile | after losing the worst one | place s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        vs = "—" if r["layout"] == "avg" else f"{r['diff']:+.4f} ± {r['diff_se']:.4f}"
        print(f"| {r['map']} | {r['layout']} | {r['n']} | {r['intact']:.4f} | "
              f"{r['mean']:.4f} ± {r['se']:.4f} | {vs} | {r['p10']:.4f} | "
              f"{r['worst_one']:.4f} | {r['seconds']:.0f} |")
    (args.out / "table.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
