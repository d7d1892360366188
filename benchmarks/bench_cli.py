"""The command line: start-up, numba's cache, and the outputs on a 20,000-state floor.

* start-up: ``lmplace --version`` and ``-h`` (and three commands' ``-h``) in fresh processes,
  best and median of several runs, with ``python -c pass`` and ``import typer`` for scale
  (targets: under 0.3 s); ``-h`` as a user sees it from the second time (drawn from the
  cached list of commands, lmplace.cli._listing) and without the list (the whole app every
  time); the heavy libraries each one imported (none expected); and the parts of ``-h`` and
  ``place -h`` (Typer, its help renderer, the app, the page).
* numba cache: a tiny ``lmplace uniqueness``, ``place`` and ``localize`` run twice in fresh
  processes against an empty ``NUMBA_CACHE_DIR``; the kernels compiled by each run (the second
  must compile nothing: every kernel has ``cache=True``).
* outputs: ``uniqueness.csv``, ``uniqueness.png`` (235 numbered landmarks) and the two-panel
  ``placement.png`` on ``office-tiled-4`` at 0.5 m x 4 headings (18,256 states) and, with the
  shared data, on the Intel 2 x 2 wings (19,020 states; the values are random: drawing and
  writing do not depend on them), in this process after matplotlib's import (reported on
  its own).
* the whole ``lmplace -q uniqueness`` command on that floor and, with the shared data, on the
  real-building-sized Intel 2 x 2 wings of bench_scale (19,020 states; target 3 s wall), split
  into start-up (imports and the app), map, problem, engine, ``uniqueness.csv`` and
  ``uniqueness.png``.

``python benchmarks/run.py --only cli`` (``--quick``: fewer repetitions, no whole command).
The machine may be shared: compare rows of one run, and prefer the best of the repetitions;
``cpu_s`` (user + system of the process) is what a busy machine inflates least.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TITLE = "CLI: start-up, numba cache, outputs on a 20k-state floor"

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "matplotlib", "scipy", "dask", "distributed", "rosbags", "open3d", "numpy")
#: What ``--version`` answers without (the help needs them).
UI = ("typer", "rich", "pluggy", "pydantic")

MODULES_PROBE = """
import contextlib, io, json, sys
from lmplace.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    main(json.loads(sys.argv[1]))
print(json.dumps(sorted({m.partition(".")[0] for m in sys.modules})))
"""

COMPILE_PROBE = """
import contextlib, io, json, sys
from numba.core import event
from lmplace.cli import main
with event.install_recorder("numba:compile") as rec:
    for args in json.loads(sys.argv[1]):
        with contextlib.redirect_stdout(io.StringIO()):
            status = main(args)
        assert status == 0, (args, status)
funcs = [e.data["dispatcher"].py_func for _, e in rec.buffer if e.is_start]
names = sorted({f"{f.__module__}.{f.__name__}" for f in funcs})
print(json.dumps(names))
"""


def _env(**extra) -> dict:
    path = os.pathsep.join([str(ROOT), str(ROOT / "plugins" / "lmplace-open3d"),
                            str(ROOT / "plugins" / "lmplace-example"),
                            os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, **extra}


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _wall(argv: list[str], repeat: int, env: dict | None = None
          ) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds (user + system) of ``repeat`` runs of ``argv``."""
    times, cpu = [], []
    for _ in range(repeat):
        c, t = _children_cpu_s(), time.perf_counter()
        subprocess.run(argv, env=env or _env(), stdout=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - t)
        cpu.append(_children_cpu_s() - c)
    return times, cpu


#: What ``lmplace -h`` / ``lmplace place -h`` spend, in this process (CPU seconds): Typer's
#: import, its help renderer (``typer.rich_utils``, without ``rich.markdown`` and
#: ``rich.traceback``: lmplace.cli._help), the app (the command modules; for ``-h`` the
#: plugins' entry points too) and drawing the page; prints one JSON object.
HELP_PHASES_PROBE = """
import contextlib, io, json, sys, time
args = json.loads(sys.argv[1])
c = time.process_time()
parts = {}
def lap(label):
    global c
    now = time.process_time()
    parts[label] = now - c
    c = now
import typer, typer.main
lap("import typer")
from lmplace.cli._help import load_rich_utils
load_rich_utils()
lap("typer.rich_utils")
import lmplace.cli as cli
cli._app_for(args)
lap("the app (-h: the cached list; place -h: its module)")
with contextlib.redirect_stdout(io.StringIO()):
    assert cli.main(args) == 0
lap("the page (click command, parse, draw)")
parts["process (with the interpreter)"] = time.process_time()
print(json.dumps(parts))
"""


