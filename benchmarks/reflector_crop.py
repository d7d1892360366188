"""Coverage + swaps against greedy-avg at 20 reflectors on a part of a real map
(docs/reflectors.md, "Twenty reflectors on a real building part").

Crops a box of the Intel lab map (``--box x0,y0,x1,y1`` in metres of the map frame; default
(0, 0)-(10.5, 7) m, the south-west quarter) from the native 0.05 m grid, closes the cut with
a one-cell occupied ring (the cut corridors become walls, as closed doors), writes it as a ROS
map
(:func:`lmplace.maps.ros.write_ros_map`), then runs with ``lmplace``:

1. ``place --sensor reflector --objective coverage --tie-sensor likelihood-field``: the
   coverage-only count (the greedy's stop);
2. the same at ``--count N`` (N = min(20, that count)) with ``--swap-rounds 12``;
3. greedy-avg (laser) ``place --count N``;

and prints, per layout, the share of places seeing >= 3 reflectors (``lmplace check`` for the
greedy-avg layout with its own mounts) and the laser's average uniqueness (the fast engine on
the crop's problem, the same one ``place`` scores).

Run: ``.venv/bin/python benchmarks/reflector_crop.py --out /tmp/crop``
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

MAP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "maps" / "intel" / \
    "intel_res0.05.yaml"
#: The south-west quarter of the lab: the west rooms, the south rooms to x = 10.5 m and the
#: corridor between them (19 reflectors cover it; the south wing to x = 14.5 m needs 26).
BOX = (0.0, 0.0, 10.5, 7.0)


def crop_grid(grid, box):
    """The cells of ``grid`` (yaw 0) inside ``box = (x0, y0, x1, y1)`` metres, with the
    outermost ring occupied."""
    from lmplace.maps.occupancy import OCCUPIED, OccupancyGrid
    from lmplace.types import Raster

    r = grid.raster
    if r.yaw_rad != 0.0:
        raise ValueError("crop_grid takes a grid without yaw")
    x0, y0, x1, y1 = box
    c0 = max(0, int(round((x0 - r.origin_x_m) / r.resolution_m)))
    r0 = max(0, int(round((y0 - r.origin_y_m) / r.resolution_m)))
    c1 = min(r.cols, int(round((x1 - r.origin_x_m) / r.resolution_m)))
    r1 = min(r.rows, int(round((y1 - r.origin_y_m) / r.resolution_m)))
    if c1 - c0 < 3 or r1 - r0 < 3:
        raise ValueError(f"box {box} leaves fewer than 3x3 cells of the map")
    cells = np.array(grid.cells[r0:r1, c0:c1])
    cells[[0, -1], :] = OCCUPIED
    cells[:, [0, -1]] = OCCUPIED
    raster = Raster(r.origin_x_m + c0 * r.resolution_m, r.origin_y_m + r0 * r.resolution_m,
                    0.0, r.resolution_m, *cells.shape)
    return OccupancyGrid(cells, raster)


def lmplace(*args: str) -> str:
    cmd = [str(Path(sys.executable).parent / "lmplace"), *args]
    print("$ lmplace " + " ".join(args), flush=True)
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def share_of(text: str) -> float:
    return float(re.search(r"coverage: ([0-9.]+) %", text).group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--map", type=Path, default=MAP)
    parser.add_argument("--box", default=",".join(f"{v:g}" for v in BOX),
                        help="x0,y0,x1,y1 in metres (map frame)")
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--swap-rounds", type=int, default=12)
    parser.add_argument("--swap-shortlist", type=int, default=None,
                        help="place's --swap-shortlist (default: place's own)")
    args = parser.parse_args()
    from lmplace.maps import load_map
    from lmplace.maps.ros import write_ros_map
    from lmplace.placement.landmarks import read_landmarks
    from lmplace.registry import get_registry
    from lmplace.uniqueness import build_problem, make_engine

    box = tuple(float(v) for v in args.box.split(","))
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    crop = write_ros_map(crop_grid(load_map(args.map).grid, box), out / "crop.yaml")
    m = load_map(crop)
    print(f"crop {box} m of {args.map.name}: {m.grid.shape[1]}x{m.grid.shape[0]} cells")
    base = ["place", str(crop), "--sensor", "reflector", "--objective", "coverage",
            "--tie-sensor", "likelihood-field"]
    rows = []
    text = lmplace(*base, "--swap-rounds", "0", "--out", str(out / "coverage"))
    n_cov = len(read_landmarks(out / "coverage" / "landmarks.yaml", m))
    rows.append(("coverage only (its stop), laser ties", out / "coverage", share_of(text)))
    n = min(args.count, n_cov)
    wide = [] if args.swap_shortlist is None else ["--swap-shortlist", str(args.swap_shortlist)]
    text = lmplace(*base, "--count", str(n), "--swap-rounds", str(args.swap_rounds), *wide,
                   "--out", str(out / "coverage_swaps"))
    print("\n".join(line for line in text.splitlines() if line.startswith("swaps:")))
    rows.append((f"coverage at {n}, laser ties, then swaps", out / "coverage_swaps",
                 share_of(text)))
    lmplace("place", str(crop), "--count", str(n), "--out", str(out / "greedy"))
    text = lmplace("check", str(out / "greedy" / "landmarks.yaml"), "--map", str(crop))
    rows.append((f"greedy-avg (laser), --count {n}", out / "greedy", share_of(text)))
    laser = build_problem(m, get_registry().create("sensor", "likelihood-field"), n_theta=4)
    eng = make_engine("fast", laser)
    print("| layout | reflectors | places seeing >= 3 | laser avg U_n |")
    print("| --- | --- | --- | --- |")
    for name, folder, share in rows:
        ids = [int(i) for i in read_landmarks(folder / "landmarks.yaml", m)]
        print(f"| {name} | {len(ids)} | {share:.2f} % | {eng.evaluate(ids).average:.4f} |")


if __name__ == "__main__":
    main()
