"""Open3D maps vs the occupancy grid on the same environment (the symmetric building).

Ray casting throughput (rays/s, full fidelity and working) of the grid's numba traversal and of
Open3D's RaycastingScene (point cloud: octagonal prisms; mesh: vertical quads), and the time to
build the uniqueness problem + evaluate U_n with the fast engine + 10 greedy picks per map kind,
with the agreement of the results (relative difference of the average U_n, share of picks in
the same place). Needs the lmplace-open3d plugin.
"""

from __future__ import annotations

import time

import numpy as np

TITLE = "Open3D maps vs occupancy grid (symmetric building, 0.5 m working cells)"


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def run(quick: bool) -> list[dict]:
    from lmplace_open3d.convert import grid_to_mesh, grid_to_points
    from lmplace_open3d.maps import MeshMap, PointCloudMap

    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.synthetic import make_environment
    from lmplace.placement.greedy import GreedyPlacer
    from lmplace.placement.problem import build_placement_problem
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
    from lmplace.uniqueness.objectives import AverageUniqueness

    g = make_environment("symmetric")
    pts = grid_to_points(g, 2.0)
    v, t = grid_to_mesh(g, 2.0)
    build = {}
    start = time.perf_counter()
    maps = {"occupancy-grid": OccupancyGridMap(g, 0.5)}
    build["occupancy-grid"] = time.perf_counter() - start
    for name, make in (("open3d-points", lambda: PointCloudMap(pts)),
                       ("open3d-mesh", lambda: MeshMap(v, t)),
                       ("open3d-points (geometry rays)",
                        lambda: PointCloudMap(pts, working_rays="geometry")),
                       ("open3d-mesh (geometry rays)",
                        lambda: MeshMap(v, t, working_rays="geometry"))):
        start = time.perf_counter()
        maps[name] = make()
        build[name] = time.perf_counter() - start
    grid = maps["occupancy-grid"]
    n_rays = 50_000 if quick else 500_000
    rng = np.random.default_rng(0)
    free = grid.free_space()
    o = free.positions[rng.integers(len(free), size=n_rays)]
    a = rng.uniform(-np.pi, np.pi, n_rays)
    for m in maps.values():  # warm up (numba compile, scene build)
        m.raycast(o[:100], a[:100], 10.0)
        m.raycast(o[:100], a[:100], 10.0, working=True)
    sensor = LikelihoodFieldSensor()
    n_picks = 5 if quick else 10
    rows = []
    ref_avg = ref_pos = None
    ref_full = grid.raycast(o, a, 10.0)[0]
    for name, m in maps.items():
        full = _best(lambda m=m: m.raycast(o, a, 10.0), 3)
        work = _best(lambda m=m: m.raycast(o, a, 10.0, working=True), 3)
        r = m.raycast(o, a, 10.0)[0]
        both = np.isfinite(r) & np.isfinite(ref_full)
        err = np.abs(r[both] - ref_full[both])
        start = time.perf_counter()
        problem = build_placement_problem(m, sensor, objective=AverageUniqueness())
        avg = problem.engine.evaluate(()).average
        t_unique = time.perf_counter() - start
        start = time.perf_counter()
        placement = GreedyPlacer(count=n_picks).place(problem, np.random.default_rng(0))
        t_greedy = time.perf_counter() - start
        pos = problem.positions(placement.landmark_ids)
        if ref_avg is None:
            ref_avg, ref_pos = avg, pos
        rows.append({
            "map kind": name, "build s": build[name],
            "rays/s full": n_rays / full, "rays/s working": n_rays / work,
            "full vs grid: share |dr|<=0.05 m": float(np.mean(err <= 0.05)),
            "share |dr|<=0.5 m": float(np.mean(err <= 0.5)),
            "uniqueness s": t_unique, f"greedy {n_picks} s": t_greedy,
            "avg U_n": avg, "avg vs grid": (avg - ref_avg) / ref_avg,
            "same picks (<=0.75 m)": float(np.mean(np.linalg.norm(pos - ref_pos, axis=1)
                                                   <= 0.75)),
            "note": f"{n_rays:,} rays from free-cell centres, best of 3; uniqueness = "
                    "build_problem + fast engine evaluate (61 beams, 4 headings); 2 cores",
        })
    return rows