def _help_phases(repeat: int) -> list[dict]:
    """The parts of ``lmplace -h`` and ``lmplace place -h`` (best run of ``repeat``, by CPU),
    bytecode and the root page's list of commands cached."""
    cache = tempfile.TemporaryDirectory()
    env = {k: v for k, v in _env(PYTHONPYCACHEPREFIX=cache.name,
                                 LMPLACE_CACHE_DIR=os.path.join(cache.name, "lmplace")).items()
           if k != "PYTHONDONTWRITEBYTECODE"}
    rows = []
    for args in (["-h"], ["place", "-h"]):
        argv = [sys.executable, "-c", HELP_PHASES_PROBE, json.dumps(args)]
        runs = [json.loads(subprocess.run(argv, env=env, capture_output=True, text=True,
                                          check=True).stdout.strip().splitlines()[-1])
                for _ in range(repeat + 1)][1:]  # the first writes the bytecode
        best = min(runs, key=lambda r: r["process (with the interpreter)"])
        for part, cpu in best.items():
            rows.append({"what": f"  lmplace {' '.join(args)}: {part}", "best_s": "",
                         "median_s": "", "cpu_s": cpu, "runs": repeat,
                         "detail": "CPU seconds, in-process timers, best run"})
    cache.cleanup()
    return rows


def _start_up(repeat: int) -> list[dict]:
    py = sys.executable
    cases = [("python -c pass", [py, "-c", "pass"], None),
             ("import typer", [py, "-c", "import typer"], None),
             ("lmplace --version", [py, "-m", "lmplace", "--version"], ["--version"]),
             ("lmplace -h", [py, "-m", "lmplace", "-h"], ["-h"]),
             ("lmplace uniqueness -h", [py, "-m", "lmplace", "uniqueness", "-h"],
              ["uniqueness", "-h"]),
             ("lmplace place -h", [py, "-m", "lmplace", "place", "-h"], ["place", "-h"]),
             ("lmplace maps -h", [py, "-m", "lmplace", "maps", "-h"], ["maps", "-h"])]
    # as installed: bytecode cached (in a temporary prefix, even under PYTHONDONTWRITEBYTECODE),
    # and the root page's list of commands cached in a temporary folder (lmplace.cli._listing;
    # the row "no cached list" draws the root page from the whole app every time)
    cache = tempfile.TemporaryDirectory()
    env = {k: v for k, v in _env(PYTHONPYCACHEPREFIX=cache.name,
                                 LMPLACE_CACHE_DIR=os.path.join(cache.name, "lmplace")).items()
           if k != "PYTHONDONTWRITEBYTECODE"}
    cases.insert(4, ("lmplace -h (no cached list)", [py, "-m", "lmplace", "-h"], None))
    rows = []
    for label, argv, args in cases:
        case_env = {**env, "LMPLACE_CACHE_DIR": ""} if "no cached list" in label else env
        _wall(argv, 1, case_env)  # writes the bytecode (and the list of commands)
        times, cpu = _wall(argv, repeat, case_env)
        heavy = ""
        if args is not None:
            for _ in range(2):  # the second: from the cached list of commands, as a user
                out = subprocess.run([py, "-c", MODULES_PROBE, json.dumps(args)],
                                     env=case_env, capture_output=True, text=True,
                                     check=True).stdout
            loaded = set(json.loads(out.splitlines()[-1]))
            heavy = ", ".join(sorted(set(HEAVY) & loaded)) or "none"
            ui = ", ".join(sorted(set(UI) & loaded)) or "none"
            heavy += f"; typer/rich/pluggy/pydantic: {ui}"
        rows.append({"what": f"start-up: {label}", "best_s": min(times),
                     "median_s": statistics.median(times), "cpu_s": min(cpu), "runs": repeat,
                     "detail": f"heavy imports: {heavy}" if heavy else "",
                     "note": "start-up target: lmplace --version and -h under 0.3 s (bytecode "
                             "cached, as after an install)"})
    cache.cleanup()
    return rows


