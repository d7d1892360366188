"""Tracking on a shared real log with nav2_amcl's OWN filter code, for comparison with lmplace.

Builds ``nav2_amcl_replay`` (this directory; it links nav2_amcl's ``pf/``, ``map/``, laser and
motion-model sources of a navigation2 checkout, ROS not needed) and replays a log through it:
the map as nav2_map_server gives it (trinary: ``occupied_thresh`` / ``free_thresh`` of the map's
YAML, image rows flipped), the odometry as ``odom -> base`` poses chained from the log's
increments, the scans as ``LaserScan`` ranges (no return: ``inf``), the parameters of a nav2
(or ROS 1) amcl file, the initial pose at the first true pose with lmplace's tracking spread
(0.2 m, 0.2 m, 10°). nav2 seeds its generator with ``srand48(seed)`` (its ``random_seed``).

Usage (from the project root)::

    python benchmarks/nav2_reference/replay.py --nav2-source PATH/navigation2 \\
        --params examples/nav2_params.yaml --scans 300 --seeds 20 [--log intel] [--prob]

Prints one line per seed (updates, RMSE over the updates, maximum error, lost: error > 1 m
at an update after the fifth) and the summary. Seeds of one log are filter re-runs of ONE
trajectory, not independent units.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
LOST_M = 1.0
WARMUP = 5
C_SOURCES = ["pf/pf.c", "pf/pf_kdtree.c", "pf/pf_pdf.c", "pf/pf_vector.c", "pf/eig3.c",
             "map/map.c"]
CXX_SOURCES = ["map/map_cspace.cpp", "motion_model/omni_motion_model.cpp",
               "motion_model/differential_motion_model.cpp", "sensors/laser/laser.cpp",
               "sensors/laser/likelihood_field_model.cpp",
               "sensors/laser/likelihood_field_model_prob.cpp"]


def build(nav2_source: Path, out_dir: Path) -> Path:
    """Compile nav2_amcl's filter sources and the replay driver into ``out_dir``."""
    amcl = Path(nav2_source) / "nav2_amcl"
    inc = amcl / "include"
    out_dir.mkdir(parents=True, exist_ok=True)
    stub = out_dir / "stub" / "pluginlib"
    stub.mkdir(parents=True, exist_ok=True)
    # the motion models register themselves with pluginlib; the replay creates them directly
    (stub / "class_list_macros.hpp").write_text("#define PLUGINLIB_EXPORT_CLASS(a, b)\n")
    flags = ["-O2", "-DHAVE_DRAND48", f"-I{inc}", f"-I{out_dir / 'stub'}"]
    objs = []
    for src in C_SOURCES + CXX_SOURCES:
        obj = out_dir / (Path(src).name + ".o")
        cc = ["gcc", "-x", "c"] if src.endswith(".c") else ["g++", "-std=c++17"]
        subprocess.run([*cc, *flags, "-c", str(amcl / "src" / src), "-o", str(obj)], check=True,
                       capture_output=True)
        objs.append(str(obj))
    exe = out_dir / "nav2_amcl_replay"
    subprocess.run(["g++", "-std=c++17", *flags, str(HERE / "nav2_amcl_replay.cpp"), *objs,
                    "-o", str(exe), "-lm"], check=True, capture_output=True)
    return exe


def trinary_grid(map_yaml: Path) -> tuple[np.ndarray, float, float, float]:
    """``(data, resolution, origin_x, origin_y)``: nav2_map_server's trinary OccupancyGrid data
    (0 free, 100 occupied, -1 unknown; row 0 at the bottom) of a ROS map YAML."""
    import yaml
    from PIL import Image

    meta = yaml.safe_load(Path(map_yaml).read_text())
    img = np.asarray(Image.open(Path(map_yaml).parent / meta["image"]).convert("L"), float)
    occ = img / 255.0 if meta.get("negate", 0) else (255.0 - img) / 255.0
    data = np.full(occ.shape, -1, dtype=np.int64)
    data[occ > float(meta["occupied_thresh"])] = 100
    data[occ < float(meta["free_thresh"])] = 0
    ox, oy, oyaw = (float(v) for v in meta["origin"])
    if oyaw != 0.0:
        raise SystemExit("nav2's amcl ignores the map origin's yaw: use a map with yaw 0")
    return data[::-1], float(meta["resolution"]), ox, oy


