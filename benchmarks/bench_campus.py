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


def _place(maps, out: Path, count: int, *extra: str) -> tuple[float, float]:
    """Wall and CPU seconds (the lmplace process and the children it waited for) of one
    ``lmplace place`` run."""
    cmd = [sys.executable, "-m", "lmplace", "place", *map(str, maps), "--out", str(out),
           "--count", str(count), "-q", *extra]
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, env=_env(), capture_output=True, text=True, check=False)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[2:5])} ... failed ({proc.returncode}):\n"
                           f"{proc.stderr[-2000:]}")
    return wall, cpu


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


def run(quick: bool, floors: int | None = None, count: int | None = None) -> list[dict]:
    floors = floors or (4 if quick else 10)
    count = count or (4 if quick else 12)
    work = Path(tempfile.mkdtemp(prefix="lmplace-campus-"))
    try:
        maps = make_floors(work / "maps", floors)
        _place(maps[:1], work / "warm", 2)  # numba's cache, before any timing
        rows, picks = [], {}

        def row(what, wall, cpu, extra_cpu=0.0):
            serial = rows[0]["wall_s"] if rows else wall
            rows.append({"what": what, "floors": floors, "picks/floor": count,
                         "wall_s": wall, "floors/min": floors / wall * 60,
                         "throughput x serial": serial / wall, "cpu_s": cpu + extra_cpu,
                         "load": os.getloadavg()[0]})

        wall, cpu = _place(maps, work / "serial", count, "--executor", "serial")
        picks["serial"] = _picks(work / "serial", maps)
        row("serial (one process)", wall, cpu)
        wall, cpu = _place(maps, work / "local", count, "--executor", "dask", "--workers", "2")
        picks["local"] = _picks(work / "local", maps)
        row("dask LocalCluster, 2 workers", wall, cpu)
        cluster = ExternalCluster(2, work)
        try:
            before = _tree_cpu(cluster.procs)
            wall, cpu = _place(maps, work / "remote", count, "--executor", "dask",
                               "--address", cluster.address)
            extra = _tree_cpu(cluster.procs) - before
        finally:
            cluster.close()
        picks["remote"] = _picks(work / "remote", maps)
        row("dask scheduler + 2 workers (--address)", wall, cpu, extra)
        same = all(picks[k] == picks["serial"] for k in picks)
        for r in rows:
            r["picks equal serial"] = same
        rows[0]["note"] = (f"floors: {', '.join(KINDS)} and mirror images"
                           + " (3,808 and 3,184 states at 0.5 m x 4)"
                           + "; cpu_s of the LocalCluster run: lmplace and the dask processes "
                           "it reaped; of the --address run: lmplace + scheduler + workers")
        if not same:
            raise AssertionError("dask placed different landmarks than the serial run")
        return rows
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--floors", type=int)
    parser.add_argument("--count", type=int)
    args = parser.parse_args(argv)
    rows = run(args.quick, args.floors, args.count)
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
