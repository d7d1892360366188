"""A campus on dask: ten floors placed by ``lmplace place`` serially and on dask (a LocalCluster
of 2 workers, and a scheduler started with ``dask scheduler --host 127.0.0.1`` plus 2 ``dask
worker`` processes, through ``--address``); throughput ratio, CPU time, and the picks of every
floor compared between the runs (they must be equal).

The floors are the synthetic ``irregular`` and ``corridor`` environments (3,808 and 3,184
states at 0.5 m x 4 headings) and their mirror images, written as ROS maps (PGM + YAML) into a
temporary folder; each is placed with ``--count COUNT`` landmarks (greedy) so that a floor takes
seconds. Every run is a fresh ``lmplace`` process (start-up, numba's cache and the cluster's
start included, as a user would see it); the numba cache is warmed by one serial run of the
first floor first.

One command: ``python benchmarks/bench_campus.py`` (``--quick``: 4 floors and fewer picks;
``--floors N``, ``--count K``), or ``python benchmarks/run.py --only campus``. The machine may be
shared: the load average is printed with every row, and ``cpu_s`` (user + system of lmplace and
of the dask processes it or the benchmark started) is what a busy machine inflates least.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TITLE = "Campus: 10 floors, lmplace place serial vs dask (LocalCluster, scheduler --address)"

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("irregular", "corridor")


def _env() -> dict:
    env = dict(os.environ)
    paths = [str(ROOT), str(ROOT / "plugins" / "lmplace-open3d"),
             str(ROOT / "plugins" / "lmplace-example")]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def make_floors(folder: Path, n: int) -> list[Path]:
    """``n`` floors: :data:`KINDS` and their mirror images (left-right, up-down, both), cycled,
    as ROS maps ``floorNN.yaml`` in ``folder``."""
    import numpy as np

    from lmplace.maps.ros import write_ros_map
    from lmplace.maps.synthetic import render_design, tiled_design

    flips = ((), (1,), (0,), (0, 1))
    out = []
    for i in range(n):
        design = tiled_design(KINDS[i % len(KINDS)], 1)  # one tile: the kind itself
        axes = flips[(i // len(KINDS)) % len(flips)]
        if axes:
            design = np.flip(design, axes)
        out.append(write_ros_map(render_design(np.ascontiguousarray(design)),
                                 folder / f"floor{i:02d}.yaml"))
    return out


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _children_faults() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_minflt


def _place(maps, out: Path, count: int, *extra: str,
           env: dict | None = None) -> tuple[float, float, int]:
    """Wall and CPU seconds and minor page faults (the lmplace process and the children it
    waited for) of one ``lmplace place`` run."""
    cmd = [sys.executable, "-m", "lmplace", "place", *map(str, maps), "--out", str(out),
           "--count", str(count), "-q", *extra]
    c0, f0, t0 = _children_cpu(), _children_faults(), time.perf_counter()
    proc = subprocess.run(cmd, env={**_env(), **(env or {})}, capture_output=True, text=True,
                          check=False)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    faults = _children_faults() - f0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[2:5])} ... failed ({proc.returncode}):\n"
                           f"{proc.stderr[-2000:]}")
    return wall, cpu, faults


def _picks(out: Path, maps) -> dict[str, str]:
    """Each floor's ``landmarks.csv`` text (the picks, their order and their values)."""
    return {m.stem: (out / m.stem / "landmarks.csv").read_text() for m in maps}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tree_cpu(procs) -> float:
    """User + system seconds of ``procs`` and their descendants (alive ones; psutil)."""
    import psutil

    total = 0.0
    for p in procs:
        try:
            root = psutil.Process(p.pid)
            for q in [root, *root.children(recursive=True)]:
                t = q.cpu_times()
                total += t.user + t.system + t.children_user + t.children_system
        except psutil.NoSuchProcess:
            continue
    return total


