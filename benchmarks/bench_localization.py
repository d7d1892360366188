"""MCL speed: the compiled weight update against plain vectorized numpy, a whole filter step
(compiled, against the plain numpy step of ReferenceMonteCarloLocalizer and filterpy's
resampler loop, measured interleaved in the same process), its parts, and the resamplers alone.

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


def _best_interleaved(fns: dict, repeat: int) -> dict:
    """Best time of each function, the functions taking turns (the same machine load)."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return {k: min(v) for k, v in times.items()}


def _cpu_and_best(fns: dict, repeat: int) -> dict:
    """Per function: best wall time and mean CPU time (``time.process_time``, all threads of
    the process) of one call, the functions taking turns."""
    for fn in fns.values():
        fn()
    wall = {k: [] for k in fns}
    cpu = dict.fromkeys(fns, 0.0)
    for _ in range(repeat):
        for k, fn in fns.items():
            c, t = time.process_time(), time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t)
            cpu[k] += time.process_time() - c
    return {k: (min(wall[k]), cpu[k] / repeat) for k in fns}


def _fused_rows(m, sensor, tr, scan, quick: bool) -> list[dict]:
    """The whole step at 10,000 and 2,000 particles: the fused step of this version (one thread
    below ``_step.PARALLEL_MIN_PARTICLES`` particles, else sharing blocks with the helper
    thread; and each of the two forced) against the unfused compiled step with the parallel
    scorer at every count (the step before the fusion), taking turns; equal bit for bit
    (checked). Then the step's phases."""
    import os

    from lmplace.localization import _step as S
    from lmplace.localization.mcl import MonteCarloLocalizer
    from lmplace.sensing import _kernels as K

    class Unfused(MonteCarloLocalizer):
        _fuse = False

    load = os.getloadavg()[0]
    rows = []
    for n in ((2_000,) if quick else (10_000, 2_000)):
        filters = {"fused": MonteCarloLocalizer(m, sensor), "unfused": Unfused(m, sensor)}
        start = None
        for filt in filters.values():
            filt.init_global(n, np.random.default_rng(0))
            if start is None:
                start = filt.particles.copy()
        limits = K.PARALLEL_MIN_POSES, S.PARALLEL_MIN_PARTICLES, S.SHARED_MIN_PARTICLES

        def run(name, parallel_at=None, filters=filters, start=start, limits=limits):
            filt = filters[name]

            def step():
                if parallel_at is not None:
                    K.PARALLEL_MIN_POSES = S.PARALLEL_MIN_PARTICLES = parallel_at
                    S.SHARED_MIN_PARTICLES = parallel_at
                try:
                    filt.init_particles(start, np.random.default_rng(1))
                    filt.step(tr.odometry[1], scan)
                finally:
                    K.PARALLEL_MIN_POSES, S.PARALLEL_MIN_PARTICLES, S.SHARED_MIN_PARTICLES = limits
            return step

        fns = {"fused": run("fused"), "unfused, parallel scorer": run("unfused", 0),
               "fused, one thread": run("fused", 10**9),
               "fused, with the helper thread": run("fused", 0)}
        a, b = filters["fused"], filters["unfused"]
        fns["fused"]()
        fns["unfused, parallel scorer"]()
        if not (np.array_equal(a.particles, b.particles)
                and np.array_equal(a.log_weights, b.log_weights)):
            raise AssertionError("the fused step differs from the unfused step")
        times = _cpu_and_best(fns, 3 if quick else 60)
        ref = times["unfused, parallel scorer"][0]
        for what, (wall, cpu) in times.items():
            rows.append({"what": f"filter step, {what}", "particles": n, "beams": sensor.n_beams,
                         "ms": wall * 1e3, "ns/(particle*beam)": wall / (n * 61) * 1e9,
                         "speedup": ref / wall, "cpu ms": cpu * 1e3, "load": load})
        rows.extend(_part_rows(a, tr, scan, start, n, quick, load))
        rows.extend(_phase_rows(a, tr, scan, start, n, quick, load))
    return rows