def _tiny_map(folder: Path) -> Path:
    import numpy as np

    from lmplace.maps.grid import OccupancyGrid
    from lmplace.maps.ros import write_ros_map
    from lmplace.types import Raster

    c = np.zeros((14, 20), np.int8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = 1
    c[5:9, 9:11] = 1
    return write_ros_map(OccupancyGrid(c, Raster(0.0, 0.0, 0.0, 0.25, 14, 20)),
                         folder / "map.yaml")


def _numba_cache() -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        map_yaml = str(_tiny_map(folder))
        small = ["--beams", "13", "--max-range", "4"]
        commands = [
            ["uniqueness", map_yaml, "-o", str(folder / "u"), *small],
            ["place", map_yaml, "--count", "3", "-o", str(folder / "p"), *small],
            ["localize", map_yaml, "-o", str(folder / "l"), "--trajectories", "2", "--steps",
             "3", "--particles", "200", "--beams", "13"],
        ]
        env = _env(NUMBA_CACHE_DIR=str(folder / "numba-cache"))
        rows = []
        for run in ("first (empty cache)", "second"):
            c, t = _children_cpu_s(), time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", COMPILE_PROBE, json.dumps(commands)],
                                  env=env, capture_output=True, text=True)
            if proc.returncode:
                raise RuntimeError(proc.stderr[-2000:])
            names = json.loads(proc.stdout.strip().splitlines()[-1])
            rows.append({"what": f"numba: uniqueness + place + localize, {run} run",
                         "best_s": time.perf_counter() - t, "median_s": "",
                         "cpu_s": _children_cpu_s() - c, "runs": 1,
                         "detail": f"{len(names)} kernels compiled"
                                   + (f" ({', '.join(names)})" if run == "second" and names
                                      else ""),
                         "note": "numba cache: the second run must compile 0 kernels"})
        return rows


def _random_placement(grid):
    """A uniqueness problem of ``grid`` (0.5 m, 4 headings), random U_n values and up to 235
    random landmarks as a placement (drawing and writing do not depend on the values)."""
    from types import SimpleNamespace

    import numpy as np

    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness import build_problem
    from lmplace.uniqueness.result import UniquenessResult

    m = OccupancyGridMap(grid, 0.5)
    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=61, max_range_m=10.0)
    problem = build_problem(m, sensor, n_theta=4)
    rng = np.random.default_rng(0)
    log_un = np.log(rng.uniform(0.01, 1.0, len(problem.states)))
    result = UniquenessResult(log_un - 1.0, log_un, (), "fast", 0.0)
    n_landmarks = min(235, len(problem.candidates))
    ids = problem.candidates.ids[rng.choice(len(problem.candidates), n_landmarks,
                                            replace=False)]
    sites = m.candidates()
    at = {int(i): k for k, i in enumerate(sites.ids)}
    placement_problem = SimpleNamespace(
        uniqueness=problem, map=m, info={},
        positions=lambda s: sites.positions[[at[int(i)] for i in s]].reshape(-1, 2))
    placed = SimpleNamespace(problem=placement_problem, before=result, after=result,
                             placement=SimpleNamespace(existing_ids=(), stop_count=n_landmarks,
                                                       landmark_ids=tuple(ids.tolist()),
                                                       placer="greedy"))
    return problem, result, ids, placed


def _outputs(repeat: int) -> list[dict]:
    floors = [(label, _random_placement(grid)) for label, grid in _floors()]
    t, c = time.perf_counter(), time.process_time()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401

    from lmplace.placement.figures import placement_figure
    from lmplace.uniqueness.figures import plot_uniqueness, write_uniqueness_csv

    import_s, import_cpu = time.perf_counter() - t, time.process_time() - c
    rows = [{"what": "outputs: import matplotlib and the figure modules", "best_s": import_s,
             "median_s": "", "cpu_s": import_cpu, "runs": 1,
             "detail": "once per command that draws"}]
    for floor, (problem, result, ids, placed) in floors:
        size = f"{floor}: M = {len(problem.states):,}, {len(ids)} numbered landmarks"
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            for label, write, args, kwargs in (
                    ("uniqueness.csv", write_uniqueness_csv,
                     (problem, result, out / "uniqueness.csv"), {}),
                    ("uniqueness.png", plot_uniqueness,
                     (problem, result.u_n, out / "uniqueness.png"), {"landmark_ids": ids}),
                    ("placement.png (2 panels)", placement_figure,
                     (placed, out / "placement.png"), {})):
                times, cpu = [], []
                for _ in range(repeat):
                    t, c = time.perf_counter(), time.process_time()
                    write(*args, **kwargs)
                    times.append(time.perf_counter() - t)
                    cpu.append(time.process_time() - c)
                rows.append({"what": f"outputs: {label}, {floor}", "best_s": min(times),
                             "median_s": statistics.median(times), "cpu_s": min(cpu),
                             "runs": repeat, "detail": size,
                             "note": "outputs target: CSV and figures well under 1 s on a "
                                     "20k-state floor"})
    return rows


