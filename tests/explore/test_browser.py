"""The explorer in a real browser (Playwright driving Debian's headless Chromium): open the
page, add a landmark, see the average change to the engine's value, remove it and get the
original back exactly, queued clicks, the hover after a change, coordinates, pan and zoom, a
yawed map, mount points, suggest, export; screenshots are written to the test folder.

Every wait is on the page's own ``lmplace:updated`` event (dispatched after a change has been
applied, the hover refreshed and the picture drawn) or on the DOM it leaves, never on time, so
the tests pass on a busy machine.
"""

from __future__ import annotations

import json
import math
import os
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from explore_helpers import (
    CHROMIUM,
    HANG_S,
    assert_same_layout_format,
    launch_chromium,
    small_sensor,
)

sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright (dev extra)")
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip(f"{CHROMIUM} not found: apt-get install chromium (make system-deps)",
                allow_module_level=True)

#: Resolves with the detail of the next ``lmplace:updated`` event after which no change is
#: queued (the page has caught up with every click so far).
ARM = """() => { window.__settled = new Promise((resolve) => {
  const on = (e) => { if (e.detail.pending === 0) {
    document.removeEventListener('lmplace:updated', on); resolve(e.detail); } };
  document.addEventListener('lmplace:updated', on); }); }"""


#: Resolves with the detail of the ``n``-th ``lmplace:updated`` event of a click from now.
ARM_CLICKS = """(n) => { let seen = 0; window.__clicks = new Promise((resolve) => {
  const on = (e) => { if (e.detail.reason === 'click' && ++seen === n) {
    document.removeEventListener('lmplace:updated', on); resolve(e.detail); } };
  document.addEventListener('lmplace:updated', on); }); }"""


def settled(page, action):
    """Run ``action`` and wait for the page's ``updated`` event with nothing left queued."""
    page.evaluate(ARM)
    action()
    return page.evaluate("window.__settled")


def open_page(pw, url):
    browser = launch_chromium(pw)
    page = browser.new_page(viewport={"width": 1300, "height": 720})
    page.set_default_timeout(HANG_S * 1000)  # waits end on the page's events; this is a guard
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    page.goto(url)
    page.wait_for_function("Number(document.body.dataset.redrawn) >= 1")  # the load's update
    return browser, page, errors


@pytest.fixture
def page(server):
    with sync_api.sync_playwright() as pw:
        browser, page, errors = open_page(pw, server.url)
        yield page
        assert errors == []
        browser.close()


def _screen(page, cell: int) -> tuple[float, float]:
    x, y = page.evaluate(f"window.lmplace.cellCentre({cell})")
    box = page.locator("#overlay").bounding_box()
    return box["x"] + x, box["y"] + y


def _click_cell(page, cell: int):
    return settled(page, lambda: page.mouse.click(*_screen(page, cell)))


def _pixel(page, cell: int) -> list[int]:
    return page.evaluate(f"""(() => {{
        const [x, y] = window.lmplace.cellCentre({cell});
        return Array.from(document.getElementById('map').getContext('2d')
            .getImageData(Math.floor(x) + 1, Math.floor(y) + 1, 1, 1).data).slice(0, 3);
    }})()""")


def _avg(page) -> float:
    return float(page.get_attribute("#avg", "data-value"))


def _cell(explorer, site) -> int:
    return int(explorer.problem.map.site_cells([site])[0])


