"""MCL on the real Intel Research Lab log (GMapping-corrected poses as ground truth).

Position tracking with 5000 particles (target: RMSE < 0.15 m, max error < 1 m) and global
localization from 10 seeds (success = the mean-pose error stays below 1 m from some update to
the end of the log; median updates to converge). The trial and its defaults are the ones of
``lmplace localize --log`` (``paper`` preset, 0.5 m / 30 deg update rule, the sensor's 10 m
range; see docs/localization.md). Skipped when ../shared/data is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TITLE = "MCL on the Intel log (tracking and global localization)"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
TRANSFORM = (10.86, 23.16, -2.9)


def run(quick: bool) -> list[dict]:
    from lmplace.localization.presets import preset_options
    from lmplace.localization.runs import log_run
    from lmplace.maps.carmen import MapTransform, read_carmen_log
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    yaml = DATA / "maps" / "intel" / "intel_res0.05.yaml"
    if not yaml.is_file():
        return [{"mode": "skipped", "note": f"no real data at {DATA}"}]
    m = OccupancyGridMap.from_yaml(yaml)
    log = read_carmen_log(DATA / "logs" / "intel-corrected.log.gz").transformed(
        MapTransform(*TRANSFORM))
    sensor = LikelihoodFieldSensor(n_beams=log.n_beams, fov_deg=180.0)
    rows = []
    for seed in range(1 if quick else 3):
        tr = log_run(m, sensor, log, mode="tracking", n_particles=5000,
                     seed=seed, **preset_options("paper", "tracking"))
        rows.append({"mode": "tracking", "seed": seed, "particles": 5000,
                     "rmse_m": tr.rmse_m, "max_error_m": tr.max_error_m,
                     "converged_after": tr.convergence(1.0) or -1, "seconds": tr.seconds})
    seeds = range(3 if quick else 10)
    conv = []
    for seed in seeds:
        tr = log_run(m, sensor, log, mode="global", n_particles=20000,
                     seed=seed, **preset_options("paper", "global"))
        c = tr.convergence(1.0)
        conv.append(c)
        after = tr.error_m[c - 1:] if c else np.array([np.nan])
        rows.append({"mode": "global", "seed": seed, "particles": 20000,
                     "rmse_m": float(np.sqrt(np.mean(after**2))),
                     "max_error_m": float(np.max(after)),
                     "converged_after": c or -1, "seconds": tr.seconds})
    ok = [c for c in conv if c is not None]
    rows[-1]["note"] = (f"global: {len(ok)}/{len(conv)} converged, median "
                        f"{np.median(ok) if ok else float('nan'):.0f} updates; global rows "
                        "give RMSE/max after convergence")
    return rows