def _phase_rows(filt, tr, scan, start, n, quick, load) -> list[dict]:
    """The one-thread fused step by phase, each timed alone (best wall and mean CPU, taking
    turns): beam selection and set-up, motion increment, normals, motion with the raster
    frame, the beam sums (lookup and add), the log-weight terms, the normalization, the
    resampling draw and gather; and the hand-off to the helper thread (a step of no
    particles' blocks: queue, wake, claim)."""
    from lmplace.localization import _step as S
    from lmplace.localization._normals import bulk_standard_normal
    from lmplace.sensing import _kernels as K

    ev, table = filt.evaluator, filt.evaluator.table
    idx = filt.select_beams(scan)
    r, b, lm = scan.ranges[idx], scan.bearings_rad[idx], scan.landmark[idx]
    beams = K.beam_batch(ev.raster, table, r, b, lm)
    coded = S.coded_table(table)
    parts = S.thrun_parts(tr.odometry[1], filt.alphas)
    buf = S.StepBuffers()
    buf.ensure(n)
    rng = np.random.default_rng(3)
    noise = bulk_standard_normal(rng, (3, n), buf.noise)
    new = np.empty((n, 3))
    S._move_local(start, noise, *parts, *filt._frame, new, buf.local)
    S._gather_cells(buf.local, 0, n, beams, coded.codes, coded.lut, table.rows, table.cols,
                    buf.sums)
    prior = np.full(n, -np.log(n))
    log_w, w = np.empty(n), np.empty(n)
    amcl = ev.combination == "amcl"
    S._log_weight_terms(0, n, prior, buf.sums, amcl, 1.0, log_w)
    terms = log_w.copy()
    ok, _ = S._normalize(log_w, w, buf.scratch)
    if not ok:
        raise AssertionError("an impossible scan in the benchmark")
    empty = np.empty((0, 3))
    no_blocks = (empty, np.empty((3, 0)), *parts, *filt._frame, beams, coded.codes, coded.lut,
                 table.rows, table.cols, np.empty((0, 3)), np.empty((0, 3)), np.empty(0),
                 np.empty(0), amcl, 1.0, np.empty(0))

    def normalize():
        log_w[:] = terms
        S._normalize(log_w, w, buf.scratch)

    fns = {"beam selection and set-up": lambda: S.scan_beams(
               scan, filt.select_beams(scan), ev.raster.resolution_m, table),
           "motion increment (thrun_parts)": lambda: S.thrun_parts(tr.odometry[1],
                                                                   filt.alphas),
           "normals (3 x P)": lambda: bulk_standard_normal(rng, (3, n), buf.noise),
           "motion and raster frame": lambda: S._move_local(start, noise, *parts, *filt._frame,
                                                            new, buf.local),
           "beam sums (cells, then lookup and add)": lambda: S._gather_cells(
               buf.local, 0, n, beams, coded.codes, coded.lut, table.rows, table.cols,
               buf.sums),
           "log-weight terms": lambda: S._log_weight_terms(0, n, prior, buf.sums, amcl, 1.0,
                                                           log_w),
           "normalization, weights, N_eff": normalize,
           "resampling draw and gather": lambda: S.systematic_take_seeded(
               new, w, int(rng.integers(2**32)), buf),
           "hand-off to the helper (no blocks)": lambda: S._predict_score_shared(no_blocks)}
    times = _cpu_and_best(fns, 3 if quick else 60)
    return [{"what": f"  phase: {what}", "particles": n, "beams": len(idx), "ms": wall * 1e3,
             "ns/(particle*beam)": float("nan"), "speedup": float("nan"), "cpu ms": cpu * 1e3,
             "load": load} for what, (wall, cpu) in times.items()]


def _part_rows(filt, tr, scan, start, n, quick, load) -> list[dict]:
    """The fused step's parts (serial), each against what it replaced, taking turns: the
    normals (raw words in bulk against numba's per-draw port), the gather (two passes against
    one; uint16 codes against the float64 table), the correction with resampling (compiled
    against Python)."""
    from lmplace.localization import _step as S
    from lmplace.localization._normals import _standard_normal, bulk_standard_normal
    from lmplace.sensing import _kernels as K

    ev = filt.evaluator
    idx = filt.select_beams(scan)
    beams = K.beam_batch(ev.raster, ev.table, scan.ranges[idx], scan.bearings_rad[idx],
                         scan.landmark[idx])
    coded = S.coded_table(ev.table)
    rng = np.random.default_rng(3)
    noise = np.empty((3, n))
    local = K.local_poses(ev.raster, start)
    sums = np.empty(n)
    filt.init_particles(start, np.random.default_rng(1))
    ll = K.log_likelihood(ev.raster, ev.table, start, scan.ranges[idx],
                          scan.bearings_rad[idx], scan.landmark[idx])

    prior = np.full(n, -np.log(n))

    def correct(compiled):
        def run():  # the same prior each time, without re-initializing the filter
            filt._particles = start
            filt._set_log_weights(prior)
            out = (S.weigh(prior, ll, ev.combination, filt.temperature, filt._buffers)
                   if compiled else None)
            if out is None:
                filt._weigh(ll)
            else:
                filt._finish_compiled(*out)
        return run

    fns = {"normals, bulk raw words": lambda: bulk_standard_normal(rng, (3, n), noise),
           "normals, numba per draw (before)": lambda: _standard_normal(rng, 3, n),
           "gather, two passes, uint16 codes": lambda: S._gather_cells(
               local, 0, n, beams, coded.codes, coded.lut, ev.table.rows, ev.table.cols, sums),
           "gather, one pass, uint16 codes (before)": lambda: S._gather_coded_serial(
               local, beams, coded.codes, coded.lut, ev.table.rows, ev.table.cols, sums),
           "gather, one pass, uint16 codes": lambda: S._gather_coded_serial(
               local, beams, coded.codes, coded.lut, ev.table.rows, ev.table.cols, sums),
           "gather, one pass, float64 table (before)": lambda: K._gather_sum_serial(
               local, beams, ev.table, sums),
           "correction + resampling, compiled": correct(True),
           "correction + resampling, Python (before)": correct(False)}
    times = _cpu_and_best(fns, 3 if quick else 60)
    rows = []
    names = list(times)
    for after, before in zip(names[::2], names[1::2], strict=True):
        for what in (after, before):
            wall, cpu = times[what]
            rows.append({"what": f"  part: {what}", "particles": n, "beams": len(idx),
                         "ms": wall * 1e3, "ns/(particle*beam)": float("nan"),
                         "speedup": times[before][0] / wall, "cpu ms": cpu * 1e3,
                         "load": load})
    return rows


