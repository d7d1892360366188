"""Tracking on the shared real logs with nav2's stock AMCL parameters, against the default preset.

For each configuration (log, filter settings, landmarks, odometry as shipped or with its sign
restored from the truth) the script runs ``--seeds`` tracking trials
(:func:`lmplace.localization.trials.log_trial`, the trial of ``lmplace localize --log``) and
reports the share of runs lost (mean-pose error above 1 m at any update after the first 5) and
the RMSE (median and range over the runs that were not lost). Seeds of one log share its path,
odometry and scans: they are filter re-runs of ONE trajectory, not independent trajectories.

Every finished run is appended to ``OUT/runs.csv`` at once (a killed run keeps them; a rerun
skips the rows already there); ``OUT/summary.md`` is the table.

Usage (from the project root; the maps of Freiburg 079 and the Infinite Corridor are built with
``lmplace maps from-log LOG --resolution 0.05 --out DIR``)::

    python benchmarks/nav2_tracking.py --out runs/nav2-tracking --seeds 20 \\
        [--log intel] [--log freiburg --freiburg-map DIR/map.yaml] [--scans 800:1400] \\
        [--landmarks intel=layout/landmarks.yaml]
"""

from __future__ import annotations

import argparse
import csv
import math
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
NAV2_PARAMS = ROOT / "examples" / "nav2_params.yaml"
ROS1_PARAMS = ROOT / "examples" / "amcl_ros1_params.yaml"
LOST_M = 1.0
WARMUP = 5

LOGS = {
    "intel": dict(log=DATA / "logs" / "intel-corrected.log.gz",
                  map=DATA / "maps" / "intel" / "intel_res0.05.yaml",
                  transform=(10.86, 23.16, -2.9)),
    "freiburg": dict(log=DATA / "logs" / "freiburg-079-corrected.log.gz", map=None,
                     transform=None),
    "corridor": dict(log=DATA / "logs" / "infinite-corridor-corrected.log.gz", map=None,
                     transform=None),
}
FIELDS = ["log", "config", "landmarks", "odometry", "seed", "particles", "updates", "rmse_m",
          "max_error_m", "lost", "seconds"]


def configs(particles: int, which=("paper", "nav2")):
    """(name, filter options, sensor options, particles, update rule and thresholds)."""
    from lmplace.localization.amcl import read_amcl_params
    from lmplace.localization.presets import preset_options

    p = read_amcl_params(NAV2_PARAMS)
    d, a = p.update_thresholds()
    if "paper" in which:
        yield ("default preset (paper)", preset_options("paper", "tracking"), {}, particles,
               dict(update_min_m=0.5, update_min_deg=30.0))
    if "nav2" in which:
        yield ("stock nav2 params", p.filter_options(), p.sensor_options(), p.max_particles,
               dict(update_min_m=d, update_min_deg=a))
    if "ros1" in which:  # ROS 1 amcl's defaults (odom_model_type diff, 30 beams, 100-5000)
        r = read_amcl_params(ROS1_PARAMS)
        rd, ra = r.update_thresholds()
        yield ("ROS 1 amcl defaults", r.filter_options(), r.sensor_options(), r.max_particles,
               dict(update_min_m=rd, update_min_deg=ra))
    if "ros1-corrected" in which:  # the same file with odom_model_type: diff-corrected
        r = read_amcl_params(ROS1_PARAMS)
        rd, ra = r.update_thresholds()
        yield ("ROS 1 amcl defaults, diff-corrected",
               {**r.filter_options(), "motion_model": "nav2-differential"}, r.sensor_options(),
               r.max_particles, dict(update_min_m=rd, update_min_deg=ra))
    if "ros1-prob" in which:  # the same file with laser_model_type: likelihood_field_prob
        r = read_amcl_params(ROS1_PARAMS)
        rd, ra = r.update_thresholds()
        yield ("ROS 1 amcl defaults, likelihood_field_prob",
               {**r.filter_options(), "combination": "amcl-prob", "beam_rule": "nav2-prob"},
               r.sensor_options(), r.max_particles, dict(update_min_m=rd, update_min_deg=ra))
    if "nav2-prob" in which:  # the same file with laser_model_type: likelihood_field_prob
        prob = {**p.filter_options(), "combination": "amcl-prob", "beam_rule": "nav2-prob"}
        yield ("stock nav2 params, likelihood_field_prob", prob, p.sensor_options(),
               p.max_particles, dict(update_min_m=d, update_min_deg=a))


