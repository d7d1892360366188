"""MCL speed: the compiled weight update against plain vectorized numpy, a whole filter step
with filterpy's and with the compiled resampler, and the resamplers alone.

Weight update: ns per particle x beam at 10,000 particles x 61 beams on the Intel map at its
native 0.05 m (synthetic "office" map when the shared data is absent).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

TITLE = "MCL weight update, filter step and resampling"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _best(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _setup():
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.synthetic import make_environment

    yaml = DATA / "maps" / "intel" / "intel_res0.05.yaml"
    if yaml.is_file():
        return OccupancyGridMap.from_yaml(yaml), "intel 0.05 m"
    return OccupancyGridMap(make_environment("office"), 0.5), "office 0.05 m"


def run(quick: bool) -> list[dict]:
    from lmplace.localization import _kernels as K
    from lmplace.localization.mcl import MonteCarloLocalizer
    from lmplace.localization.resample import RESAMPLERS
    from lmplace.localization.trajectories import random_trajectories
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    m, name = _setup()
    sensor = LikelihoodFieldSensor()
    n = 2_000 if quick else 10_000
    k = sensor.n_beams
    rng = np.random.default_rng(0)
    tr = random_trajectories(m, sensor, (), 1, 3, seed=0)[0]
    scan = tr.scans[1]
    mcl = MonteCarloLocalizer(m, sensor)
    mcl.init_global(n, rng)
    idx = mcl.select_beams(scan)
    r, b, lm = scan.ranges[idx], scan.bearings_rad[idx], scan.landmark[idx]
    parts = mcl.particles.copy()
    out = np.empty(n)
    ev = mcl.evaluator  # the sensor's evaluator: tables + compiled gather kernel
    table = ev.table
    fast = _best(lambda: K.log_likelihood(ev.raster, table, parts, r, b, lm, out), 20)
    slow = _best(lambda: K.log_likelihood_numpy(ev.raster, table, parts, r, b, lm), 3)
    pb = n * len(idx)
    rows = [
        {"what": f"weight update numba ({name})", "particles": n, "beams": len(idx),
         "ms": fast * 1e3, "ns/(particle*beam)": fast / pb * 1e9, "speedup": slow / fast},
        {"what": "weight update numpy (reference)", "particles": n, "beams": len(idx),
         "ms": slow * 1e3, "ns/(particle*beam)": slow / pb * 1e9, "speedup": 1.0},
    ]

    def step_with(filt):
        def step():
            filt.init_particles(parts, np.random.default_rng(1))
            filt.step(tr.odometry[1], scan)
        return step

    # the whole step before (filterpy's loop) and after (compiled) in the same process
    before = MonteCarloLocalizer(m, sensor, resampler="filterpy-systematic")
    before.init_global(n, rng)
    t_before = _best(step_with(before), 5)
    t_step = _best(step_with(mcl), 5)
    t_pred = _best(lambda: mcl.predict(tr.odometry[1]), 5)
    for what, t, speedup in (
            ("filter step, filterpy systematic resampler (before)", t_before, 1.0),
            ("filter step, compiled systematic resampler", t_step, t_before / t_step)):
        rows.append({"what": what, "particles": n, "beams": k, "ms": t * 1e3,
                     "ns/(particle*beam)": t / (n * k) * 1e9, "speedup": speedup})
    rows.append({"what": "  of which predict (motion model)", "particles": n, "beams": k,
                 "ms": t_pred * 1e3, "ns/(particle*beam)": float("nan"),
                 "speedup": float("nan")})
    w = rng.random(n)
    w /= w.sum()
    for name_r in ("systematic", "stratified", "residual", "multinomial"):
        ref = RESAMPLERS[f"filterpy-{name_r}"]
        t_ref = _best(lambda fn=ref: fn(w, np.random.default_rng(2)), 3)
        rows.append({"what": f"  resample {name_r} (filterpy)", "particles": n, "beams": 0,
                     "ms": t_ref * 1e3, "ns/(particle*beam)": float("nan"), "speedup": 1.0})
        if name_r in ("systematic", "stratified"):
            fast_r = RESAMPLERS[name_r]
            t = _best(lambda fn=fast_r: fn(w, np.random.default_rng(2)), 3)
            rows.append({"what": f"  resample {name_r} (compiled, same indices)",
                         "particles": n, "beams": 0, "ms": t * 1e3,
                         "ns/(particle*beam)": float("nan"), "speedup": t_ref / t})
    rows[0]["note"] = ("numba kernel parallel over particles with per-cell tabulated beam "
                       "terms; numpy = map-frame endpoints, Raster.cell_of, eq. 7 terms")
    return rows