def test_add_remove_export_in_the_browser(page, explorer, server, place_output, tmp_path):
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    original = explorer.session.u_n.copy()
    assert _avg(page) == float(np.mean(original))
    # add the landmark `lmplace place --count 2` picks first, by clicking its cell
    placed = yaml.safe_load((place_output / "landmarks.yaml").read_text())["landmarks"]
    site = placed[0]["id"]
    cell = _cell(explorer, site)
    detail = _click_cell(page, cell)
    assert detail["reason"] == "click" and detail["landmarks"] == [site]
    assert explorer.layout == (site,)
    assert _avg(page) == float(np.mean(explorer.session.u_n)) != float(np.mean(original))
    assert page.text_content("#count") == "1"
    assert _pixel(page, cell) == [255, 127, 14]  # drawn as an orange cell
    page_un = page.evaluate("Array.from(window.lmplace.state.un)")
    assert np.array_equal(np.asarray(page_un), explorer.session.u_n)
    assert page.evaluate("window.lmplace.lastClickMs") > 0
    page.screenshot(path=str(shots / "explore-added.png"))
    # click it again: removed, the original values exactly
    _click_cell(page, cell)
    assert explorer.layout == ()
    assert _avg(page) == float(np.mean(original))
    assert np.array_equal(explorer.session.u_n, original)
    assert _pixel(page, cell) != [255, 127, 14]
    # undo brings it back; add the second pick; export
    settled(page, lambda: page.click("#undo"))
    assert explorer.layout == (site,)
    _click_cell(page, _cell(explorer, placed[1]["id"]))
    settled(page, lambda: page.click("#export"))
    files = json.loads(page.get_attribute("#exported", "data-files"))
    assert files == [str(server.out_dir / "landmarks.yaml"), str(server.out_dir / "landmarks.csv")]
    assert_same_layout_format(server.out_dir, place_output)
    page.screenshot(path=str(shots / "explore-exported.png"))


def test_clicks_are_queued_never_dropped(page, explorer):
    a, b = (int(s) for s in explorer.problem.candidates.ids[[3, 30]])
    ca, cb = _cell(explorer, a), _cell(explorer, b)
    page.evaluate("window.__seen = []; document.addEventListener('lmplace:updated', "
                  "(e) => window.__seen.push(e.detail))")

    # four clicks, none waiting for the one before: add a, add b, remove a, add a (on a busy
    # machine the page may finish one before the next arrives: wait for the fourth's update)
    page.evaluate(ARM_CLICKS, 4)
    for cell in (ca, cb, ca, ca):
        page.mouse.click(*_screen(page, cell))
    detail = page.evaluate("window.__clicks")
    assert explorer.layout == (b, a)
    assert detail["landmarks"] == [b, a]
    clicks = [d for d in page.evaluate("window.__seen") if d["reason"] == "click"]
    assert len(clicks) == 4 and clicks[-1]["pending"] == 0
    assert page.text_content("#count") == "2"


def test_hover_is_refreshed_after_every_change(page, explorer):
    site = int(explorer.problem.candidates.ids[10])
    cell = _cell(explorer, site)
    page.mouse.move(*_screen(page, cell))
    page.wait_for_function("(document.getElementById('hover-what') || {}).textContent"
                           f" === 'candidate site {site}: click to add a landmark'")
    settled(page, lambda: page.mouse.down() or page.mouse.up())  # a click where the mouse is
    assert explorer.layout == (site,)
    assert page.text_content("#hover-what") == f"landmark 1 (site {site}): click to remove"
    mount = explorer.mount(site)["mount"]
    assert page.text_content("#hover .mount-xy") == f"({mount['x']:.3f}, {mount['y']:.3f})"
    settled(page, lambda: page.mouse.down() or page.mouse.up())  # and removed again
    assert explorer.layout == ()
    assert page.text_content("#hover-what") == f"candidate site {site}: click to add a landmark"