def run(args) -> None:
    from lmplace.localization.trials import log_sensor_options, log_trial
    from lmplace.maps import load_map
    from lmplace.maps.carmen import MapTransform, read_carmen_log
    from lmplace.maps.logs import odometry_sign_from_truth
    from lmplace.placement.landmarks import read_landmarks
    from lmplace.registry import get_registry

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs_csv = out / "runs.csv"
    done = set()
    if runs_csv.is_file():
        with open(runs_csv, newline="") as fh:
            done = {(r["log"], r["config"], r["landmarks"], r["odometry"], r["seed"])
                    for r in csv.DictReader(fh)}
    else:
        with open(runs_csv, "w", newline="") as fh:
            csv.DictWriter(fh, FIELDS).writeheader()
    maps = {"freiburg": args.freiburg_map, "corridor": args.corridor_map}
    layouts = dict(item.split("=", 1) for item in args.landmarks)
    for name in args.log:
        spec = LOGS[name]
        map_path = spec["map"] or maps[name]
        if map_path is None:
            raise SystemExit(f"--{name}-map is needed (lmplace maps from-log ...)")
        m = load_map(map_path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the odometry check is reported by check-log
            log = read_carmen_log(spec["log"])
        if spec["transform"]:
            log = log.transformed(MapTransform(*spec["transform"]))
        if args.scans:
            start, _, stop = args.scans.rpartition(":")
            log = log.slice(int(start or 0), int(stop))
        variants = [] if name in args.only_restored else [("as shipped", log)]
        if name in args.restore_sign or name in args.only_restored:
            variants.append(("sign from truth", odometry_sign_from_truth(log)))
        lm_sets = [("none", ())]
        if name in layouts:
            lm_sets.append(("greedy", tuple(int(i) for i in read_landmarks(layouts[name], m))))
        fov = math.degrees(float(log.bearings_rad[-1] - log.bearings_rad[0]))
        for odo_name, lg in variants:
            for cfg, opts, sensor_opts, n_particles, upd in configs(args.particles,
                                                                    args.config):
                so = dict(range_noise_m=0.05, false_negative_rate=0.05,
                          false_positive_rate=0.01, **sensor_opts)
                # the default preset's range limit is the sensor's 10 m; nav2's is
                # laser_max_range (100 m: every return of these logs); ROS 1's -1 is the
                # scan's own maximum (a CARMEN log has none: its longest finite return)
                default_range = 10.0
                if cfg.startswith("ROS 1"):
                    r = np.asarray(lg.ranges, dtype=np.float64)
                    default_range = float(np.max(r[np.isfinite(r)]))
                max_range = so.pop("max_range_m", default_range)
                sensor = get_registry().create("sensor", "likelihood-field", **log_sensor_options(
                    so, log.n_beams, fov, max_range))
                for lm_name, ids in lm_sets:
                    for seed in range(args.seeds):
                        key = (name, cfg, lm_name, odo_name, str(seed))
                        if key in done:
                            continue
                        t0 = time.perf_counter()
                        tr = log_trial(m, sensor, lg, landmark_ids=ids, seed=seed,
                                       particles=n_particles, options=opts, **upd)
                        err = tr.error_m
                        row = dict(zip(FIELDS, [name, cfg, lm_name, odo_name, seed,
                                                n_particles, len(tr), f"{tr.rmse_m:.4f}",
                                                f"{tr.max_error_m:.3f}",
                                                int(bool(np.any(err[WARMUP:] > LOST_M))),
                                                f"{time.perf_counter() - t0:.1f}"], strict=True))
                        with open(runs_csv, "a", newline="") as fh:
                            csv.DictWriter(fh, FIELDS).writerow(row)
                        print(", ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    summarize(runs_csv, out / "summary.md")


def summarize(runs_csv: Path, out: Path) -> None:
    with open(runs_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["log"], r["odometry"], r["config"], r["landmarks"]), []).append(r)
    lines = ["| log | odometry | filter | landmarks | runs | lost | RMSE of the runs not lost "
             "(median, min-max) | RMSE of all runs (median) | updates |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (log, odo, cfg, lm), rs in groups.items():
        lost = sum(int(r["lost"]) for r in rs)
        ok = np.array([float(r["rmse_m"]) for r in rs if r["lost"] == "0"])
        rmse = (f"{np.median(ok):.3f} m ({ok.min():.3f}-{ok.max():.3f})" if len(ok)
                else "-")
        every = np.median([float(r["rmse_m"]) for r in rs])
        lines.append(f"| {log} | {odo} | {cfg} | {lm} | {len(rs)} | {lost} of {len(rs)} | "
                     f"{rmse} | {every:.3f} m | {rs[0]['updates']} |")
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--particles", type=int, default=2000,
                    help="particles of the default preset (nav2: its KLD 500-2000)")
    ap.add_argument("--scans", default=None, help="only scans START:STOP of the log (or the "
                    "first STOP)")
    ap.add_argument("--log", action="append", choices=sorted(LOGS), default=None)
    ap.add_argument("--freiburg-map", default=None)
    ap.add_argument("--corridor-map", default=None)
    ap.add_argument("--restore-sign", action="append", default=[],
                    help="also run LOG with --odometry-sign-from-truth's correction")
    ap.add_argument("--only-restored", action="append", default=[],
                    help="run LOG with the sign restored only (not as shipped)")
    ap.add_argument("--landmarks", action="append", default=[], help="LOG=landmarks.yaml")
    ap.add_argument("--config", action="append", choices=("paper", "nav2", "nav2-prob", "ros1",
                                              "ros1-corrected", "ros1-prob"),
                    default=None, help="filter settings to run (default: paper and nav2)")
    ap.add_argument("--summary-only", action="store_true")
    args = ap.parse_args()
    if args.summary_only:
        summarize(Path(args.out) / "runs.csv", Path(args.out) / "summary.md")
        return
    args.log = args.log or ["intel"]
    args.config = args.config or ["paper", "nav2"]
    run(args)


if __name__ == "__main__":
    main()
