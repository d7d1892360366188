"""``lmplace sheet`` end to end: the HTML validates, renders in headless Chromium, exports."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.testing import write_ascii_map

ROWS = [
    "#############",
    "#.....#.....#",
    "#...........#",
    "#.....#.....#",
    "#.....#..#..#",
    "#############",
]
VOID = {"meta", "img", "br", "hr", "link", "input"}
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def placed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sheet")
    map_yaml = write_ascii_map(ROWS, tmp / "map" / "map.yaml", x0_m=1.0, y0_m=-2.0)
    assert main(["place", str(map_yaml), "--count", "3", "--beams", "21", "--max-range", "6",
                 "--out", str(tmp / "place")]) == 0
    return tmp, map_yaml


class Checker(HTMLParser):
    """Balanced tags, and what the test looks at: headings, images, sections, table rows."""

    def __init__(self):
        super().__init__()
        self.stack, self.errors = [], []
        self.images, self.sections, self.headings, self.rows = [], [], [], []
        self.doctype = None
        self._text = None

    def handle_decl(self, decl):
        self.doctype = decl

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs)
        if tag == "section":
            self.sections.append(attrs)
        if tag in ("h1", "h2", "th", "td"):
            self._text = [tag, ""]
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
            return
        self.stack.pop()
        if self._text and self._text[0] == tag:
            if tag in ("h1", "h2"):
                self.headings.append(self._text[1])
            else:
                self.rows.append(self._text[1])
            self._text = None

    def handle_data(self, data):
        if self._text:
            self._text[1] += data


def run_sheet(tmp, map_yaml, layout, name, *extra):
    out = tmp / name
    assert main(["sheet", str(layout), "--map", str(map_yaml), "--out", str(out),
                 "--beams", "21", "--max-range", "6", *extra]) == 0
    return out


def parse(path: Path) -> Checker:
    checker = Checker()
    checker.feed(path.read_text(encoding="utf-8"))
    checker.close()
    assert not checker.errors and not checker.stack, (checker.errors, checker.stack)
    return checker


def test_sheet_html_validates_and_lists_every_landmark(placed):
    tmp, map_yaml = placed
    layout = yaml.safe_load((tmp / "place" / "landmarks.yaml").read_text())
    out = run_sheet(tmp, map_yaml, tmp / "place" / "landmarks.yaml", "sheet")
    html = parse(out / "sheet.html")
    assert html.doctype.lower() == "doctype html"
    assert html.headings[0] == "Landmark installation sheet"
    n = len(layout["landmarks"])
    assert [s.get("id") for s in html.sections if s.get("class") == "landmark"] == \
        [f"landmark-{i}" for i in range(1, n + 1)]
    assert [h for h in html.headings if h.split()[-1].isdigit()] == \
        [f"Landmark {i}" for i in range(1, n + 1)]
    assert len(html.images) == n + 1
    overview, *crops = html.images  # self-contained: the plan an SVG, the crops PNG
    assert overview["src"].startswith("data:image/svg+xml;base64,") and overview.get("alt")
    svg = base64.b64decode(overview["src"].split(",", 1)[1])
    assert b"<svg" in svg[:400]
    # walls and landmarks are vectors; the pale floor under them is one unsmoothed image at
    # the map's native resolution (not the working grid's blocks)
    images = re.findall(rb"<image [^>]*>", svg)
    assert len(images) == 1 and b"image-rendering:pixelated" in images[0]
    assert b'width="65" height="30"' in images[0]  # the 13 x 6 plan at 0.1 m: 65 x 30 px
    assert svg.count(b"<path") > 5
    for img in crops:
        assert img["src"].startswith("data:image/png;base64,") and img.get("alt")
        assert base64.b64decode(img["src"].split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    for entry in layout["landmarks"]:
        m = entry["mount"]
        assert f"x = {m['x']:.3f} m, y = {m['y']:.3f} m" in html.rows
    assert "tolerance" not in html.rows  # the layout has none: the row is left out
    assert sum(r.startswith("along the wall, ") for r in html.rows) == 2 * n
    for name in ("markers.yaml", "markers.json", "mount_mask.yaml", "mount_mask.pgm",
                 "landmarks.geojson", "figures/overview.svg", "figures/landmark-1.png",
                 "sheet.pdf"):
        assert (out / name).is_file(), name


def test_old_layout_gets_mounts_and_tolerance_is_shown(placed):
    tmp, map_yaml = placed
    doc = yaml.safe_load((tmp / "place" / "landmarks.yaml").read_text())
    old = {"landmarks": [{"x": e["x"], "y": e["y"], "tolerance_m": 0.25}
                         for e in doc["landmarks"]]}
    path = tmp / "old.yaml"
    path.write_text(yaml.safe_dump(old))
    out = run_sheet(tmp, map_yaml, path, "sheet-old")
    html = parse(out / "sheet.html")
    assert html.rows.count("tolerance") == len(old["landmarks"])
    assert "± 0.25 m along the wall" in html.rows
    for entry in doc["landmarks"]:  # same map, sensor and options: the same mounts
        m = entry["mount"]
        assert f"x = {m['x']:.3f} m, y = {m['y']:.3f} m" in html.rows


def test_sheet_bad_layout_is_one_line(placed, capsys):
    tmp, map_yaml = placed
    path = tmp / "far.yaml"
    path.write_text("landmarks:\n  - {x: 100.0, y: 0.0}\n")
    assert main(["sheet", str(path), "--map", str(map_yaml), "--out", str(tmp / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "far.yaml" in err[0] and "landmarks[0]" in err[0]


def test_sheet_renders_in_headless_chromium(placed):
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"{CHROMIUM} is absent (make system-deps installs Debian's chromium)")
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright is not installed (pip install -e .[dev])")
    tmp, map_yaml = placed
    out = run_sheet(tmp, map_yaml, tmp / "place" / "landmarks.yaml", "sheet-shot")
    shot = tmp / "sheet.png"
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 1300})
            page.goto((out / "sheet.html").resolve().as_uri())
            loaded = page.evaluate("Array.from(document.images).map(i => i.complete && "
                                   "i.naturalWidth > 0)")
            assert loaded and all(loaded)
            box = page.locator("#landmark-1").bounding_box()
            assert box and box["width"] > 500 and box["height"] > 200
            overview = page.locator(".overview img").bounding_box()
            assert overview["width"] > 800  # the plan spans the page
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    from PIL import Image

    with Image.open(shot) as im:
        pixels = np.asarray(im.convert("RGB"))
    assert pixels.shape[0] > 1300  # the whole page: overview, summary and every card
    # the page is not blank: dark map walls, white paper, orange stripes all present
    dark = (pixels.sum(axis=2) < 100).mean()
    white = (pixels.min(axis=2) > 240).mean()
    orange = ((pixels[..., 0] > 200) & (pixels[..., 1] > 100) & (pixels[..., 1] < 170)
              & (pixels[..., 2] < 80)).sum()
    assert 0.005 < dark < 0.5 and white > 0.3 and orange > 100
    if shutil.which("chromium"):
        out_shot = Path(__file__).resolve().parents[2] / ".pytest_cache" / "sheet.png"
        out_shot.parent.mkdir(exist_ok=True)
        shutil.copy(shot, out_shot)  # for a person to look at


def pdf_size_pts(path: Path) -> tuple[float, float]:
    if shutil.which("pdfinfo") is None:
        pytest.skip("pdfinfo is absent: apt-get install poppler-utils (make system-deps)")
    info = subprocess.run(["pdfinfo", str(path)], check=True, capture_output=True,
                          text=True).stdout
    w, h = re.search(r"Page size:\s+([\d.]+) x ([\d.]+) pts", info).groups()
    return tuple(sorted((float(w), float(h))))  # the plan may be a landscape page


def test_sheet_pdf_paper_sizes_and_no_pdf(placed, capsys):
    tmp, map_yaml = placed
    layout = tmp / "place" / "landmarks.yaml"
    a4 = run_sheet(tmp, map_yaml, layout, "sheet-a4")
    assert (a4 / "sheet.pdf").read_bytes()[:5] == b"%PDF-"
    assert pdf_size_pts(a4 / "sheet.pdf") == pytest.approx((595.4, 841.7), abs=1)
    letter = run_sheet(tmp, map_yaml, layout, "sheet-letter", "--paper", "Letter")
    assert pdf_size_pts(letter / "sheet.pdf") == pytest.approx((612, 792), abs=1)
    none = run_sheet(tmp, map_yaml, layout, "sheet-none", "--no-pdf")
    assert (none / "sheet.html").is_file() and not (none / "sheet.pdf").exists()
    capsys.readouterr()
    assert main(["sheet", str(layout), "--map", str(map_yaml), "--out", str(tmp / "bad"),
                 "--paper", "a3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--paper" in err[0] and "a4" in err[0]


def test_a_reflector_layout_gets_reflector_cards(placed, capsys):
    """``place --sensor reflector --objective coverage`` then ``sheet``: one card per reflector
    with its point, the way it faces and its mounting height; no stripe, in the HTML and the
    PDF."""
    tmp, map_yaml = placed
    out = tmp / "refl-place"
    assert main(["place", str(map_yaml), "--sensor", "reflector", "--objective", "coverage",
                 "--min-visible", "3", "--out", str(out)]) == 0
    layout = yaml.safe_load((out / "landmarks.yaml").read_text())
    n = len(layout["landmarks"])
    assert n >= 3 and layout["sensor"].startswith("reflector")
    sheet = run_sheet(tmp, map_yaml, out / "landmarks.yaml", "refl-sheet",
                      "--laser-resolution-deg", "1")
    assert "size stripes of tape, not reflectors; the layout's reflectors kept" in \
        " ".join(capsys.readouterr().out.split())
    html = parse(sheet / "sheet.html")
    assert html.headings[0] == "Reflector installation sheet"
    assert [h for h in html.headings if h.split()[-1].isdigit()] == \
        [f"Reflector {i}" for i in range(1, n + 1)]
    assert html.rows.count("mounting height") == n and html.rows.count("faces") == n
    for entry in layout["landmarks"]:
        m = entry["mount"]
        assert f"x = {m['x']:.3f} m, y = {m['y']:.3f} m" in html.rows
        assert f"{m['height_m']:.2f} m above the floor (reflector centre, the scanner's " \
            "plane)" in html.rows
    text = " ".join(html.rows)
    assert "stripe" not in text and "tape both faces" not in text
    geo = json.loads((sheet / "landmarks.geojson").read_text())
    points = [f for f in geo["features"] if f["geometry"]["type"] == "Point"]
    assert [p["geometry"]["coordinates"] for p in points] == \
        [pytest.approx([e["mount"]["x"], e["mount"]["y"]]) for e in layout["landmarks"]]
    if shutil.which("pdftotext"):
        pdf = subprocess.run(["pdftotext", "-layout", str(sheet / "sheet.pdf"), "-"],
                             capture_output=True, text=True, check=True).stdout
        assert "All reflectors" in pdf and "Reflector 1" in pdf and "mounting height" in pdf
        assert "stripe" not in pdf
