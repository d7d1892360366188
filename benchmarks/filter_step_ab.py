"""The MCL filter step of this tree against another checkout's, taking turns (ABAB...).

``python benchmarks/filter_step_ab.py --baseline /work/main [--rounds 4] [--steps 60]`` runs,
``rounds`` times each and alternately, one process with the baseline's code
(``PYTHONPATH=<baseline>``) and one with this tree's, each timing ``steps`` filter steps
(``step(odometry, scan)``: motion, 61-beam correction, resampling, from the same particles
each time: the re-initialization before each step is not timed) at 2,000 and 10,000
particles, for a global cloud (uniform over the Intel map's free space) and a tracking cloud
(Gaussian around one pose).
It prints per case the best and median wall time and the mean CPU time (``time.process_time``,
all threads) of each side, their ratios, and the load average; both sides must give the same
log-weights and particles (checked). Not a ``bench_*`` module: ``run.py`` does not run it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CASES = [(kind, n) for kind in ("global", "tracking") for n in (2_000, 10_000)]


def worker(steps: int) -> dict:
    sys.path.insert(0, str(HERE))
    from bench_localization import _setup

    from lmplace.localization.mcl import MonteCarloLocalizer
    from lmplace.localization.trajectories import random_trajectories
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    m, _ = _setup()
    sensor = LikelihoodFieldSensor()
    tr = random_trajectories(m, sensor, (), 1, 3, seed=0)[0]
    scan = tr.scans[1]
    out = {"load": os.getloadavg()[0]}
    for kind, n in CASES:
        filt = MonteCarloLocalizer(m, sensor)
        if kind == "global":
            filt.init_global(n, np.random.default_rng(0))
        else:
            filt.init_tracking(tr.poses[1], (0.2, 0.2, 0.1), n, np.random.default_rng(0))
        start = filt.particles.copy()

        for _ in range(5):  # compiled, caches warm
            filt.init_particles(start, np.random.default_rng(1))
            filt.step(tr.odometry[1], scan)
        walls = []
        cpu = 0.0
        for _ in range(steps):
            filt.init_particles(start, np.random.default_rng(1))  # not timed
            c, t = time.process_time(), time.perf_counter()
            filt.step(tr.odometry[1], scan)
            walls.append(time.perf_counter() - t)
            cpu += time.process_time() - c
        out[f"{kind} {n}"] = {"best": min(walls), "median": float(np.median(walls)),
                              "cpu": cpu / steps, "check": [float(np.sum(filt.log_weights)),
                                        float(np.sum(filt.particles))]}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="/work/main", help="checkout to compare with")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.steps)))
        return 0
    sides = {"baseline": Path(args.baseline).resolve(), "this": HERE.parent}
    runs = {k: [] for k in sides}
    for _ in range(args.rounds):
        for side, root in sides.items():
            env = dict(os.environ, PYTHONPATH=str(root))
            res = subprocess.run([sys.executable, __file__, "--worker", "--steps",
                                  str(args.steps)], env=env, capture_output=True, text=True,
                                 check=True)
            runs[side].append(json.loads(res.stdout.strip().splitlines()[-1]))
    loads = [r["load"] for rs in runs.values() for r in rs]
    print(f"load average {min(loads):.1f}-{max(loads):.1f}; {args.rounds} rounds x "
          f"{args.steps} steps per side; baseline {sides['baseline']}")
    print(f"{'case':>16} | {'best ms (base/this)':>22} | {'median ms':>17} | "
          f"{'CPU ms':>15} | ratios best, median, CPU")
    for kind, n in CASES:
        key = f"{kind} {n}"
        agg = {}
        for side, rs in runs.items():
            agg[side] = (min(r[key]["best"] for r in rs),
                         float(np.median([r[key]["median"] for r in rs])),
                         float(np.mean([r[key]["cpu"] for r in rs])))
        checks = {tuple(np.ravel(r[key]["check"])) for rs in runs.values() for r in rs}
        if len(checks) != 1:
            raise AssertionError(f"{key}: the two sides' log-weights or particles differ: {checks}")
        b, t = agg["baseline"], agg["this"]
        print(f"{key:>16} | {b[0] * 1e3:9.3f} / {t[0] * 1e3:9.3f} | {b[1] * 1e3:7.3f} / "
              f"{t[1] * 1e3:7.3f} | {b[2] * 1e3:6.3f} / {t[2] * 1e3:6.3f} | "
              f"{b[0] / t[0]:.2f}x, {b[1] / t[1]:.2f}x, {b[2] / t[2]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
