"""Regenerate the documentation's screenshots from the project's own commands.

- ``docs/figures/installer-sheet.png``: ``lmplace maps make office``, ``lmplace place … --count
  10 --beams 31 --max-range 8 --laser-resolution-deg 0.5``, ``lmplace sheet … --beams 31
  --max-range 8``; pages 1 and 3 of ``sheet.pdf`` rendered with ``pdftoppm -r 75``, side by side.
- ``docs/figures/explorer.png``: the explorer (``lmplace.explore``, what ``lmplace explore``
  serves) on the symmetric environment, 61 beams, 8 m: three greedy landmarks, landmark 2
  selected, Suggest pressed, the most ambiguous east-facing state hovered; headless Chromium,
  1280 × 640.
- ``docs/figures/explorer-reflector.png``: ``lmplace explore --sensor reflector`` on the same
  map with a coverage layout of ``lmplace place --sensor reflector --objective coverage
  --count 14``, the page's reflector layer, a place that is not covered hovered.

Every wait is on the page's ``lmplace:updated`` event or on the DOM, as in the tests. Needs
poppler-utils, Chromium and Playwright (``make system-deps``, the dev extra). Run from the
project root::

    python benchmarks/docs_screenshots.py [--out docs/figures] [--only sheet,explorer,reflector]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lmplace.cli import main  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
WAIT_MS = 900_000  # a guard on a loaded machine, not a timing: every wait ends on an event

ARM = """() => { window.__settled = new Promise((resolve) => {
  const on = (e) => { if (e.detail.pending === 0) {
    document.removeEventListener('lmplace:updated', on); resolve(e.detail); } };
  document.addEventListener('lmplace:updated', on); }); }"""


def _run(args: list[str]) -> None:
    if main(args) != 0:
        raise SystemExit(f"lmplace {' '.join(args)} failed")


def _small_png(image, path: Path) -> None:
    """A palette PNG (the docs keep their pictures small)."""
    image.convert("RGB").quantize(colors=256, dither=0).save(path, optimize=True)
    print(f"wrote {path} ({path.stat().st_size // 1024} kB)")


def sheet_figure(out: Path, tmp: Path) -> None:
    from PIL import Image

    _run(["maps", "make", "office", "--out", str(tmp / "office")])
    map_yaml = tmp / "office" / "map.yaml"
    _run(["place", str(map_yaml), "--count", "10", "--beams", "31", "--max-range", "8",
          "--laser-resolution-deg", "0.5", "--out", str(tmp / "place"), "--quiet"])
    _run(["sheet", str(tmp / "place" / "landmarks.yaml"), "--map", str(map_yaml), "--beams",
          "31", "--max-range", "8", "--out", str(tmp / "sheet")])
    pages = []
    for page in (1, 3):
        stem = tmp / f"page{page}"
        subprocess.run(["pdftoppm", "-r", "75", "-f", str(page), "-l", str(page), "-png",
                        "-singlefile", str(tmp / "sheet" / "sheet.pdf"), str(stem)], check=True)
        pages.append(Image.open(f"{stem}.png").convert("RGB"))
    gap = 24
    height = max(p.height for p in pages)
    sheet = Image.new("RGB", (sum(p.width for p in pages) + gap, height), (200, 200, 200))
    x = 0
    for p in pages:
        sheet.paste(p, (x, 0))
        x += p.width + gap
    _small_png(sheet, out / "installer-sheet.png")


@contextmanager
def _served(state, tmp: Path):
    from lmplace.explore import make_server

    srv = make_server(state, tmp / "export", port=0)
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        yield srv.url
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(10)


@contextmanager
def _page(url: str):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 640})
        page.set_default_timeout(WAIT_MS)
        page.goto(url)
        page.wait_for_function("Number(document.body.dataset.redrawn) >= 1")
        try:
            yield page
        finally:
            browser.close()


def _settled(page, action) -> None:
    page.evaluate(ARM)
    action()
    page.evaluate("window.__settled")


def _screen(page, cell: int) -> tuple[float, float]:
    x, y = page.evaluate(f"window.lmplace.cellCentre({cell})")
    box = page.locator("#overlay").bounding_box()
    return box["x"] + x, box["y"] + y


def _symmetric(tmp: Path):
    from lmplace.maps import load_map

    _run(["maps", "make", "symmetric", "--out", str(tmp / "sym")])
    path = tmp / "sym" / "map.yaml"
    return path, load_map(path, working_resolution_m=0.5)


def _laser():
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    return LikelihoodFieldSensor(n_beams=61, max_range_m=8.0)


def explorer_figure(out: Path, tmp: Path) -> None:
    from lmplace.explore import build_explorer

    path, map_ = _symmetric(tmp)
    state = build_explorer(map_, _laser(), meta={"map": str(path), "working_resolution_m": 0.5})
    for _ in range(3):
        state.add(state.suggest(1)["candidates"][0]["site"])
    states = state.problem.uniqueness.states
    east = np.flatnonzero(states.heading_index == 0)
    row = int(east[np.argmin(state.session.u_n[east])])
    with _served(state, tmp) as url, _page(url) as page:
        _settled(page, lambda: page.select_option("#heading", "0"))
        _settled(page, lambda: page.locator("#landmarks li").nth(1).click())
        _settled(page, lambda: page.click("#suggest"))
        cell = int(page.evaluate(f"window.lmplace.map.stateCells[{row}]"))
        page.mouse.move(*_screen(page, cell))
        page.wait_for_selector("#hover-un")
        page.screenshot(path=str(tmp / "explorer.png"))
    from PIL import Image

    _small_png(Image.open(tmp / "explorer.png"), out / "explorer.png")


def reflector_figure(out: Path, tmp: Path) -> None:
    from lmplace.explore import build_explorer
    from lmplace.placement.landmarks import read_layout
    from lmplace.registry import get_registry

    path, map_ = _symmetric(tmp)
    _run(["place", str(path), "--sensor", "reflector", "--objective", "coverage",
          "--count", "14", "--out", str(tmp / "refl"), "--quiet"])
    layout = read_layout(tmp / "refl" / "landmarks.yaml")
    state = build_explorer(map_, _laser(), meta={"map": str(path), "working_resolution_m": 0.5},
                           reflector_sensor=get_registry().create("sensor", "reflector"))
    for r in layout.records:
        if r.id in {int(s) for s in state.problem.candidates.ids}:
            state.add(r.id)
    layer = state.reflector_layer
    report, _ = layer.evaluate((*state.existing_ids, *state.layout))
    bad = np.flatnonzero(~report.covered)
    place = int(bad[np.argmax(report.counts[bad])]) if len(bad) else 0
    cell = int(layer.cells[layer._cell_of_place[place]])
    with _served(state, tmp) as url, _page(url) as page:
        page.mouse.move(*_screen(page, cell))
        page.wait_for_selector("#hover-seen")
        page.screenshot(path=str(tmp / "explorer-reflector.png"))
    from PIL import Image

    _small_png(Image.open(tmp / "explorer-reflector.png"), out / "explorer-reflector.png")


FIGURES = {"sheet": sheet_figure, "explorer": explorer_figure, "reflector": reflector_figure}


def cli(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    parser.add_argument("--only", default=",".join(FIGURES))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.only.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            FIGURES[name](args.out, Path(tmp))
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())
