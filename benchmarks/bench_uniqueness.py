"""Uniqueness maps: fast engine vs the literal reference (eq. 5 over all pairs).

Per map (0.5 m working grid, 4 headings, 61 beams, 180°, 10 m unless quick): states M,
candidates N, fast engine time (screening + evaluation, after compilation; median of 3),
compile_s (the very first FastEngine build in this process: numba compilation or cache load),
reference time (all rows, or a random subset of rows extrapolated to M when the full run would
take over a minute: see the note), the ratio, and the peak resident memory growth of one fast run.
"""

from __future__ import annotations

import statistics
import threading
import time
from pathlib import Path

import numpy as np

TITLE = "uniqueness engines (fast vs reference)"

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps"


class _PeakRSS:
    """Peak resident set size growth (MB) while the block runs, sampled every 5 ms."""

    def __enter__(self):
        self.base = self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()
        return self

    @staticmethod
    def _rss() -> int:
        with open("/proc/self/statm") as fh:
            import os

            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    def _watch(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            time.sleep(0.005)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())
        self.mb = (self.peak - self.base) / 1e6


def _maps(quick: bool):
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.synthetic import make_environment

    yield "symmetric", OccupancyGridMap(make_environment("symmetric"), 0.5)
    yield "corridor (80 m)", OccupancyGridMap(make_environment("corridor"), 0.5)
    if quick:
        return
    for name, path in (("intel", DATA / "intel" / "intel_res0.05.yaml"),
                       ("tb3-world", DATA / "tb3-world" / "map.yaml")):
        if path.is_file():
            yield name, OccupancyGridMap.from_yaml(path, 0.5)


def run(quick: bool = False) -> list[dict]:
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import FastEngine, ReferenceEngine, build_problem

    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=61, max_range_m=10.0)
    rows, compiled = [], False
    rng = np.random.default_rng(0)
    for name, m in _maps(quick):
        p = build_problem(m, sensor, n_theta=4)
        compile_s = ""
        if not compiled:
            t = time.perf_counter()
            FastEngine(p).evaluate()
            compile_s = time.perf_counter() - t
            compiled = True
        times = []
        for _ in range(3):
            t = time.perf_counter()
            eng = FastEngine(p)
            res = eng.evaluate()
            times.append(time.perf_counter() - t)
        fast_s = statistics.median(times)
        with _PeakRSS() as mem:
            FastEngine(p).evaluate()
        ref = ReferenceEngine(p)
        n = len(p.states)
        sample = rng.choice(n, size=min(n, 40), replace=False)
        t = time.perf_counter()
        _, log_un = ref.evaluate_rows((), sample)
        per_row = (time.perf_counter() - t) / len(sample)
        err = float(np.max(np.abs(log_un - res.log_un[sample])))
        note = ""
        if per_row * n > (20 if quick else 60):
            n_rows = min(n, 60 if quick else 300)
            sub = rng.choice(n, size=n_rows, replace=False)
            t = time.perf_counter()
            _, log_un = ref.evaluate_rows((), sub)
            ref_s = (time.perf_counter() - t) / n_rows * n
            err = max(err, float(np.max(np.abs(log_un - res.log_un[sub]))))
            note = (f"reference times are extrapolated from {n_rows} random rows of M "
                    "(a full run would take over a minute)")
        else:
            t = time.perf_counter()
            full = ref.evaluate()
            ref_s = time.perf_counter() - t
            err = float(np.max(np.abs(full.log_un - res.log_un)))
        rows.append({"map": name, "M": n, "N": len(p.candidates), "beams": sensor.n_beams,
                     "pairs": eng.n_pairs, "fast_s": fast_s, "compile_s": compile_s,
                     "reference_s": ref_s, "ratio": ref_s / fast_s,
                     "max_dlog_un": err, "peak_mem_MB": mem.mb, "note": note})
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
