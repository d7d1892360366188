"""Scaling of the fast engine: a tiled building (1x, 2x, 4x, 8x) and Intel at finer grids.

One subprocess per case (so memory is measured per case; sizes as in docs/uniqueness.md,
"Speed"): states M, candidates N, the (row, tile) blocks, the share of them the tile bound
ruled out and the share holding a member the filter passed (*live*: swept to the last beam),
the pairs the screening's per-beam filter visited (the members of the other
blocks; docs/uniqueness.md, "Scale"), the pairs it passed on to
the exact sums and the pairs kept, the filter's beams per visited pair, screening and engine
time (build + one evaluation; wall and CPU seconds, and the load average: the machine is
shared) with the default vectorized screening (``sweep``), the screening's CPU seconds per
stage (``tiling``: offset ids, tiles and the tiling choice; ``filter``; ``exact``: the
``float64`` sums and the pair arrays written), the minor page faults of the build (first
touches of memory, which this virtual machine charges unevenly: docs/uniqueness.md,
"Scale"), the engine time per surviving pair, the measured peak memory
growth of building the engine and one evaluation (the process's peak resident set,
``ru_maxrss``, minus its resident set before; the warm-up compiles on a tiny room so its peak
is lower) next to the engine's own estimate (``FastEngine.memory_estimate_bytes``), and for
some cases the automatic greedy (Algorithm 1, gradient stop, ``avg``: seconds, picks, mean
seconds of the first and the last five picks, CPU seconds of the run and CPU milliseconds per
pick over the first and the last fifty; on Intel also with every bound computed afresh,
``FastSession.reuse_bounds = False``, for the ratio) and the latency of adding / removing one
landmark in a session holding ten. On the 0.5 m wings the engine's CPU time is also compared
in the same process (A/B interleaved, three rounds, medians) with the sweep over tiles of
nearby states without the tile bound (the sweep before issue 26) and, once, with the
pair-by-pair screening (``screening="pairs"``), each checked to keep the very same pairs.
The whole Infinite Corridor map is built from the shared
log with the ``maps from-log`` builder (0.1 m), then resampled to 0.5 m. ``--quick``: three
small cases; ``--case LABEL``: one case; ``--case LABEL --engine streaming [--checkpoint
FILE]``: one case with the streaming engine (:func:`_streaming_case`; the fast engine refuses
the finest cases for memory), ``... --split ROWS``: where its time goes
(:func:`_streaming_split`). (The 2x2-block screening the engine used before the
sweep is gone; its ratio to the sweep is a figure in docs/uniqueness.md, "Scale".)
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

TITLE = "scale (fast engine: screening, memory, greedy)"

HERE = Path(__file__).resolve().parent
DATA = HERE.parents[1] / "shared" / "data"
INTEL = DATA / "maps" / "intel" / "intel_res0.05.yaml"
CORRIDOR_LOG = DATA / "logs" / "infinite-corridor-corrected.log.gz"

# case: (map, resolution_m, headings, greedy, latency); cases in AB also get the screening
# comparison
CASES = {
    "office-tiled-1": ("office-tiled-1", 0.5, 4, False, False),
    "office-tiled-2": ("office-tiled-2", 0.5, 4, False, False),
    "office-tiled-4": ("office-tiled-4", 0.5, 4, True, False),
    "office-tiled-8": ("office-tiled-8", 0.5, 4, False, False),
    "intel 0.5 m x4": ("intel", 0.5, 4, True, True),
    "intel 0.5 m x8": ("intel", 0.5, 8, False, False),
    "intel 0.35 m x4": ("intel", 0.35, 4, False, False),
    "intel 0.35 m x8": ("intel", 0.35, 8, False, False),
    "intel 0.25 m x4": ("intel", 0.25, 4, False, False),
    "intel 0.25 m x8": ("intel", 0.25, 8, False, False),
    "infinite corridor 0.5 m x4": ("corridor-log", 0.5, 4, True, False),
    # a real building's size and density: Intel's native map mirrored into 2 x 2 wings
    "intel 2x2 wings 0.5 m x4": ("intel-2x2", 0.5, 4, True, False),
    "intel 2x2 wings 0.25 m x8": ("intel-2x2", 0.25, 8, False, False),  # 205,312 states
}
QUICK = ("office-tiled-1", "office-tiled-2", "intel 0.5 m x4")
AB = ("intel 2x2 wings 0.5 m x4",)


def _map(name: str, resolution: float):
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.synthetic import make_environment

    if name == "intel":
        return OccupancyGridMap.from_yaml(INTEL, resolution)
    if name == "intel-2x2":
        return OccupancyGridMap(intel_wings(), resolution)
    if name == "corridor-log":
        from lmplace.maps.carmen import build_map_from_log, read_carmen_log

        grid = build_map_from_log(read_carmen_log(CORRIDOR_LOG), 0.1, max_range_m=10.0)
        return OccupancyGridMap(grid, resolution)
    return OccupancyGridMap(make_environment(name), resolution)


def intel_wings():
    """A real-building-sized floor (issue-sized: about 20k states at 0.5 m and 4 headings):
    Intel's native grid and its mirror images as four wings, ``[[flipped up-down, both
    flipped], [as is, flipped left-right]]``, touching (their outer walls meet), so that the
    density of walls, rooms and clutter is a real map's and the look-alike wings are the
    kind of symmetry landmarks are for."""
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.occupancy import OccupancyGrid
    from lmplace.types import Raster

    native = OccupancyGridMap.from_yaml(INTEL, 0.5).grid
    c = np.asarray(native.cells)
    cells = np.block([[c, c[:, ::-1]], [c[::-1, :], c[::-1, ::-1]]])
    r = native.raster
    return OccupancyGrid(cells, Raster(r.origin_x_m, r.origin_y_m, 0.0, r.resolution_m,
                                       cells.shape[0], cells.shape[1]))


def _rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _case(label: str, quick: bool) -> dict:
    """One case, in this process (called in a subprocess by :func:`run`)."""
    from lmplace.maps.grid import OccupancyGrid, OccupancyGridMap
    from lmplace.placement import GreedyPlacer, build_placement_problem
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.types import Raster
    from lmplace.uniqueness import FastEngine, FastSession, build_problem
    from lmplace.uniqueness.objectives import AverageUniqueness

    name, res, n_theta, greedy, latency = CASES[label]
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=61, max_range_m=10.0)
    cells = np.zeros((10, 14), np.int8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = 1
    cells[4:6, 5] = 1
    tiny = OccupancyGridMap(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.5, 10, 14)), 0.5)
    warm = build_problem(tiny, sensor)
    FastEngine(warm).evaluate()  # numba compilation / cache load
    m = _map(name, res)
    problem = build_problem(m, sensor, n_theta=n_theta)
    before = _rss_bytes()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t, cpu = time.perf_counter(), time.process_time()
    engine = FastEngine(problem)
    engine.evaluate()
    engine_s, engine_cpu = time.perf_counter() - t, time.process_time() - cpu
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - before
    work = engine.screening_work
    row = {"case": label, "M": len(problem.states), "N": len(problem.candidates),
           "tiles": work["tile_order"], "tile blocks": work["tile_blocks"],
           "blocks pruned %": round(100 * work["tile_blocks_pruned"]
                                    / max(1, work["tile_blocks"]), 1),
           "blocks live %": round(100 * work["tile_blocks_live"]
                                  / max(1, work["tile_blocks"]), 1),
           "pairs visited": work["pairs_visited"], "filter kept": work["filter_kept"],
           "pairs": engine.n_pairs,
           "beams per visited pair": round(work.get("beams_per_visited_pair", 0.0), 1),
           "screen_s": engine.screening_seconds,
           **{f"{stage}_cpu_s": work[f"{stage}_cpu_s"] for stage in ("tiling", "filter",
                                                                      "exact")},
           "engine_s": engine_s,
           "engine_cpu_s": engine_cpu, "ns_per_pair": 1e9 * engine_s / engine.n_pairs,
           "ns_per_pair_cpu": 1e9 * engine_cpu / engine.n_pairs,
           "page faults": faults, "peak_MB": peak / 1e6,
           "estimate_MB": engine.memory_estimate_bytes() / 1e6,
           "load": os.getloadavg()[0]}
    if label in AB and not quick:
        row.update(_screening_ab(problem, engine))
    del engine
    if greedy and not quick:
        pp = build_placement_problem(m, sensor, objective=AverageUniqueness(),
                                     n_theta=n_theta)
        # with the bound values kept between steps (the default), and on the smaller maps
        # also with every bound computed afresh, for the ratio in the same process
        for reuse in (True, False) if latency else (True,):
            FastSession.reuse_bounds = reuse
            stamps = []
            placer = GreedyPlacer(epsilon=1.0)
            placer.on_pick = lambda *_, stamps=stamps: stamps.append(
                (time.perf_counter(), time.process_time()))
            t, cpu = time.perf_counter(), time.process_time()
            placement = placer.place(pp, None)
            if not reuse:
                row["greedy_s fresh bounds"] = time.perf_counter() - t
                continue
            row["greedy_s"] = time.perf_counter() - t
            row["greedy_cpu_s"] = time.process_time() - cpu
            row["picks"] = placement.stop_count
            steps = np.diff([t] + [w for w, _ in stamps])
            cpu_steps = np.diff([cpu] + [c for _, c in stamps])
            if len(steps) >= 10:
                row["pick_s_first5"] = float(np.mean(steps[:5]))
                row["pick_s_last5"] = float(np.mean(steps[-5:]))
                # CPU per pick over the first and the last fifty (the machine is shared)
                row["pick_cpu_ms_first50"] = 1e3 * float(np.mean(cpu_steps[:50]))
                row["pick_cpu_ms_last50"] = 1e3 * float(np.mean(cpu_steps[-50:]))
        FastSession.reuse_bounds = True
    if latency:
        engine = FastEngine(problem)
        rng = np.random.default_rng(0)
        ids = [int(i) for i in rng.choice(problem.candidates.ids, size=11, replace=False)]
        session = engine.session(ids[:10])
        adds, removes = [], []
        for _ in range(5):
            t = time.perf_counter()
            session.add(ids[10])
            _ = session.u_n
            adds.append(time.perf_counter() - t)
            t = time.perf_counter()
            session.remove(ids[10])
            _ = session.u_n
            removes.append(time.perf_counter() - t)
        row["add_ms"] = 1e3 * statistics.median(adds)
        row["remove_ms"] = 1e3 * statistics.median(removes)
    return row


def _streaming_case(label: str, checkpoint: str | None = None) -> dict:
    """One case with the streaming engine (``--engine streaming``), in this process: wall and
    CPU seconds of building the engine and one landmark-free evaluation, the pairs kept, the
    process's peak resident set (``ru_maxrss``: everything, the problem included) and its
    growth over the resident set before the engine, the engine's estimate, the blocks, the
    load average before and after."""
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import build_problem
    from lmplace.uniqueness.streaming import StreamingEngine

    name, res, n_theta, _, _ = CASES[label]
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=61, max_range_m=10.0)
    load_before = os.getloadavg()
    t = time.perf_counter()
    problem = build_problem(_map(name, res), sensor, n_theta=n_theta)
    problem_s = time.perf_counter() - t
    before = _rss_bytes()
    t, cpu = time.perf_counter(), time.process_time()
    stamps = []

    def progress(done, total):  # rows per second while it runs (stderr), for long cases
        stamps.append((time.perf_counter() - t, done))
        print(f"{stamps[-1][0]:.1f} s: {done:,} of {total:,} rows, load "
              f"{os.getloadavg()[0]:.1f}", file=sys.stderr, flush=True)

    engine = StreamingEngine(problem, progress=progress, checkpoint=checkpoint)
    setup_s = time.perf_counter() - t
    result = engine.evaluate()
    engine_s, engine_cpu = time.perf_counter() - t, time.process_time() - cpu
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    info = engine.info
    return {"case": label, "engine": "streaming", "M": len(problem.states),
            "N": len(problem.candidates), "pairs": engine.n_pairs,
            "pairs per state": round(engine.n_pairs / len(problem.states)),
            "pairs visited": info.get("screening_pairs_visited"),
            "filter kept": info.get("screening_filter_kept"), "tiles": info["tile_order"],
            "blocks": info["blocks"], "problem_s": problem_s, "setup_s": setup_s,
            "engine_s": engine_s, "engine_cpu_s": engine_cpu,
            "ns_per_pair": 1e9 * engine_s / engine.n_pairs,
            "ns_per_pair_cpu": 1e9 * engine_cpu / engine.n_pairs,
            "peak_rss_MB": peak / 1e6, "peak_growth_MB": (peak - before) / 1e6,
            "estimate_MB": engine.memory_estimate_bytes() / 1e6,
            **{k: info[k] for k in ("screen_seconds", "screen_cpu_seconds", "reduce_seconds",
                                   "reduce_cpu_seconds", "rows_resumed")},
            "mean U_n": float(np.mean(result.u_n)), "threads": info["threads"],
            "load before": load_before, "load after": os.getloadavg()}


def _streaming_split(label: str, rows: int) -> dict:
    """Where the streaming engine's time goes (``--engine streaming --split ROWS``): on blocks
    of ``rows`` rows at a quarter, half and three quarters of the states, CPU seconds of the
    ``float32`` filter alone (``filter_masks`` with the sweep's own arguments), of the whole
    sweep call (the filter and the exact re-screening of what it passes) and of the engine's
    reduction, with the filter's pair-beam terms and the pairs kept."""
    import numba

    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import build_problem
    from lmplace.uniqueness._screening import filter_masks
    from lmplace.uniqueness.streaming import RowCheckpoint, StreamingEngine

    name, res, n_theta, _, _ = CASES[label]
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=61, max_range_m=10.0)
    cpu = time.process_time()
    problem = build_problem(_map(name, res), sensor, n_theta=n_theta)
    problem_cpu = time.process_time() - cpu
    cpu = time.process_time()
    engine = StreamingEngine(problem)
    setup_cpu = time.process_time() - cpu
    m, sw = len(problem.states), engine.sweep
    n_cells = len(engine._ras.real)
    no_lm = np.zeros(n_cells, bool)
    pen_l = np.full(n_cells, engine.params.pen_l_off)
    sums = {n: np.zeros(m, bool if n == "done" else np.int64 if n == "count" else float)
            for n in RowCheckpoint.names}
    out = {"case": label, "M": m, "problem_cpu_s": problem_cpu, "setup_cpu_s": setup_cpu,
           "tiling": sw.order_used, "tiles": len(sw.tile_state), "offsets": len(sw.offsets),
           "blocks": []}
    for share in (0.25, 0.5, 0.75):
        r0 = int(share * m)
        r1 = min(m, r0 + rows)
        cpu = time.process_time()
        previous = numba.set_parallel_chunksize(0)  # as SweepScreening.screen
        try:
            _, beams, _, _ = filter_masks(r0, r1, sw.ids, sw.count, sw.tile_state,
                                          sw.tile_head, sw.base, sw.pen32, sw.offsets, sw.thr,
                                          numba.config.NUMBA_NUM_THREADS, sw.bound)
        finally:
            numba.set_parallel_chunksize(previous)
        filter_cpu = time.process_time() - cpu
        engine._times = dict.fromkeys(("screen_seconds", "screen_cpu_seconds",
                                       "reduce_seconds", "reduce_cpu_seconds"), 0.0)
        kept = engine._block(r0, r1, sums, no_lm, pen_l, np.zeros(m, bool))
        out["blocks"].append({"r0": r0, "rows": r1 - r0, "pairs": kept,
                              "filter_cpu_s": filter_cpu,
                              "sweep_cpu_s": engine._times["screen_cpu_seconds"],
                              "reduce_cpu_s": engine._times["reduce_cpu_seconds"],
                              "filter_terms": int(64 * beams.sum()),
                              "load": os.getloadavg()[0]})
    return out