#: ``lmplace -q uniqueness`` in this process, its parts timed (wall and CPU seconds) by
#: wrapping the library calls the command makes; prints one JSON object.
PHASES_PROBE = """
import json, sys, time
t0, c0 = time.perf_counter(), time.process_time()
import lmplace.cli as cli
# the app main() runs (the uniqueness command alone; older code: the whole app)
getattr(cli, "_app_for", lambda args: cli.get_app())(sys.argv[1:])
import lmplace.maps, lmplace.uniqueness.figures as figures, lmplace.uniqueness.run as urun
parts = {"start-up": [time.perf_counter() - t0, time.process_time() - c0]}
def timed(module, name, label):
    original = getattr(module, name)
    def call(*args, **kwargs):
        t, c = time.perf_counter(), time.process_time()
        try:
            value = original(*args, **kwargs)
        finally:
            parts[label] = [time.perf_counter() - t, time.process_time() - c]
        if label == "problem and engine":
            parts["problem"] = [value.seconds["problem"], None]
            parts["engine"] = [value.seconds["engine"] + value.seconds["evaluate"], None]
        return value
    setattr(module, name, call)
timed(lmplace.maps, "load_map", "map")
timed(urun, "uniqueness_map", "problem and engine")
timed(figures, "write_uniqueness_csv", "uniqueness.csv")
timed(figures, "plot_uniqueness", "uniqueness.png")
assert cli.main(sys.argv[1:]) == 0
parts["whole process"] = [time.perf_counter() - t0, time.process_time()]
print(json.dumps(parts))
"""

#: The parts of the command, in order (``problem`` and ``engine`` are the run's own timers,
#: wall only; what the parts leave out is the plugin options' imports: numpy, numba).
PHASES = ("start-up", "map", "problem", "engine", "problem and engine", "uniqueness.csv",
          "uniqueness.png", "whole process")


def _floors() -> list[tuple[str, object]]:
    """The command's floors: office-tiled-4 (generated) and, when the shared data is there,
    the real-building-sized Intel 2 x 2 wings of bench_scale (19,020 states at 0.5 m x 4)."""
    from lmplace.maps.synthetic import make_environment

    floors = [("office-tiled-4", make_environment("office-tiled-4"))]
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_scale import INTEL, intel_wings

    if INTEL.is_file():
        floors.append(("intel 2x2 wings", intel_wings()))
    return floors


def _uniqueness_command(repeat: int = 2) -> list[dict]:
    """The whole ``lmplace -q uniqueness MAP -o DIR`` (a ROS map YAML, 0.5 m, 4 headings) in
    fresh processes, and its parts in the best run (target on the wings: 3 s wall)."""
    from lmplace.maps.ros import write_ros_map

    rows = []
    for label, grid in _floors():
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            map_yaml = write_ros_map(grid, folder / "map.yaml")
            args = ["-q", "uniqueness", str(map_yaml), "-o", str(folder / "out")]
            argv = [sys.executable, "-c", PHASES_PROBE, *args]
            _wall(argv, 1)  # numba cache and page cache warm
            runs = []
            for _ in range(repeat):
                c = _children_cpu_s()
                out = subprocess.run(argv, env=_env(), capture_output=True, text=True,
                                     check=True).stdout
                runs.append((json.loads(out.strip().splitlines()[-1]), _children_cpu_s() - c))
        best, cpu = min(runs, key=lambda r: r[0]["whole process"][0])
        rows.append({"what": f"lmplace uniqueness {label} (whole command)",
                     "best_s": best["whole process"][0],
                     "median_s": statistics.median(r[0]["whole process"][0] for r in runs),
                     "cpu_s": cpu, "runs": repeat,
                     "detail": "start-up, map, problem, engine, CSV and PNG",
                     "note": "uniqueness wall target: 3 s on the wings (start-up and files "
                             "included)"})
        for part in PHASES[:-1]:
            wall, part_cpu = best[part]
            rows.append({"what": f"  {label}: {part}", "best_s": wall, "median_s": "",
                         "cpu_s": part_cpu if part_cpu is not None else "", "runs": 1,
                         "detail": "of the best run"})
    return rows


def run(quick: bool = False) -> list[dict]:
    rows = _start_up(3 if quick else 9)
    rows += _help_phases(2 if quick else 5)
    rows += _numba_cache()
    rows += _outputs(1 if quick else 3)
    if not quick:
        rows += _uniqueness_command()
    return rows


if __name__ == "__main__":
    for row in run("--quick" in sys.argv):
        print(row)
