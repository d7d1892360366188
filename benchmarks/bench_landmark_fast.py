"""Reflector uniqueness on a real floor: the landmark-fast engine against the landmark engine.

The Intel lab at 0.5 m (1,188 free places x 4 headings = 4,752 states) with the reflector
scanner's defaults and the coverage layout (``place --objective coverage --min-visible 3
--allow-clutter``: every place sees >= 3 reflectors). The landmark-fast engine evaluates eq. 5
for every state (CPU time, pairs of states compared against M²); the landmark engine (every
pair) evaluates a seeded sample of rows, extrapolated to all, and the two agree on those rows.
Both share one visibility model (the raycasts of what every state detects), timed apart.
Skipped when ../shared/data is absent.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

TITLE = "landmark-fast engine on Intel (coverage layout, 4,752 states)"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def run(quick: bool = False) -> list[dict]:
    yaml = DATA / "maps" / "intel" / "intel_res0.05.yaml"
    if not yaml.exists():
        return [{"mode": "skipped", "note": f"no real data at {DATA}"}]
    from lmplace.maps import load_map
    from lmplace.placement.coverage import place_coverage
    from lmplace.sensing.reflector import ReflectorSensor
    from lmplace.uniqueness.landmark import LandmarkEngine
    from lmplace.uniqueness.landmark_fast import LandmarkFastEngine

    m = load_map(yaml, working_resolution_m=0.5)
    sensor = ReflectorSensor()
    problem, result, _ = place_coverage(m, sensor, min_visible=3, allow_clutter=True)
    ids = result.selected_ids
    fast = LandmarkFastEngine(problem)
    c = time.process_time()
    fast.evaluate(ids)  # first: builds the visibility model (raycasts) and compiles
    first_s = time.process_time() - c
    c = time.process_time()
    res = fast.evaluate(ids)
    fast_s = time.process_time() - c
    stats = dict(fast.last_stats)
    ref = LandmarkEngine(problem)
    ref._models = fast._models  # the same visibility model: time the pair scoring only
    n_rows = 20 if quick else 100
    rows = np.random.default_rng(0).choice(len(problem.states), n_rows, replace=False)
    c = time.process_time()
    lu, lun = ref.evaluate_rows(ids, rows)
    ref_s = (time.process_time() - c) * len(problem.states) / n_rows
    return [{"states": len(problem.states), "reflectors": len(ids),
             "coverage": float(result.share_trace[-1]),
             "fast cpu s": fast_s, "first cpu s (model + compile)": first_s,
             "landmark cpu s (extrapolated)": ref_s, "speed-up": ref_s / fast_s,
             "pairs compared": stats["pairs_compared"], "pairs M^2": stats["pairs_all"],
             "share of pairs": stats["pairs_compared"] / stats["pairs_all"],
             "associable entries": stats["entries"], "avg U_n": res.average,
             "max |diff log U| (sampled rows)": float(np.abs(lu - res.log_u[rows]).max()),
             "max |diff log U_n|": float(np.abs(lun - res.log_un[rows]).max()),
             "note": f"CPU time; landmark engine on {n_rows} seeded rows, extrapolated"}]


if __name__ == "__main__":
    for row in run():
        print(row)