def odom_chain(log) -> np.ndarray:
    """``odom -> base`` poses ``(T, 3)``: the increments chained from the first scan's odometry
    pose (the frame lmplace's nav2 update rule uses)."""
    from lmplace.localization.motion import compose_pose

    out = np.zeros((len(log.odometry), 3))
    out[0] = log.odom_poses[0]
    out[0, 2] -= float(getattr(log, "odom_yaw_rad", 0.0))
    for k in range(1, len(out)):
        out[k] = compose_pose(out[k - 1], log.odometry[k])
    return out


def nav2_numbers(params_path: Path, prob: bool) -> dict:
    from lmplace.localization.amcl import read_amcl_params

    p = read_amcl_params(params_path)
    f, s = p.filter_options(), p.sensor_options()
    d, a_deg = p.update_thresholds()
    kld = f["kld"]
    return dict(alphas=(*f["alphas"], f.get("alpha5", 0.2)), z_hit=f["z_hit"],
                z_rand=f["z_rand"], sigma=s["sigma_range_m"], max_dist=s["max_dist_m"],
                max_beams=f["max_beams"], min_p=kld["min_particles"], max_p=kld["max_particles"],
                pf_err=kld["pf_err"], pf_z=kld["pf_z"], d=d, a=math.radians(a_deg),
                resample_interval=f["resample_interval"],
                rs=f["recovery_alpha_slow"], rf=f["recovery_alpha_fast"],
                laser=1 if (prob or f["combination"] == "amcl-prob") else 0,
                robot=1 if f["motion_model"].endswith("omni") else 0,
                max_range=s.get("max_range_m", math.inf))


def write_input(path: Path, map_yaml: Path, log, nums: dict, init_std=(0.2, 0.2, 0.175)) -> None:
    data, res, ox, oy = trinary_grid(map_yaml)
    rows, cols = data.shape
    odom = odom_chain(log)
    r = np.asarray(log.ranges, dtype=np.float64)
    b = np.asarray(log.bearings_rad, dtype=np.float64)
    finite = r[np.isfinite(r)]
    # the scan's range_max: the log's no-return reading (inf here); nav2 takes
    # min(range_max, laser_max_range) when laser_max_range > 0
    # the scan's range_max: the log's no-return reading, or (none) just above its longest
    # return; nav2 takes min(range_max, laser_max_range) when laser_max_range > 0
    scan_max = (float(log.max_reading_m) if math.isfinite(log.max_reading_m)
                else float(finite.max()) + 0.01)
    rmax = min(scan_max, nums["max_range"]) if nums["max_range"] > 0 else scan_max
    x0 = [float(v) for v in log.poses[0]]
    with open(path, "w") as fh:
        fh.write(f"map {cols} {rows} {res!r} {ox!r} {oy!r}\n")
        fh.write(" ".join(map(str, data.ravel().tolist())) + "\n")
        a = nums["alphas"]
        fh.write("params " + " ".join(repr(float(v)) for v in a) +
                 f" {nums['z_hit']!r} {nums['z_rand']!r} {nums['sigma']!r} {nums['max_dist']!r}"
                 f" {nums['max_beams']} {nums['min_p']} {nums['max_p']} {nums['pf_err']!r}"
                 f" {nums['pf_z']!r} {nums['d']!r} {nums['a']!r} {nums['resample_interval']}"
                 f" {nums['rs']!r} {nums['rf']!r} {nums['laser']} {nums['robot']}\n")
        fh.write(f"init {x0[0]!r} {x0[1]!r} {x0[2]!r} {init_std[0] ** 2!r} {init_std[1] ** 2!r}"
                 f" {init_std[2] ** 2!r}\n")
        inc = float(b[1] - b[0])
        fh.write(f"laser {len(b)} {float(b[0])!r} {inc!r} {rmax!r} 0.0 0.0 0.0\n")
        fh.write(f"scans {len(r)}\n")
        for k in range(len(r)):
            fh.write(" ".join(repr(float(v)) for v in odom[k]) + " " +
                     " ".join("inf" if not np.isfinite(v) else repr(float(v)) for v in r[k]) +
                     "\n")