def test_selected_landmark_shows_its_mount_and_stripe(page, explorer, tmp_path):
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    site = int(explorer.problem.candidates.ids[10])
    _click_cell(page, _cell(explorer, site))
    settled(page, lambda: page.click(f"#landmarks li[data-site='{site}']"))
    doc = explorer.mount(site)
    m = doc["mount"]
    assert page.get_attribute("#selected", "data-site") == str(site)
    assert page.text_content("#selected .mount-xy") == f"({m['x']:.3f}, {m['y']:.3f})"
    assert page.text_content("#selected .stripe-size") == \
        f"{m['width_m']:.2f} m × {m['stripe_height_m']:.2f} m"
    # the stripe is drawn on the map: its yellow core beside the centre (the normal's blue
    # line starts at the centre; a 0.26 m stripe is a few pixels long at fit zoom, so the core
    # is looked for among the pixels around a point 30 % along it)
    (x0, y0), (x1, y1) = doc["stripe"]
    px, py = x0 + 0.3 * (x1 - x0), y0 + 0.3 * (y1 - y0)
    rgbs = page.evaluate(f"""(() => {{
        const [x, y] = window.lmplace.toScreen({px}, {py});
        const d = document.getElementById('map').getContext('2d')
            .getImageData(Math.round(x) - 2, Math.round(y) - 2, 5, 5).data;
        const out = [];
        for (let i = 0; i < d.length; i += 4) out.push([d[i], d[i + 1], d[i + 2]]);
        return out; }})()""")
    assert [255, 209, 102] in rgbs
    page.screenshot(path=str(shots / "explore-mount.png"))


def _coords(page) -> np.ndarray:
    return np.array([float(page.get_attribute("#coords", "data-x")),
                     float(page.get_attribute("#coords", "data-y"))])


def test_coordinates_zoom_pan_and_scale_bar(page, explorer):
    states = explorer.problem.uniqueness.states
    i = len(states) // 3
    cell = int(page.evaluate(f"window.lmplace.map.stateCells[{i}]"))
    x, y = _screen(page, cell)
    page.mouse.move(x, y)
    k = page.evaluate("window.lmplace.view.k")  # pixels per metre
    centre = explorer.problem.map.distance_grid(working=True).raster.centres(
        [page.evaluate(f"window.lmplace.map.stateCells[{i}]")])[0]
    assert np.abs(_coords(page) - centre).max() <= 1.0 / k  # within a pixel of the cell centre
    assert np.abs(centre - states.xy[i]).max() < 1e-9
    bar_m = float(page.get_attribute("#scalebar", "data-metres"))
    bar_px = float(page.get_attribute("#scalebar", "data-pixels"))
    assert bar_px == pytest.approx(bar_m * k)
    # zoom in at the cursor: the point under it stays, the scale changes
    before = _coords(page)
    page.mouse.wheel(0, -400)
    page.wait_for_function(f"window.lmplace.view.k > {1.5 * k}")
    page.mouse.move(x + 1, y)
    page.mouse.move(x, y)
    k2 = page.evaluate("window.lmplace.view.k")
    assert np.abs(_coords(page) - before).max() <= 1.0 / k2 + 1.0 / k
    assert float(page.get_attribute("#scalebar", "data-pixels")) == pytest.approx(
        float(page.get_attribute("#scalebar", "data-metres")) * k2)
    # pan: drag by (60, -40) pixels; the map moves with the mouse
    page.mouse.down()
    page.mouse.move(x + 30, y - 20)
    page.mouse.move(x + 60, y - 40)
    page.mouse.up()
    page.mouse.move(x, y)
    moved = _coords(page)
    assert moved == pytest.approx(before + np.array([-60, -40]) / k2, abs=2.0 / k2)
    assert explorer.layout == ()  # a drag is not a click


def test_hover_shows_confusions_and_suggest_lists_five(page, explorer, tmp_path):
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    settled(page, lambda: page.select_option("#heading", "0"))  # one heading: hover picks it
    states = explorer.problem.uniqueness.states
    u_n = explorer.session.u_n
    heading0 = np.flatnonzero(states.heading_index == 0)
    row = int(heading0[np.argmin(u_n[heading0])])  # the most ambiguous state facing east
    cell = int(page.evaluate(f"window.lmplace.map.stateCells[{row}]"))
    page.mouse.move(*_screen(page, cell))
    page.wait_for_selector("#hover-un")
    conf = explorer.confusions(row)
    assert page.text_content("#hover-un") == f"{conf['u_n']:.4f}"
    assert page.locator("#hover tr").count() == len(conf["confused_with"]) > 0
    drawn = page.evaluate("""(() => { const c = document.getElementById('overlay');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; })()""")
    assert drawn > 50  # arrows to the states it is confused with
    page.screenshot(path=str(shots / "explore-hover.png"))
    settled(page, lambda: page.click("#suggest"))
    items = page.locator("#suggestions li")
    assert items.count() == 5
    best, _ = explorer.session.best_candidate(explorer.problem.objective)
    assert int(items.nth(0).get_attribute("data-site")) == best
    settled(page, lambda: items.nth(0).click())  # a suggestion is one click away
    assert explorer.layout == (best,)