def _engine_cpu(problem, **options):
    from lmplace.uniqueness import FastEngine

    cpu = time.process_time()
    engine = FastEngine(problem, **options)
    engine.evaluate()
    return time.process_time() - cpu, engine


def _screening_ab(problem, default) -> dict:
    """Engine CPU seconds of the default screening (``tile_order = "auto"``: scan-space tiles
    with the tile bound where they cost less) against the sweep over nearby-state tiles
    without the bound (the sweep before issue 26) and the pair-by-pair screening, in this
    process (ABAB..., medians); every variant must keep the default's pairs."""
    from lmplace.uniqueness._screening import SweepScreening

    def same(engine):
        a, b = engine.arrays, default.arrays
        if not (np.array_equal(a.row_ptr, b.row_ptr) and np.array_equal(a.tilde, b.tilde)
                and np.array_equal(engine._base.rel, default._base.rel)):
            raise AssertionError("screenings kept different pairs")

    times = {"auto": [], "map": []}
    for _ in range(3):
        for variant in times:
            SweepScreening.tile_order = variant
            seconds, engine = _engine_cpu(problem)
            same(engine)
            times[variant].append(seconds)
            del engine
    SweepScreening.tile_order = "auto"
    pairs_s, engine = _engine_cpu(problem, screening="pairs")
    same(engine)
    new, old = statistics.median(times["auto"]), statistics.median(times["map"])
    return {"engine_cpu_s (median)": new, "engine_cpu_s map tiles, no bound": old,
            "speedup vs map tiles": old / new, "engine_cpu_s pairs": pairs_s,
            "speedup vs pairs": pairs_s / new, "load after A/B": os.getloadavg()[0]}