def score(output: str, truth: np.ndarray) -> dict:
    rows = np.array([[float(v) for v in line.split()] for line in output.strip().splitlines()])
    upd = rows[:, 1] == 1
    est = rows[upd, 2:5]
    tr = truth[upd]
    err = np.hypot(est[:, 0] - tr[:, 0], est[:, 1] - tr[:, 1])
    return dict(updates=int(upd.sum()), rmse_m=float(np.sqrt(np.mean(err ** 2))),
                max_error_m=float(err.max()), lost=int(bool(np.any(err[WARMUP:] > LOST_M))),
                error_m=err, samples=rows[upd, 5])


def load_log(name: str, scans: str | None, map_yaml: Path | None = None,
             restore_sign: bool = False):
    """The log (in its map's frame), sliced, optionally with its odometry's sign restored
    from the truth (``lmplace.maps.carmen.odometry_sign_from_truth``), and its map."""
    from lmplace.maps.carmen import MapTransform, odometry_sign_from_truth, read_carmen_log

    data = ROOT.parent / "shared" / "data"
    logs = {"intel": (data / "logs" / "intel-corrected.log.gz",
                      data / "maps" / "intel" / "intel_res0.05.yaml", (10.86, 23.16, -2.9)),
            "freiburg": (data / "logs" / "freiburg-079-corrected.log.gz", None, None),
            "corridor": (data / "logs" / "infinite-corridor-corrected.log.gz", None, None)}
    path, default_map, tf = logs[name]
    if map_yaml is None and default_map is None:
        raise SystemExit(f"--map is needed for {name} (lmplace maps from-log ... --out DIR)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = read_carmen_log(path)
    if tf:
        log = log.transformed(MapTransform(*tf))
    if scans:
        start, _, stop = scans.rpartition(":")
        log = log.slice(int(start or 0), int(stop))
    if restore_sign:
        log = odometry_sign_from_truth(log)
    return log, map_yaml or default_map


def lmplace_runs(log, map_yaml: Path, seeds: int, which: str = "nav2"):
    """The same log through lmplace (``benchmarks/nav2_tracking.py``'s configuration ``which``:
    ``nav2`` = ``--amcl-params examples/nav2_params.yaml``, ``paper`` = the default preset),
    scored as :func:`score` scores nav2's runs (error at every integrated scan)."""
    import sys

    sys.path.insert(0, str(HERE.parent))
    from nav2_tracking import configs

    from lmplace.localization.trials import log_sensor_options, log_trial
    from lmplace.maps import load_map
    from lmplace.registry import get_registry

    m = load_map(map_yaml)
    (cfg, opts, sensor_opts, n_particles, upd), = configs(2000, (which,))
    so = dict(range_noise_m=0.05, false_negative_rate=0.05, false_positive_rate=0.01,
              **sensor_opts)
    max_range = so.pop("max_range_m", 10.0)
    fov = math.degrees(float(log.bearings_rad[-1] - log.bearings_rad[0]))
    sensor = get_registry().create("sensor", "likelihood-field", **log_sensor_options(
        so, log.ranges.shape[1], fov, max_range))
    for seed in range(seeds):
        tr = log_trial(m, sensor, log, seed=seed, particles=n_particles, options=opts, **upd)
        err = tr.error_m
        yield dict(updates=len(tr), rmse_m=tr.rmse_m, max_error_m=tr.max_error_m,
                   lost=int(bool(np.any(err[WARMUP:] > LOST_M))), error_m=err)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nav2-source", type=Path, default=None,
                    help="a navigation2 checkout (needed unless --lmplace)")
    ap.add_argument("--params", type=Path, default=ROOT / "examples" / "nav2_params.yaml")
    ap.add_argument("--log", default="intel")
    ap.add_argument("--map", type=Path, default=None, help="map YAML (default: the log's)")
    ap.add_argument("--scans", default="300")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--prob", action="store_true", help="laser_model_type likelihood_field_prob")
    ap.add_argument("--simulate", default=None, help="'sparse': scans simulated at the log's "
                    "poses; a step in metres (e.g. 0.2): at poses interpolated to that step "
                    "(and 0.15 rad)")
    ap.add_argument("--lmplace", choices=("nav2", "paper"), default=None,
                    help="run lmplace instead (nav2: --amcl-params PARAMS; paper: the default "
                    "preset) on the same log")
    ap.add_argument("--restore-sign", action="store_true",
                    help="the odometry's sign restored from the truth (Freiburg 079)")
    ap.add_argument("--build-dir", type=Path, default=Path(tempfile.gettempdir()) / "nav2-replay")
    args = ap.parse_args()
    if args.lmplace is None:
        exe = build(args.nav2_source, args.build_dir)
    log, map_yaml = load_log(args.log, args.scans, args.map, args.restore_sign)
    nums = nav2_numbers(args.params, args.prob)
    tag = f"{args.log}-{args.scans.replace(':', '-')}" + ("-sign" if args.restore_sign else "")
    if args.simulate:
        step = None if args.simulate == "sparse" else float(args.simulate)
        log = simulated_log(log, map_yaml, step, 0.15)
        tag += f"-sim-{args.simulate}"
        print(f"simulated: {len(log.poses)} scans", flush=True)
    inp = args.build_dir / f"{tag}.txt"
    if args.lmplace is None:
        args.build_dir.mkdir(parents=True, exist_ok=True)
        write_input(inp, map_yaml, log, nums)
    results = []
    runs = lmplace_runs(log, map_yaml, args.seeds, args.lmplace) if args.lmplace else None
    for seed in range(args.seeds):
        if runs is not None:
            s = next(runs)
        else:
            out = subprocess.run([str(exe), str(inp), str(seed)], check=True,
                                 capture_output=True, text=True).stdout
            s = score(out, np.asarray(log.poses))
        results.append(s)
        print(f"seed={seed} updates={s['updates']} rmse_m={s['rmse_m']:.4f} "
              f"max_error_m={s['max_error_m']:.3f} lost={s['lost']}", flush=True)
    ok = [s["rmse_m"] for s in results if not s["lost"]]
    print(f"lost {sum(s['lost'] for s in results)} of {len(results)}; RMSE of the runs not lost "
          + (f"median {np.median(ok):.3f} m ({min(ok):.3f}-{max(ok):.3f})" if ok else "-")
          + f"; RMSE of all runs median {np.median([s['rmse_m'] for s in results]):.3f} m")