def test_pages_follow_each_other_and_auto_shows_progress(page, client, explorer):
    # another user adds a landmark through the API: this page follows on its next poll
    site = int(explorer.problem.candidates.ids[25])
    detail = settled(page, lambda: client.json("POST", "/api/landmarks", {"site": site}))
    assert detail["reason"] == "poll" and detail["landmarks"] == [site]
    assert page.text_content("#count") == "1"
    assert _avg(page) == float(np.mean(explorer.session.u_n))
    # Auto, stopped from the page: the picks so far are kept and drawn
    page.click("#auto")
    page.wait_for_function("!document.getElementById('stop').disabled")
    page.evaluate(ARM)
    page.click("#stop")
    page.evaluate("window.__settled")
    page.wait_for_function("document.getElementById('progress').textContent.includes('stopped')")
    assert explorer.auto_status()["stopped_by"] == "user"
    assert page.text_content("#count") == str(len(explorer.layout))
    assert len(explorer.layout) >= 2
    assert _avg(page) == float(np.mean(explorer.session.u_n))


@pytest.fixture
def yawed_server(symmetric_file, tmp_path):
    """The symmetric map with its origin turned by 0.6 rad, served by a fresh explorer."""
    from lmplace.explore import build_explorer, make_server
    from lmplace.maps import load_map

    doc = yaml.safe_load(symmetric_file.read_text())
    doc["origin"] = [doc["origin"][0], doc["origin"][1], 0.6]
    doc["image"] = str(symmetric_file.parent / doc["image"])
    path = tmp_path / "yawed.yaml"
    path.write_text(yaml.safe_dump(doc))
    state = build_explorer(load_map(path, working_resolution_m=0.5), small_sensor(),
                           meta={"map": str(path), "working_resolution_m": 0.5})
    srv = make_server(state, tmp_path / "export", port=0)
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        yield srv, state
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(10)


def test_a_yawed_map_is_drawn_and_read_in_the_map_frame(yawed_server, tmp_path):
    srv, explorer = yawed_server
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    with sync_api.sync_playwright() as pw:
        browser, page, errors = open_page(pw, srv.url)
        try:
            native = page.evaluate("window.lmplace.map.native")
            grid = explorer.problem.map.grid
            assert (native["rows"], native["cols"]) == grid.cells.shape
            assert native["yaw_rad"] == pytest.approx(0.6)
            states = explorer.problem.uniqueness.states
            k = page.evaluate("window.lmplace.view.k")
            for i in (0, len(states) // 2, len(states) - 1):  # map-frame metres under the cursor
                cell = int(page.evaluate(f"window.lmplace.map.stateCells[{i}]"))
                page.mouse.move(*_screen(page, cell))
                assert np.abs(_coords(page) - states.xy[i]).max() <= 1.5 / k
            # the map frame's x axis is the screen's: a cell's +col neighbour lies at 0.6 rad
            cell = int(states.xy.shape[0] and page.evaluate("window.lmplace.map.stateCells[0]"))
            (x0, y0), (x1, y1) = (page.evaluate(f"window.lmplace.cellCentre({c})")
                                  for c in (cell, cell + 1))
            assert math.atan2(-(y1 - y0), x1 - x0) == pytest.approx(0.6, abs=1e-6)
            site = int(explorer.problem.candidates.ids[7])
            _click_cell(page, _cell(explorer, site))
            assert explorer.layout == (site,)
            assert _pixel(page, _cell(explorer, site)) == [255, 127, 14]
            page.screenshot(path=str(shots / "explore-yawed.png"))
            assert errors == []
        finally:
            browser.close()
