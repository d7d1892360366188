"""The explorer in a real browser (Playwright driving Debian's headless Chromium): open the
page, add a landmark, see the average change to the engine's value, remove it and get the
original back exactly, hover, suggest, export; screenshots are written to the test folder."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from explore_helpers import CHROMIUM, assert_same_layout_format, launch_chromium

sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright (dev extra)")
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip(f"{CHROMIUM} not found: apt-get install chromium (make system-deps)",
                allow_module_level=True)


@pytest.fixture
def page(server):
    with sync_api.sync_playwright() as pw:
        browser = launch_chromium(pw)
        page = browser.new_page(viewport={"width": 1300, "height": 720})
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
        page.goto(server.url)
        page.wait_for_function("Number(document.body.dataset.redrawn) >= 1")
        yield page
        assert errors == []
        browser.close()


def _redraws(page) -> int:
    return int(page.get_attribute("body", "data-redrawn"))


def _click_cell(page, cell: int) -> None:
    before = _redraws(page)
    x, y = page.evaluate(f"window.lmplace.cellCentre({cell})")
    box = page.locator("#overlay").bounding_box()
    page.mouse.click(box["x"] + x, box["y"] + y)
    page.wait_for_function(f"Number(document.body.dataset.redrawn) > {before}")


def _pixel(page, cell: int) -> list[int]:
    return page.evaluate(f"""(() => {{
        const [x, y] = window.lmplace.cellCentre({cell});
        return Array.from(document.getElementById('map').getContext('2d')
            .getImageData(Math.floor(x) + 2, Math.floor(y) + 2, 1, 1).data).slice(0, 3);
    }})()""")


def _avg(page) -> float:
    return float(page.get_attribute("#avg", "data-value"))


def test_add_remove_export_in_the_browser(page, explorer, server, place_output, tmp_path):
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    original = explorer.session.u_n.copy()
    assert _avg(page) == float(np.mean(original))
    # add the landmark `lmplace place --count 2` picks first, by clicking its cell
    placed = yaml.safe_load((place_output / "landmarks.yaml").read_text())["landmarks"]
    site = placed[0]["id"]
    cell = int(explorer.problem.map.site_cells([site])[0])
    _click_cell(page, cell)
    assert explorer.layout == (site,)
    assert _avg(page) == float(np.mean(explorer.session.u_n)) != float(np.mean(original))
    assert page.text_content("#count") == "1"
    assert _pixel(page, cell) == [255, 127, 14]  # drawn as an orange square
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
    before = _redraws(page)
    page.click("#undo")
    page.wait_for_function(f"Number(document.body.dataset.redrawn) > {before}")
    assert explorer.layout == (site,)
    _click_cell(page, int(explorer.problem.map.site_cells([placed[1]["id"]])[0]))
    page.click("#export")
    page.wait_for_function("document.getElementById('exported').dataset.files !== undefined")
    files = json.loads(page.get_attribute("#exported", "data-files"))
    assert files == [str(server.out_dir / "landmarks.yaml"), str(server.out_dir / "landmarks.csv")]
    assert_same_layout_format(server.out_dir, place_output)
    page.screenshot(path=str(shots / "explore-exported.png"))


def test_hover_shows_confusions_and_suggest_lists_five(page, explorer, tmp_path):
    shots = Path(os.environ.get("LMPLACE_SCREENSHOTS", tmp_path))
    page.select_option("#heading", "0")  # one heading: hover picks that state
    states = explorer.problem.uniqueness.states
    u_n = explorer.session.u_n
    heading0 = np.flatnonzero(states.heading_index == 0)
    row = int(heading0[np.argmin(u_n[heading0])])  # the most ambiguous state facing east
    cell = int(page.evaluate(f"window.lmplace.map.stateCells[{row}]"))
    x, y = page.evaluate(f"window.lmplace.cellCentre({cell})")
    box = page.locator("#overlay").bounding_box()
    page.mouse.move(box["x"] + x, box["y"] + y)
    page.wait_for_selector("#hover-un")
    conf = explorer.confusions(row)
    assert page.text_content("#hover-un") == f"{conf['u_n']:.4f}"
    assert page.locator("#hover tr").count() == len(conf["confused_with"]) > 0
    drawn = page.evaluate("""(() => { const c = document.getElementById('overlay');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; })()""")
    assert drawn > 50  # arrows to the states it is confused with
    page.screenshot(path=str(shots / "explore-hover.png"))
    page.click("#suggest")
    page.wait_for_selector("#suggestions li")
    items = page.locator("#suggestions li")
    assert items.count() == 5
    best, _ = explorer.session.best_candidate(explorer.problem.objective)
    assert int(items.nth(0).get_attribute("data-site")) == best
    before = _redraws(page)
    items.nth(0).click()  # a suggestion is one click away
    page.wait_for_function(f"Number(document.body.dataset.redrawn) > {before}")
    assert explorer.layout == (best,)


def test_pages_follow_each_other_and_auto_shows_progress(page, client, explorer):
    # another user adds a landmark through the API: this page follows within its poll period
    site = int(explorer.problem.candidates.ids[25])
    before = _redraws(page)
    assert client.json("POST", "/api/landmarks", {"site": site})[0] == 200
    page.wait_for_function(f"Number(document.body.dataset.redrawn) > {before}", timeout=10000)
    assert page.text_content("#count") == "1"
    assert _avg(page) == float(np.mean(explorer.session.u_n))
    # Auto, stopped from the page: the picks so far are kept and drawn
    page.click("#auto")
    page.wait_for_function("!document.getElementById('stop').disabled")
    page.click("#stop")
    page.wait_for_function("document.getElementById('progress').textContent.includes('stopped')",
                           timeout=60000)
    page.wait_for_function("!document.getElementById('auto').disabled")
    assert explorer.auto_status()["stopped_by"] == "user"
    page.wait_for_function(
        f"document.getElementById('count').textContent === '{len(explorer.layout)}'")
    assert len(explorer.layout) >= 2
    assert _avg(page) == float(np.mean(explorer.session.u_n))