def _tree_faults(procs) -> int:
    """Minor page faults of ``procs`` and their descendants (theirs and their reaped
    children's: /proc/PID/stat fields 10 and 11; alive ones)."""
    import psutil

    total = 0
    for p in procs:
        try:
            root = psutil.Process(p.pid)
            for q in [root, *root.children(recursive=True)]:
                with open(f"/proc/{q.pid}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
                total += int(fields[7]) + int(fields[8])
        except (psutil.NoSuchProcess, OSError):
            continue
    return total


class ExternalCluster:
    """``dask scheduler --host 127.0.0.1`` and ``workers`` ``dask worker`` processes of one
    thread each (started, waited for, and stopped by this benchmark)."""

    def __init__(self, workers: int, logs: Path):
        dask = Path(sys.executable).with_name("dask")
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        env = _env()
        env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = "1"
        self._logs = [open(logs / f"dask-{i}.log", "w") for i in range(workers + 1)]  # noqa: SIM115
        self.procs = [subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
             "--no-dashboard"], env=env, stdout=self._logs[0], stderr=subprocess.STDOUT)]
        for i in range(workers):
            self.procs.append(subprocess.Popen(
                [str(dask), "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                 "--no-dashboard", "--host", "127.0.0.1"], env=env,
                stdout=self._logs[i + 1], stderr=subprocess.STDOUT))
        self._wait(workers)

    def _wait(self, workers: int, timeout_s: float = 300.0) -> None:
        from dask.distributed import Client

        with Client(self.address, timeout=timeout_s) as client:
            client.wait_for_workers(workers, timeout=timeout_s)

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        for f in self._logs:
            f.close()


#: The runs, in the order each repetition makes them: (label, lmplace options, environment).
RUNS = (
    ("serial (one process)", ("--executor", "serial"), {}),
    ("serial, 1 numba thread", ("--executor", "serial"), {"NUMBA_NUM_THREADS": "1"}),
    ("dask LocalCluster, 2 workers", ("--executor", "dask", "--workers", "2"), {}),
    ("dask scheduler + 2 workers (--address)", ("--executor", "dask"), {}),
)

#: Starts and stops the LocalCluster ``lmplace place --executor dask --workers 2`` uses,
#: without a task: the dask start-up (and shutdown) cost of that run.
_LOCAL_STARTUP = """
import time
t0 = time.perf_counter()
from lmplace.study.executors import DaskExecutor
executor = DaskExecutor(workers=2)
executor._get_client()
t1 = time.perf_counter()
executor.close()
print(t1 - t0, time.perf_counter() - t1)
"""


def local_startup() -> tuple[float, float, float]:
    """Wall seconds to start a 2-worker LocalCluster as lmplace does (``import distributed``
    included), wall seconds to close it, and CPU seconds of the whole (a fresh process)."""
    c0 = _children_cpu()
    proc = subprocess.run([sys.executable, "-c", _LOCAL_STARTUP], env=_env(),
                          capture_output=True, text=True, check=True)
    start_s, close_s = map(float, proc.stdout.split()[-2:])
    return start_s, close_s, _children_cpu() - c0


def _median(values):
    import statistics

    return statistics.median(values)


def run(quick: bool, floors: int | None = None, count: int | None = None,
        repeat: int | None = None) -> list[dict]:
    """The four runs of :data:`RUNS`, ``repeat`` times interleaved (ABCD ABCD ...); medians.

    ``throughput x serial``: the serial run's wall over this run's (what a user sees against
    ``--executor serial``, whose numba kernels already use more than one core);
    ``throughput x serial 1-thread``: against the serial run with one numba thread (the
    per-process work of a 2-worker run, so the ratio shows what the second worker adds);
    ``startup_s``/``startup_cpu_s``: the dask start-up alone (LocalCluster: a fresh process
    that starts and closes the cluster lmplace would start, no task; --address: from starting
    ``dask scheduler`` and 2 ``dask worker`` to the workers' registration, not part of the
    lmplace run's wall); ``cpu_s/floor``: CPU seconds of the run (lmplace, its dask processes)
    per floor; ``minor faults/floor``: their minor page faults per floor (a page mapped afresh
    and zeroed: what dask's ``MALLOC_TRIM_THRESHOLD_`` multiplied before lmplace's tasks
    undid it, docs/placement.md; a count a busy machine does not inflate).
    """
    floors = floors or (4 if quick else 10)
    count = count or (4 if quick else 12)
    repeat = repeat or 1
    work = Path(tempfile.mkdtemp(prefix="lmplace-campus-"))
    try:
        maps = make_floors(work / "maps", floors)
        _place(maps[:1], work / "warm", 2)  # numba's cache, before any timing
        samples = {label: {"wall": [], "cpu": [], "faults": [], "startup": [],
                           "startup_cpu": [], "load": []} for label, _, _ in RUNS}
        picks: dict[str, dict[str, str]] = {}
        for rep in range(repeat):
            for k, (label, options, extra_env) in enumerate(RUNS):
                out = work / f"run{k}-{rep}"
                sample = samples[label]
                if "--workers" in options:
                    start_s, _close_s, start_cpu = local_startup()
                    sample["startup"].append(start_s)
                    sample["startup_cpu"].append(start_cpu)
                if label.endswith("(--address)"):
                    t0 = time.perf_counter()
                    cluster = ExternalCluster(2, work)
                    sample["startup"].append(time.perf_counter() - t0)
                    try:
                        before = _tree_cpu(cluster.procs)
                        faults_before = _tree_faults(cluster.procs)
                        sample["startup_cpu"].append(before)
                        wall, cpu, faults = _place(maps, out, count, *options,
                                                   "--address", cluster.address)
                        cpu += _tree_cpu(cluster.procs) - before
                        faults += _tree_faults(cluster.procs) - faults_before
                    finally:
                        cluster.close()
                else:
                    wall, cpu, faults = _place(maps, out, count, *options, env=extra_env)
                sample["wall"].append(wall)
                sample["cpu"].append(cpu)
                sample["faults"].append(faults)
                sample["load"].append(os.getloadavg()[0])
                picks[f"{label} #{rep}"] = _picks(out, maps)
                shutil.rmtree(out, ignore_errors=True)
        reference = next(iter(picks.values()))
        same = all(p == reference for p in picks.values())
        serial = _median(samples[RUNS[0][0]]["wall"])
        serial_1 = _median(samples[RUNS[1][0]]["wall"])
        rows = []
        for label, _, _ in RUNS:
            sample = samples[label]
            wall, cpu = _median(sample["wall"]), _median(sample["cpu"])
            rows.append({
                "what": label, "floors": floors, "picks/floor": count, "runs": repeat,
                "wall_s": wall, "floors/min": floors / wall * 60,
                "throughput x serial": serial / wall,
                "throughput x serial 1-thread": serial_1 / wall,
                "cpu_s": cpu, "cpu_s/floor": cpu / floors,
                "cores used": cpu / wall,
                "minor faults/floor": _median(sample["faults"]) / floors,
                "startup_s": _median(sample["startup"]) if sample["startup"] else 0.0,
                "startup_cpu_s": (_median(sample["startup_cpu"]) if sample["startup_cpu"]
                                  else 0.0),
                "load": _median(sample["load"]), "picks equal serial": same})
        rows[0]["note"] = (
            f"floors: {', '.join(KINDS)} and mirror images (3,808 and 3,184 states at 0.5 m "
            "x 4; a corridor floor costs ~3x an irregular one); medians of the interleaved "
            "runs; x serial = serial wall / this wall (the serial run's numba kernels already "
            "use >1 core), x serial 1-thread = the serial run with NUMBA_NUM_THREADS=1 "
            "(each dask worker's kernels get one thread on 2 cores) / this wall; cpu_s: "
            "lmplace and the dask processes it reaped (LocalCluster) or lmplace + scheduler + "
            "workers during the run (--address); minor faults/floor: the same processes' "
            "minor page faults; startup_s/startup_cpu_s: the dask start-up "
            "alone (LocalCluster: a fresh process starting and closing that cluster, "
            "included in the run's wall; --address: starting the scheduler and workers, "
            "not included)")
        if not same:
            raise AssertionError("the runs placed different landmarks")
        return rows
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--floors", type=int)
    parser.add_argument("--count", type=int)
    parser.add_argument("--repeat", type=int, default=1,
                        help="interleaved repetitions of the four runs (medians reported)")
    args = parser.parse_args(argv)
    rows = run(args.quick, args.floors, args.count, args.repeat)
    notes = [r.pop("note") for r in rows if "note" in r]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    print("\t".join(keys))
    for r in rows:
        print("\t".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()))
    for n in notes:
        print("note:", n)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
