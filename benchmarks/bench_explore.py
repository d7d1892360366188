"""Explorer latency on Intel at 0.5 m (default sensor: 61 beams, 180°, 10 m; 4 headings).

Rows, each over the same seeded random candidates (numba compiled, one warm-up first):

- ``engine add``: ``FastSession.add(site)`` and reading the new per-state ``U_n`` (target
  <= 50 ms);
- ``state add``: :meth:`ExplorerState.add`, what a click costs in the server (the add plus the
  snapshot the page gets: averages and base64 ``U_n``);
- ``engine remove``: ``FastSession.remove(site)`` of each of those landmarks from a session
  holding all of them (incremental: only what the landmark changed is undone) and reading the
  new per-state ``U_n`` (target <= 50 ms);
- ``state remove``: :meth:`ExplorerState.remove` of each of those landmarks from the layout
  of all of them, through the engine's ``Session.remove``;
- ``page click (in page)`` / ``page click (playwright)``: click on a candidate (add) or a
  landmark (remove) to the page's "redrawn" marker in headless Chromium, measured inside the
  page (``performance.now()`` from the click handler to the frame after the redraw) and from
  Playwright (``mouse.click`` to ``wait_for_function`` on the marker; includes Playwright's
  own round trips). Target <= 200 ms.

``vs full evaluate`` divides each median by the median of a full fresh evaluation
(``FastEngine.evaluate``) of the same layouts, measured in the same process: the machine is
shared, so ratios are steadier than milliseconds.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np

TITLE = "explorer latency: add/remove one landmark, click to redrawn page"

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def _map(quick: bool):
    from lmplace.maps import load_map, make_environment
    from lmplace.maps.grid import OccupancyGridMap

    path = DATA / "intel" / "intel_res0.05.yaml"
    if not quick and path.is_file():
        return "intel", load_map(path, working_resolution_m=0.5)
    return "symmetric", OccupancyGridMap(make_environment("symmetric"), 0.5)


def _stats(name: str, seconds: list[float], target_ms, baseline_s: float, map_name: str,
           note: str = "") -> dict:
    ms = 1000 * np.asarray(seconds)
    row = {"map": map_name, "step": name, "n": len(ms), "median_ms": float(np.median(ms)),
           "p90_ms": float(np.percentile(ms, 90)), "max_ms": float(ms.max()),
           "target_ms": target_ms if target_ms is not None else "",
           "vs_full_evaluate": float(np.median(ms) / (1000 * baseline_s))}
    if note:
        row["note"] = note
    return row


def _browser(state, sites, out_dir):
    """Click-to-redrawn times (in page, from Playwright) for adds then removes."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    if not os.access(CHROMIUM, os.X_OK):
        return None
    from lmplace.explore import make_server

    server = make_server(state, out_dir, port=0)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    in_page, outside = [], []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1300, "height": 900})
            page.goto(server.url)
            page.wait_for_function("Number(document.body.dataset.redrawn) >= 1")
            box = page.locator("#overlay").bounding_box()
            cells = [int(c) for c in state.problem.map.site_cells(np.asarray(sites))]

            def click(cell):
                before = int(page.get_attribute("body", "data-redrawn"))
                x, y = page.evaluate(f"window.lmplace.cellCentre({cell})")
                start = time.perf_counter()
                page.mouse.click(box["x"] + x, box["y"] + y)
                page.wait_for_function(
                    f"Number(document.body.dataset.redrawn) > {before}", polling="raf")
                outside.append(time.perf_counter() - start)
                in_page.append(page.evaluate("window.lmplace.lastClickMs") / 1000)

            click(cells[0])  # warm-up: add and remove once
            click(cells[0])
            in_page.clear()
            outside.clear()
            for cell in cells:  # adds
                click(cell)
            for cell in cells:  # removes (Session.remove)
                click(cell)
            browser.close()
    finally:
        server.shutdown()
        server.server_close()
        thread.join(10)
    return in_page, outside


def run(quick: bool = False) -> list[dict]:
    import tempfile

    from lmplace.explore import ExplorerState, build_explorer

    map_name, map_ = _map(quick)
    start = time.perf_counter()
    state = build_explorer(map_)
    build_s = time.perf_counter() - start
    problem = state.problem
    engine = problem.engine
    rng = np.random.default_rng(0)
    n = 8 if quick else 20
    probe = [int(s) for s in rng.choice(problem.candidates.ids, size=n, replace=False)]

    load_start = os.getloadavg()[0]
    # warm-up (numba caches, first commit)
    warm = engine.session()
    warm.add(probe[0])
    _ = warm.u_n

    # baseline: full fresh evaluations of the layouts the adds produce
    full = []
    for k in range(1, len(probe) + 1):
        t = time.perf_counter()
        engine.evaluate(probe[:k])
        full.append(time.perf_counter() - t)
    baseline = float(np.median(full))

    # engine add: one landmark, new per-state U_n
    session = engine.session()
    engine_add = []
    for s in probe:
        t = time.perf_counter()
        session.add(s)
        _ = session.u_n
        engine_add.append(time.perf_counter() - t)

    # the explorer state's add (what the server does per click)
    explorer = ExplorerState(problem)
    state_add = []
    for s in probe:
        t = time.perf_counter()
        explorer.add(s)
        state_add.append(time.perf_counter() - t)

    # engine remove: each landmark from a session holding all of them, new per-state U_n
    engine_remove = []
    for s in probe:
        session = engine.session(probe)
        t = time.perf_counter()
        session.remove(s)
        _ = session.u_n
        engine_remove.append(time.perf_counter() - t)

    # removal of each of those landmarks from the layout of all of them (Session.remove)
    explorer = ExplorerState(problem, probe)
    removes = []
    for s in probe:
        t = time.perf_counter()
        explorer.remove(s)
        removes.append(time.perf_counter() - t)
        explorer.undo()

    note = (f"{map_name}: M = {problem.uniqueness.n_states:,} states, "
            f"N = {problem.n_candidates:,} candidates, {engine.n_pairs:,} pairs; engine build "
            f"{build_s:.1f} s; full evaluate median {1000 * baseline:.1f} ms; 1-minute load "
            f"average {load_start:.1f} before the engine timings, {os.getloadavg()[0]:.1f} "
            "after them")
    rows = [
        _stats("engine add", engine_add, 50, baseline, map_name, note),
        _stats("state add", state_add, None, baseline, map_name),
        _stats("engine remove", engine_remove, 50, baseline, map_name),
        _stats("state remove (Session.remove)", removes, 50, baseline, map_name),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        clicks = _browser(ExplorerState(problem), probe, tmp)
    if clicks is None:
        rows.append({"map": map_name, "step": "page click", "n": 0, "median_ms": "",
                     "p90_ms": "", "max_ms": "", "target_ms": 200, "vs_full_evaluate": "",
                     "note": "no browser: pip install playwright, apt-get install chromium"})
    else:
        in_page, outside = clicks
        half = len(probe)
        rows += [
            _stats("page click add (in page)", in_page[:half], 200, baseline, map_name),
            _stats("page click remove (in page)", in_page[half:], 200, baseline, map_name),
            _stats("page click add (playwright)", outside[:half], 200, baseline, map_name),
            _stats("page click remove (playwright)", outside[half:], 200, baseline, map_name),
        ]
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