def run(quick: bool = False) -> list[dict]:
    rows = []
    for label in (QUICK if quick else CASES):
        if CASES[label][0].startswith("intel") and not INTEL.is_file():
            continue
        if CASES[label][0] == "corridor-log" and not CORRIDOR_LOG.is_file():
            continue
        cmd = [sys.executable, str(Path(__file__).resolve()), "--case", label]
        if quick:
            cmd.append("--quick")
        out = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if out.returncode:
            rows.append({"case": label, "note": f"{label} failed: "
                         f"{out.stderr.strip().splitlines()[-1:]}"})
            continue
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)  # progress while it runs
    keys = list(dict.fromkeys(k for r in rows for k in r))
    for r in rows:
        for k in keys:
            r.setdefault(k, "")
    if rows:
        rows[0]["note"] = ("2-core machine shared with other jobs: compare the ratios (same "
                           "process), not absolute seconds across rows")
    return rows


if __name__ == "__main__":  # pragma: no cover
    if "--case" in sys.argv:
        sys.path.insert(0, str(HERE))
        label = sys.argv[sys.argv.index("--case") + 1]
        if "--engine" in sys.argv and sys.argv[sys.argv.index("--engine") + 1] == "streaming":
            path = (sys.argv[sys.argv.index("--checkpoint") + 1]
                    if "--checkpoint" in sys.argv else None)
            if "--split" in sys.argv:
                rows = int(sys.argv[sys.argv.index("--split") + 1])
                print(json.dumps(_streaming_split(label, rows)))
            else:
                print(json.dumps(_streaming_case(label, path)))
        else:
            print(json.dumps(_case(label, "--quick" in sys.argv)))
    else:
        for r in run("--quick" in sys.argv):
            print(r)
