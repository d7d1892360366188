"""Reflector localization: a single-scan global fix by constellation matching.

A 500-reflector map (uniform in a square sized so that about 50 lie within the 30 m range of
a pose in its middle, no walls), scans of the 50 nearest with the sensor's default noise, one
missed and one false detection; the time of :meth:`ConstellationMatcher.match` per scan (the
target of docs/reflectors.md: 10 ms), the share of scans whose fix is the truth (within 0.1 m,
1°), wrong and ambiguous.
"""

from __future__ import annotations

import math
import time

import numpy as np

from lmplace.localization.reflector import ConstellationMatcher

TITLE = "reflector global fix (50 visible of 500 reflectors)"


def _scan(xy, pose, rng, n_visible=50, sigma_r=0.02, sigma_b_deg=0.1):
    sigma_b = math.radians(sigma_b_deg)
    d = xy - pose[:2]
    near = np.argsort(np.hypot(d[:, 0], d[:, 1]))[:n_visible]
    r = np.hypot(*d[near].T) + rng.normal(0, sigma_r, len(near))
    b = np.arctan2(d[near, 1], d[near, 0]) - pose[2] + rng.normal(0, sigma_b, len(near))
    keep = np.ones(len(near), bool)
    keep[rng.integers(len(near))] = False  # one missed
    r, b = r[keep], b[keep]
    r = np.append(r, rng.uniform(2, 25))  # one false detection
    b = np.append(b, rng.uniform(-np.pi, np.pi))
    return r, b


def run(quick: bool = False) -> list[dict]:
    rng = np.random.default_rng(0)
    n, visible = 500, 50
    side = math.sqrt(n * math.pi * 30.0 ** 2 / visible / 1.0)
    xy = rng.uniform(0, side, (n, 2))
    start = time.perf_counter()
    matcher = ConstellationMatcher(xy, max_range_m=30.0)
    build_s = time.perf_counter() - start
    scans = 20 if quick else 200
    times, cpu, right, wrong, amb = [], [], 0, 0, 0
    for _ in range(scans):
        pose = np.array([*rng.uniform(0.3 * side, 0.7 * side, 2), rng.uniform(-np.pi, np.pi)])
        r, b = _scan(xy, pose, rng, visible)
        t, c = time.perf_counter(), time.process_time()
        fix = matcher.match(r, b)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        if fix.pose is None:
            amb += 1
        elif (np.hypot(*(fix.pose[:2] - pose[:2])) < 0.1
              and abs(math.remainder(fix.pose[2] - pose[2], 2 * math.pi)) < math.radians(1)):
            right += 1
        else:
            wrong += 1
    t = np.array(times) * 1e3
    return [{"reflectors": n, "visible": visible, "scans": scans,
             "median ms": float(np.median(t)), "p95 ms": float(np.percentile(t, 95)),
             "cpu ms (mean)": float(np.mean(cpu) * 1e3),
             "true fix": right / scans, "wrong fix": wrong / scans, "no fix": amb / scans,
             "build s": build_s,
             "note": "ConstellationMatcher.match per scan (one missed, one false detection): "
                     "wall time and the process's CPU time (the CPU time is what a busy "
                     "machine does not inflate); pure numpy/scipy, nothing to compile"}]


if __name__ == "__main__":
    for row in run():
        print(row)
