"""A/B of the fast engine between two checkouts: ``python benchmarks/ab_scale.py OLD NEW``.

For a scale case of ``bench_scale.py`` (``--case LABEL``, repeatable) one worker process per
checkout (``PYTHONPATH`` at that tree, so each imports its own ``lmplace`` and numba cache)
builds the case's problem once, warms the kernels with one untimed repetition and then, on
the driver's word, times one repetition at a time: ``FastEngine(problem).evaluate()`` (the
problem's build is not timed, as in ``bench_scale``; the engine keeps nothing on the
problem between repetitions; where a checkout reports the screening's stages,
``FastEngine.screening_work``, their median CPU seconds are given too), and with
``--greedy`` the
automatic greedy (``GreedyPlacer(epsilon=1.0)``, ``avg``) on the cases the scale benchmark
times it on. The
repetitions interleave (A B, B A, A B, ...: each pair swaps which goes first, so a drift of
the machine's load falls on both), and the report gives the median CPU seconds
(``time.process_time``) of each side, their ratio new / old with a bootstrap 90 % interval,
and the load average. The engine's
kept pairs (``row_ptr``, ``x~``, their values) and ``U_n`` are compared bit for bit by a hash,
and the greedy picks of both sides (``same result``); where the checkouts' candidate rules
differ (the clutter rule changed after #25's baseline), ``--allow-clutter`` gives both the
same candidates.

The machine is shared (docs/uniqueness.md, "Scale"): read the ratio, not the seconds.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Per-stage CPU seconds of the sweep screening (``FastEngine.screening_work``), reported as
#: medians per side when the checkout has them.
STAGES = ("tiling_cpu_s", "filter_cpu_s", "exact_cpu_s")


def _problem(label: str):
    import bench_scale

    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import build_problem

    name, res, n_theta, *_ = bench_scale.CASES[label]
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=61, max_range_m=10.0)
    m = bench_scale._map(name, res)
    return m, sensor, n_theta, build_problem(m, sensor, n_theta=n_theta)


def _engine_rep(problem) -> dict:
    import numpy as np

    from lmplace.uniqueness import FastEngine

    cpu, wall = time.process_time(), time.perf_counter()
    engine = FastEngine(problem)
    result = engine.evaluate()
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    work = getattr(engine, "screening_work", {})
    # the screening's stages, where the checkout reports them (SweepScreening.work)
    stages = {k: work[k] for k in STAGES if k in work}
    # the kept pairs and their values bit for bit, and U_n (``same result`` compares these)
    digest = hashlib.sha1()
    for a in (engine.arrays.row_ptr, engine.arrays.tilde, engine._base.rel, result.log_un):
        digest.update(np.ascontiguousarray(a).tobytes())
    return {"cpu": cpu, "wall": wall, "u": f"{float(result.average)!r} {digest.hexdigest()[:16]}",
            "stages": stages}


def _greedy_rep(placement_problem) -> dict:
    from lmplace.placement import GreedyPlacer

    cpu, wall = time.process_time(), time.perf_counter()
    placement = GreedyPlacer(epsilon=1.0).place(placement_problem, None)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    sites = ",".join(str(int(s)) for s in placement.landmark_ids)
    return {"cpu": cpu, "wall": wall, "picks": len(placement.landmark_ids),
            "sites": hashlib.sha1(sites.encode()).hexdigest()[:12]}


def worker(label: str) -> None:
    """Serve repetitions on stdin (``engine`` / ``greedy``), one JSON line each on stdout."""
    import lmplace

    sys.path.insert(0, str(HERE))
    m, sensor, n_theta, problem = _problem(label)
    placement_problem = None
    print(json.dumps({"ready": lmplace.__file__}), flush=True)
    for line in sys.stdin:
        if line.strip() == "engine":
            print(json.dumps(_engine_rep(problem)), flush=True)
            continue
        if placement_problem is None:
            from lmplace.placement import build_placement_problem
            from lmplace.uniqueness.objectives import AverageUniqueness

            placement_problem = build_placement_problem(
                m, sensor, objective=AverageUniqueness(), n_theta=n_theta,
                allow_clutter=os.environ.get("AB_ALLOW_CLUTTER") == "1")
        print(json.dumps(_greedy_rep(placement_problem)), flush=True)


class _Side:
    def __init__(self, tree: Path, label: str, allow_clutter: bool = False):
        env = dict(os.environ, PYTHONPATH=str(tree), AB_ALLOW_CLUTTER=str(int(allow_clutter)))
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", label],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=tree)
        self.path = str(tree)
        print(f"{tree}: lmplace from {self.rep_line()['ready']}", file=sys.stderr, flush=True)

    def rep_line(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker of {self.path} ended (see its stderr above)")
        return json.loads(line)

    def rep(self, kind: str) -> dict:
        self.proc.stdin.write(kind + "\n")
        self.proc.stdin.flush()
        return self.rep_line()

    def close(self) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def ratio_interval(old: list[float], new: list[float], draws: int = 2000
                   ) -> tuple[float, float]:
    """A seeded bootstrap 90 % interval of ``median(new) / median(old)`` (each side's
    repetitions resampled on their own: a rep is the unit; both sides saw the same load)."""
    import numpy as np

    rng = np.random.default_rng(0)
    a, b = np.asarray(old), np.asarray(new)
    ratios = [np.median(rng.choice(b, b.size)) / np.median(rng.choice(a, a.size))
              for _ in range(draws)]
    return float(np.quantile(ratios, 0.05)), float(np.quantile(ratios, 0.95))


def compare(old: Path, new: Path, label: str, kinds: list[str], reps: int,
            allow_clutter: bool = False) -> list[dict]:
    """Interleaved repetitions of each kind for one case; one row per kind."""
    sides = {"old": _Side(old, label, allow_clutter), "new": _Side(new, label, allow_clutter)}
    rows = []
    try:
        for kind in kinds:
            for side in sides.values():  # warm-up: compile / load the numba cache, untimed
                side.rep(kind)
            times = {"old": [], "new": []}
            seen = {"old": set(), "new": set()}
            stages = {"old": {}, "new": {}}
            loads = []
            for r in range(reps):
                for name in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    out = sides[name].rep(kind)
                    print(f"{label} {kind} rep {r + 1}/{reps} {name}: {out['cpu']:.3f} s CPU",
                          file=sys.stderr, flush=True)
                    times[name].append(out["cpu"])
                    seen[name].add(out.get("sites", out.get("u")))
                    for stage, seconds in out.get("stages", {}).items():
                        stages[name].setdefault(stage, []).append(seconds)
                loads.append(os.getloadavg()[0])
            med = {k: statistics.median(v) for k, v in times.items()}
            low, high = ratio_interval(times["old"], times["new"])
            rows.append({"case": label, "timed": kind, "reps": reps,
                         "old_cpu_s": round(med["old"], 4), "new_cpu_s": round(med["new"], 4),
                         "new/old": round(med["new"] / med["old"], 4),
                         "new/old 90%": f"{low:.3f}-{high:.3f}",
                         "same result": seen["old"] == seen["new"],
                         "load": f"{min(loads):.1f}-{max(loads):.1f}",
                         "old_all": [round(t, 3) for t in times["old"]],
                         "new_all": [round(t, 3) for t in times["new"]],
                         **{f"{name}_{stage} (median)": round(statistics.median(v), 4)
                            for name in ("old", "new") for stage, v in stages[name].items()}})
            print(json.dumps(rows[-1]), flush=True)
    finally:
        for side in sides.values():
            side.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="checkout of the baseline (its root)")
    parser.add_argument("new", type=Path, help="checkout to compare (its root)")
    parser.add_argument("--case", action="append", help="bench_scale case label (repeatable)")
    parser.add_argument("--reps", type=int, default=7, help="timed repetitions per side")
    parser.add_argument("--greedy", action="store_true",
                        help="also time the greedy, on the cases bench_scale times it on")
    parser.add_argument("--no-engine", action="store_true", help="time only the greedy")
    parser.add_argument("--allow-clutter", action="store_true",
                        help="greedy over every candidate, clutter sites too (the same set in "
                             "checkouts whose clutter rule differs)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    import bench_scale

    for label in args.case or ["intel 0.5 m x4"]:
        greedy = args.greedy and bench_scale.CASES[label][3]
        kinds = ([] if args.no_engine else ["engine"]) + (["greedy"] if greedy else [])
        compare(args.old.resolve(), args.new.resolve(), label, kinds, args.reps,
                args.allow_clutter)
    return 0


if __name__ == "__main__":  # pragma: no cover
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        worker(sys.argv[2])
    else:
        sys.exit(main())