def _setup():
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.synthetic import make_environment

    yaml = DATA / "maps" / "intel" / "intel_res0.05.yaml"
    if yaml.is_file():
        return OccupancyGridMap.from_yaml(yaml), "intel 0.05 m"
    return OccupancyGridMap(make_environment("office"), 0.5), "office 0.05 m"


def run(quick: bool) -> list[dict]:
    from lmplace.localization.mcl import MonteCarloLocalizer, ReferenceMonteCarloLocalizer
    from lmplace.localization.resample import RESAMPLERS
    from lmplace.localization.trajectories import random_trajectories
    from lmplace.sensing import _kernels as K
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
    fast = _best(lambda: K.log_likelihood(ev.raster, table, parts, r, b, lm, out), 60)
    slow = _best(lambda: K.log_likelihood_numpy(ev.raster, table, parts, r, b, lm), 3)
    pb = n * len(idx)
    rows = [
        {"what": f"weight update numba ({name})", "particles": n, "beams": len(idx),
         "ms": fast * 1e3, "ns/(particle*beam)": fast / pb * 1e9, "speedup": slow / fast},
        {"what": "weight update numpy (reference)", "particles": n, "beams": len(idx),
         "ms": slow * 1e3, "ns/(particle*beam)": slow / pb * 1e9, "speedup": 1.0},
    ]

    def step_with(filt, start=parts):
        def step():
            filt.init_particles(start, np.random.default_rng(1))
            filt.step(tr.odometry[1], scan)
        return step

    # The step before (plain numpy: ReferenceMonteCarloLocalizer; and with filterpy's loop)
    # and now, taking turns in the same process; the results must be equal bit for bit.
    before = ReferenceMonteCarloLocalizer(m, sensor)
    loop = MonteCarloLocalizer(m, sensor, resampler="filterpy-systematic")
    for filt in (before, loop):
        filt.init_global(n, rng)
    for filt in (before, mcl):
        step_with(filt)()
    if not (np.array_equal(before.particles, mcl.particles)
            and np.array_equal(before.estimate(), mcl.estimate())):
        raise AssertionError("the compiled step differs from the reference step")
    steps = {"loop": step_with(loop), "before": step_with(before), "after": step_with(mcl)}
    t = _best_interleaved(steps, 3 if quick else 60)
    # the same on one thread: the parallel scorer waits for both cores, so on a loaded
    # machine this ratio is the steadier one
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        t1 = _best_interleaved({k: steps[k] for k in ("before", "after")}, 3 if quick else 30)
    finally:
        numba.set_num_threads(threads)
    rows.extend(_fused_rows(m, sensor, tr, scan, quick))
    parts_t = _best_interleaved({
        "predict before": lambda: before.predict(tr.odometry[1]),
        "predict after": lambda: mcl.predict(tr.odometry[1]),
        "estimate before": before.estimate, "estimate after": mcl.estimate,
        "weights": lambda: K.log_likelihood(ev.raster, table, parts, r, b, lm, out)},
        3 if quick else 40)
    for what, key, times in (
            ("filter step, filterpy systematic loop", "loop", t),
            ("filter step, plain numpy step (before)", "before", t),
            ("filter step, compiled (after)", "after", t),
            ("filter step, plain numpy step (before), 1 thread", "before", t1),
            ("filter step, compiled (after), 1 thread", "after", t1)):
        rows.append({"what": what, "particles": n, "beams": k, "ms": times[key] * 1e3,
                     "ns/(particle*beam)": times[key] / (n * k) * 1e9,
                     "speedup": times["before"] / times[key]})
    for what, key, ref in (("  of which weights (compiled kernel)", "weights", None),
                           ("  of which predict before (numpy motion model)", "predict before",
                            None),
                           ("  of which predict after (compiled)", "predict after",
                            "predict before"),
                           ("mean pose (estimate) before (numpy)", "estimate before", None),
                           ("mean pose (estimate) after", "estimate after", "estimate before")):
        rows.append({"what": what, "particles": n, "beams": k, "ms": parts_t[key] * 1e3,
                     "ns/(particle*beam)": float("nan"),
                     "speedup": parts_t[ref] / parts_t[key] if ref else float("nan")})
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