def rel_pose(a, b) -> np.ndarray:
    """``b`` in the frame of ``a``."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy,
                     (b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi])


def simulated_log(log, map_yaml: Path, step_m: float | None, step_rad: float, seed: int = 0):
    """The log's true path with scans simulated at its poses (``step_m`` None) or at poses
    interpolated so that no step exceeds ``step_m`` / ``step_rad``. The odometry carries the
    log's own error: each recorded increment's error (odometry ⊖ truth) is spread evenly over
    the interpolated sub-steps, so the chained odometry at the recorded scans is the log's."""
    from lmplace.maps import load_map
    from lmplace.maps.carmen import CarmenLog
    from lmplace.registry import get_registry

    m = load_map(map_yaml)
    b = np.asarray(log.bearings_rad)
    sensor = get_registry().create("sensor", "likelihood-field", n_beams=len(b),
                                   fov_deg=math.degrees(b[-1] - b[0]), max_range_m=30.0,
                                   range_noise_m=0.03)
    rng = np.random.default_rng(seed)
    P = np.asarray(log.poses)
    poses, odo = [P[0]], [np.zeros(3)]
    for k in range(1, len(P)):
        true_inc = rel_pose(P[k - 1], P[k])
        err = np.asarray(log.odometry[k]) - true_inc
        n = 1 if step_m is None else max(1, math.ceil(math.hypot(*true_inc[:2]) / step_m),
                                         math.ceil(abs(true_inc[2]) / step_rad))
        prev = P[k - 1]
        for j in range(1, n + 1):
            f = j / n
            q = np.array([P[k - 1][0] + f * (P[k][0] - P[k - 1][0]),
                          P[k - 1][1] + f * (P[k][1] - P[k - 1][1]),
                          P[k - 1][2] + f * true_inc[2]])
            odo.append(rel_pose(prev, q) + err / n)
            poses.append(q)
            prev = q
    poses = np.asarray(poses)
    poses[:, 2] = (poses[:, 2] + math.pi) % (2 * math.pi) - math.pi
    ranges = np.array([sensor.simulate(m, np.zeros(0, np.int64), q, rng).ranges for q in poses])
    n = len(poses)
    return CarmenLog(ranges=ranges, bearings_rad=b, poses=poses, odometry=np.asarray(odo),
                     odom_poses=poses.copy(), timestamps=np.arange(n, dtype=float),
                     max_reading_m=math.inf, line_numbers=np.arange(n), skipped=0,
                     source=f"simulated from {log.source}")


if __name__ == "__main__":
    main()
