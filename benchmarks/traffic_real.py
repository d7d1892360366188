"""Traffic-weighted vs unweighted layouts on real logs (docs/results.md, "Traffic weights").

    .venv/bin/python benchmarks/traffic_real.py --out /tmp/traffic-real [--quick]

Per log (Intel, Freiburg 079 in ``../shared/data/logs``): the map is built from the log's
corrected poses (as ``lmplace maps from-log`` and the paper-real study do, 0.1 m, readings up to
40 m), greedy (avg-u) places the same number of landmarks with and without traffic weights
from the log's poses (:func:`lmplace.placement.traffic.pose_traffic_weights`), and for each
layout (and none):

- landmark detections along the route: the log's real beams that end within 0.4 m of a placed
  landmark (:func:`lmplace.study.real.detect_landmarks` without false negatives/positives),
  per scan;
- position tracking over the whole log and global localization from uniform particles at the
  start of 5 parts of it, on the real scans with simulated detections
  (:func:`lmplace.study.real.run_log_trial`, the study's trial code); every layout uses the same
  trial seeds, so the runs are paired by (part, run).

Not a ``make bench`` section (no ``bench_`` prefix): it takes minutes. The weights come from the
same log the trials replay, as they would after recording a building's traffic and then
placing.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "logs"
LOGS = {"intel": "intel-corrected.log.gz", "freiburg-079": "freiburg-079-corrected.log.gz"}


def build_map(log, out: Path) -> Path:
    from lmplace.maps.carmen import build_map_from_log
    from lmplace.maps.ros import write_ros_map

    path = out / "map.yaml"
    if not path.exists():
        with np.errstate(over="ignore"):
            grid = build_map_from_log(log, 0.1, max_range_m=40.0)
        write_ros_map(grid, path)
    return path


def detections(log, lm_xy: np.ndarray, max_range_m: float) -> np.ndarray:
    """Landmark beams per scan (true detections, no false negatives/positives)."""
    from lmplace.study.real import detect_landmarks

    rng = np.random.default_rng(0)
    return np.array([int(detect_landmarks(log.scan(k), log.poses[k], lm_xy, 0.4, rng,
                                          max_range_m=max_range_m).landmark.sum())
                     for k in range(len(log))])


def trials(name, log_path, map_path, site_ids, *, mode, parts, runs, particles, steps):
    from lmplace.study.real import LOG_PRESETS, LogTrialTask, run_log_trial

    rows = []
    for part in range(parts if mode == "global" else 1):
        for run in range(runs):
            task = LogTrialTask(
                key=f"{name}/{mode}/p{part}/r{run}", environment=name, env_index=0,
                log_path=str(log_path), map_path=str(map_path), resolution_m=0.5,
                sensor="likelihood-field", sensor_options={}, localizer="mcl",
                localizer_options=dict(LOG_PRESETS[mode]), placer="greedy",
                count=len(site_ids), site_ids=tuple(int(s) for s in site_ids), mode=mode,
                source="real", part=part, run=run, seed=2011, particles=particles,
                steps=steps if mode == "global" else None, radius_m=1.5,
                landmark_radius_m=0.4, max_range_m=10.0, update_min_m=0.5,
                update_min_deg=30.0, parts=parts)
            rows += run_log_trial(task)["rows"]
    return rows


def run(out: Path, quick: bool) -> dict:
    from lmplace.maps import load_map
    from lmplace.placement import place
    from lmplace.placement.traffic import pose_traffic_weights
    from lmplace.registry import get_registry
    from lmplace.study.real import log_sensor_options, read_log

    count = 10
    # (tracking particles, tracking runs, global particles, parts, runs per part, steps)
    t_particles, t_runs, g_particles, parts, g_runs, steps = (
        (2000, 2, 2000, 3, 2, 10) if quick else (4000, 4, 10000, 5, 2, 20))
    results = {"settings": {"count": count, "tracking_particles": t_particles,
                            "tracking_runs": t_runs, "global_particles": g_particles,
                            "parts": parts, "runs_per_part": g_runs, "steps": steps}}
    for name, file in LOGS.items():
        log_path = (DATA / file).resolve()
        log = read_log(str(log_path))
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        map_path = build_map(log, folder)
        map_ = load_map(map_path, working_resolution_m=0.5)
        fov = math.degrees(float(log.bearings_rad[-1] - log.bearings_rad[0]))
        sensor = get_registry().create("sensor", "likelihood-field", **log_sensor_options(
            {}, log.n_beams, fov, 10.0))
        layouts = {"none": ()}
        for label, weights in (("greedy", None),
                               ("greedy+traffic",
                                lambda states, poses=log.poses: pose_traffic_weights(states,
                                                                                     poses))):
            start = time.perf_counter()
            result = place(map_, placer="greedy", sensor=sensor, weights=weights,
                           placer_options={"count": count})
            layouts[label] = tuple(int(s) for s in result.selected_ids)
            print(f"{name} {label}: {len(layouts[label])} landmarks, "
                  f"{time.perf_counter() - start:.1f} s", flush=True)
        sites = map_.candidates()
        lookup = {int(s): i for i, s in enumerate(sites.ids)}
        env = {"scans": len(log), "layouts": {}}
        for label, ids in layouts.items():
            lm_xy = sites.positions[[lookup[s] for s in ids]].reshape(-1, 2)
            det = detections(log, lm_xy, 10.0)
            start = time.perf_counter()
            track = trials(name, log_path, map_path, ids, mode="tracking", parts=1,
                           runs=t_runs, particles=t_particles, steps=steps)
            glob = trials(name, log_path, map_path, ids, mode="global", parts=parts,
                          runs=g_runs, particles=g_particles, steps=steps)
            err = np.array([r["error_m"] for r in track])
            per_run = [np.sqrt(np.mean([r["error_m"] ** 2 for r in track if r["run"] == k]))
                       for k in range(t_runs)]
            final = {s: float(np.mean([r["fraction_within"] for r in glob if r["step"] == s]))
                     for s in sorted({1, 5, 10, steps})}
            env["layouts"][label] = {
                "site_ids": list(ids),
                "detections_per_scan": float(det.mean()),
                "scans_with_a_detection": float((det > 0).mean()),
                "scans_with_3_detections": float((det >= 3).mean()),
                "tracking_rmse_m": float(np.mean(per_run)),
                "tracking_rmse_runs_m": [float(v) for v in per_run],
                "tracking_share_over_1m": float((err > 1.0).mean()),
                "tracking_landmark_beams": float(np.mean([r["landmark_beams"] for r in track])),
                "tracking_max_error_m": [float(max(r["error_m"] for r in track if r["run"] == k))
                                         for k in range(t_runs)],
                "global_fraction_within_1.5m": final,
                "global_pairs": [[r["part"], r["run"], r["step"], r["fraction_within"]]
                                 for r in glob],
                "seconds": time.perf_counter() - start,
            }
            print(f"{name} {label}: {det.mean():.2f} detections/scan, "
                  f"{100 * (det > 0).mean():.1f} % of scans, tracking RMSE "
                  f"{np.mean(per_run):.3f} m, global fraction@{steps} {final[steps]:.3f}",
                  flush=True)
        results[name] = env
    (out / "traffic_real.json").write_text(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    run(args.out, args.quick)
