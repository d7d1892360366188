"""The printable sheet: vector walls, pages that fit the paper, yawed maps (docs/installing.md).

The layouts here carry their mount points (faces of the native map picked by hand), so no
placement problem is built: what is tested is the sheet itself. The PDF is rendered to PNG with
poppler's ``pdftoppm`` and read back with ``pdftotext`` (Debian poppler-utils, installed by
``make system-deps``).
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lmplace.maps.grid import OCCUPIED, UNKNOWN, OccupancyGrid, OccupancyGridMap
from lmplace.placement.landmarks import LandmarkRecord, Layout
from lmplace.placement.mounts import SIDE_NORMALS, MountPoint, _face_centre, exposed_faces
from lmplace.placement.sheet import (
    CARDS_PER_PAGE,
    PAGE_MARGIN_IN,
    PAPER_IN,
    _crop_axes,
    _facts,
    _figure,
    _table_pages,
    build_sheet,
    cell_outlines,
    sheet_pages,
    write_pdf,
)
from lmplace.types import Raster

NATIVE_M = 0.05
ORIGIN = (-3.0, 1.5)


def building_cells() -> np.ndarray:
    """A 9 m × 6 m floor at 0.05 m: two rooms, a door, a pillar, unknown outside."""
    cells = np.full((130, 190), UNKNOWN, dtype=np.int8)
    cells[5:125, 5:185] = 0
    cells[5:9, 5:185] = cells[121:125, 5:185] = OCCUPIED
    cells[5:125, 5:9] = cells[5:125, 181:185] = OCCUPIED
    cells[5:125, 95:98] = OCCUPIED  # the dividing wall
    cells[55:75, 95:98] = 0  # its door
    cells[30:40, 40:50] = OCCUPIED  # a pillar
    return cells


def building(yaw_rad: float = 0.0) -> OccupancyGridMap:
    cells = building_cells()
    grid = OccupancyGrid(cells, Raster(*ORIGIN, yaw_rad, NATIVE_M, *cells.shape))
    return OccupancyGridMap(grid, working_resolution_m=0.5)


def mounts_on(map_, n: int) -> list[MountPoint]:
    """``n`` mount points on exposed faces spread over the map (same faces for any yaw)."""
    grid = map_.grid
    r = grid.raster
    rows, cols, sides = exposed_faces(grid.cells, 0, r.rows, 0, r.cols)
    pick = np.linspace(0, len(rows) - 1, n).round().astype(int)
    c, s = math.cos(r.yaw_rad), math.sin(r.yaw_rad)
    out = []
    for k in pick:
        p = r.to_map(_face_centre(rows[k], cols[k], sides[k]) * r.resolution_m)
        nx, ny = SIDE_NORMALS[sides[k]]
        out.append(MountPoint(int(k), float(p[0]), float(p[1]), c * nx - s * ny,
                              s * nx + c * ny, 0.3, 0.3, 0.1, 50, 0.5, 4.0))
    return out


def layout_of(mounts) -> Layout:
    records = [LandmarkRecord(m.site_id, m.x_m, m.y_m, k + 1, 0.01, m)
               for k, m in enumerate(mounts)]
    return Layout(records, {"map": "building"}, "test-layout.yaml")


@pytest.fixture(scope="module")
def sheet13():
    map_ = building()
    return build_sheet(map_, layout_of(mounts_on(map_, 13)))


# -- vector walls ----------------------------------------------------------------------------

def winding_numbers(verts, codes, points) -> np.ndarray:
    """The slow obvious reference: the winding number of a compound path about each point
    (the sum over its loops of the signed crossings of a ray to +x)."""
    w = np.zeros(len(points), dtype=int)
    starts = np.flatnonzero(codes == 1)
    for s0, s1 in zip(starts, [*starts[1:], len(codes)][:len(starts)], strict=True):
        loop = verts[s0:s1 - 1]  # the CLOSEPOLY vertex repeats the first
        for (x0, y0), (x1, y1) in zip(loop, np.roll(loop, -1, axis=0), strict=True):
            for k, (px, py) in enumerate(points):
                if (y0 <= py < y1 or y1 <= py < y0) and \
                        x0 + (py - y0) * (x1 - x0) / (y1 - y0) > px:
                    w[k] += 1 if y1 > y0 else -1
    return w


def inside_path(path, point) -> bool:
    """Even-odd over the loops of a compound path (``Path.contains_point`` takes the union of
    its subpaths, so it sees no holes)."""
    from matplotlib.path import Path

    return sum(Path(p, closed=True).contains_point(point)
               for p in path.to_polygons(closed_only=True)) % 2 == 1


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.integers(1, 12), st.integers(0, 2 ** 31 - 1))
def test_cell_outlines_wind_once_round_every_true_cell(rows, cols, seed):
    mask = np.random.default_rng(seed).random((rows, cols)) < 0.5
    verts, codes = cell_outlines(mask)
    r, c = np.mgrid[0:rows, 0:cols]
    centres = np.stack([c.ravel() + 0.5, r.ravel() + 0.5], 1)
    assert np.array_equal(winding_numbers(verts, codes, centres).reshape(mask.shape),
                          mask.astype(int))
    # what a renderer fills (nonzero rule): the true cells, and nothing else
    from matplotlib.path import Path

    path = Path(verts, codes)
    assert [inside_path(path, p) for p in centres] == mask.ravel().tolist()
    # no vertex in the middle of a straight run
    for s0 in np.flatnonzero(codes == 1):
        s1 = s0 + int(np.argmax(codes[s0:] == 79))
        loop = verts[s0:s1]
        d = np.diff(np.vstack([loop, loop[:1]]), axis=0)
        assert not np.any(np.all(d == np.roll(d, 1, axis=0), axis=1))


def test_a_straight_wall_is_four_vertices():
    cells = np.zeros((20, 200), dtype=bool)
    cells[5:9, 5:185] = True  # a wall 180 pixels long
    verts, codes = cell_outlines(cells)
    assert codes.tolist() == [1, 2, 2, 2, 79]
    assert sorted(map(tuple, verts[:4].tolist())) == [(5, 5), (5, 9), (185, 5), (185, 9)]
    walls = building_cells() == OCCUPIED  # outer ring, dividing wall with a door, a pillar
    verts, codes = cell_outlines(walls)
    assert len(verts) < 40  # a few per wall, not one per pixel


# -- the PDF ---------------------------------------------------------------------------------

def content_bbox_in(fig):
    """The figure's drawn content (clipped artists clipped) in inches."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    box = fig.get_tightbbox(canvas.get_renderer())  # inches
    return box.x0, box.y0, box.x1, box.y1


@pytest.mark.parametrize("paper", sorted(PAPER_IN))
def test_every_page_keeps_inside_its_margins(sheet13, paper):
    pages = sheet_pages(sheet13, paper)
    n = len(sheet13.entries)
    assert len(pages) == 1 + 1 + math.ceil(n / CARDS_PER_PAGE)
    for k, fig in enumerate(pages):
        w, h = fig.get_size_inches()
        assert sorted((w, h)) == sorted(PAPER_IN[paper])
        x0, y0, x1, y1 = content_bbox_in(fig)
        tol = 0.02
        assert x0 >= PAGE_MARGIN_IN - tol and y0 >= PAGE_MARGIN_IN - tol, (k, x0, y0)
        assert x1 <= w - PAGE_MARGIN_IN + tol and y1 <= h - PAGE_MARGIN_IN + tol, (k, x1, y1)


def test_the_table_takes_as_few_pages_as_needed(sheet13):
    many = type(sheet13)(sheet13.map, sheet13.layout, sheet13.entries * 7)  # 91 rows
    for paper in PAPER_IN:
        pages = _table_pages(many, paper)
        per_page = len([t for t in pages[0].texts if re.fullmatch(r"\d+", t.get_text())])
        assert per_page > 40  # one landmark per line, many lines per page
        assert len(pages) == math.ceil(91 / per_page)


def pdf_tools():
    for tool in ("pdftoppm", "pdftotext"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is absent: apt-get install poppler-utils (make system-deps)")


def render_pages(pdf, dpi=40):
    from PIL import Image

    subprocess.run(["pdftoppm", "-r", str(dpi), "-png", str(pdf), str(pdf.with_suffix(""))],
                   check=True, capture_output=True, timeout=600)
    pages = []
    for png in sorted(pdf.parent.glob(f"{pdf.stem}-*.png"),
                      key=lambda p: int(p.stem.split("-")[-1])):
        with Image.open(png) as im:
            pages.append(np.asarray(im.convert("L")))
    return pages


@pytest.mark.parametrize("paper", sorted(PAPER_IN))
def test_pdf_renders_without_anything_cut_off_and_lists_every_landmark(sheet13, tmp_path,
                                                                       paper):
    pdf_tools()
    pdf = write_pdf(sheet13, tmp_path / "sheet.pdf", paper=paper)
    dpi = 40
    pages = render_pages(pdf, dpi)
    n = len(sheet13.entries)
    assert len(pages) == 2 + math.ceil(n / CARDS_PER_PAGE)
    band = int((PAGE_MARGIN_IN - 0.1) * dpi)
    for k, px in enumerate(pages):
        h, w = px.shape
        assert sorted((w, h)) == sorted(round(v * dpi) for v in PAPER_IN[paper])
        edges = np.concatenate([px[:band].ravel(), px[-band:].ravel(), px[:, :band].ravel(),
                                px[:, -band:].ravel()])
        assert edges.min() >= 250, f"page {k + 1}: something drawn into the margin"
        assert (px < 128).mean() > 0.002, f"page {k + 1} is blank"
    # the first page is the plan, not a title above white: walls in its lower half too
    first = pages[0]
    assert (first[first.shape[0] // 2:] < 64).mean() > 0.005
    text = subprocess.run(["pdftotext", "-layout", "-f", "2", "-l", "2", str(pdf), "-"],
                          check=True, capture_output=True, text=True).stdout
    listed = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) > 3 and parts[0].isdigit():
            listed[int(parts[0])] = (float(parts[1]), float(parts[2]))
    assert sorted(listed) == list(range(1, n + 1))
    for e in sheet13.entries:
        assert listed[e.number] == pytest.approx((e.mount.x_m, e.mount.y_m), abs=1e-3)


# -- yawed maps ------------------------------------------------------------------------------

def crop_arrow(sheet, entry):
    """The normal's arrow drawn on a card's crop: its direction in the plot's (x, y)."""
    fig = _figure(3, 3)
    ax = fig.add_axes((0, 0, 1, 1))
    _crop_axes(ax, sheet, entry, 2.0)
    arrows = [a for a in ax.texts if hasattr(a, "xyann") and a.arrow_patch is not None]
    assert len(arrows) == 1
    (x1, y1), (x0, y0) = arrows[0].xy, arrows[0].xyann
    return math.atan2(y1 - y0, x1 - x0), ax


@pytest.mark.parametrize("yaw_rad", [math.pi, 0.7, -2.0])
def test_a_yawed_map_gives_the_same_cards(sheet13, yaw_rad):
    yawed = building(yaw_rad)
    # the same wall faces, in the yawed map frame: p' = o + R(yaw) (p - o)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    moved = []
    for e in sheet13.entries:
        m = e.mount
        dx, dy = m.x_m - ORIGIN[0], m.y_m - ORIGIN[1]
        moved.append(MountPoint(m.site_id, ORIGIN[0] + c * dx - s * dy,
                                ORIGIN[1] + s * dx + c * dy, c * m.normal_x - s * m.normal_y,
                                s * m.normal_x + c * m.normal_y, m.height_m, m.width_m,
                                m.stripe_height_m, m.beams, m.range_min_m, m.range_max_m))
    sheet = build_sheet(yawed, layout_of(moved))
    for a, b in zip(sheet13.entries, sheet.entries, strict=True):
        assert b.ends is not None, f"landmark {b.number} not on a wall face of the yawed map"
        for ea, eb in zip(a.ends, b.ends, strict=True):
            assert eb.kind == ea.kind
            assert eb.distance_m == pytest.approx(ea.distance_m, abs=1e-9)
        assert b.stripe_offset_m == pytest.approx(a.stripe_offset_m, abs=1e-9)
        # the arrow on the card points where the text says the wall faces
        facts = dict(_facts(sheet, b))
        yaw_text = math.radians(float(re.match(r"yaw (-?[\d.]+)°", facts["wall faces"])[1]))
        angle, ax = crop_arrow(sheet, b)
        assert math.remainder(angle - yaw_text, 2 * math.pi) == pytest.approx(0, abs=2e-3)
        assert math.remainder(angle - b.mount.yaw_rad, 2 * math.pi) == pytest.approx(0,
                                                                                   abs=1e-9)
        # the crop is centred on the mount point, in the map frame
        assert np.mean(ax.get_xlim()) == pytest.approx(b.mount.x_m)
        assert np.mean(ax.get_ylim()) == pytest.approx(b.mount.y_m)


def test_the_plan_of_a_yawed_map_is_drawn_in_the_map_frame():
    yaw = math.pi / 2
    map_ = building(yaw)
    sheet = build_sheet(map_, layout_of(mounts_on(map_, 3)))
    fig = sheet_pages(sheet, "a4")[0]
    ax = fig.axes[0]
    walls = [c for c in ax.collections if c.get_label() == "walls"]
    assert np.allclose(walls[0].get_facecolor()[0][:3], 0.0667, atol=0.01)
    assert walls
    xy = np.concatenate([p.vertices for p in walls[0].get_paths()])
    # rotated by 90°: the 9 m side runs along y, the 6 m side along x
    assert np.ptp(xy[:, 1]) == pytest.approx(9.0, abs=0.01)
    assert np.ptp(xy[:, 0]) == pytest.approx(6.0, abs=0.01)
    xmin, ymin, xmax, ymax = map_.grid.raster.bounds()
    assert xy[:, 0].min() >= xmin - 1e-9 and xy[:, 0].max() <= xmax + 1e-9
    paths = walls[0].get_paths()
    for m in (e.mount for e in sheet.entries):  # every mount lies on a drawn wall's face
        p, n = np.array([m.x_m, m.y_m]), np.array([m.normal_x, m.normal_y])
        behind, ahead = p - 0.3 * NATIVE_M * n, p + 0.3 * NATIVE_M * n
        assert any(inside_path(path, behind) for path in paths)
        assert not any(inside_path(path, ahead) for path in paths)


def _yawed_copy(path, yaw_rad, tmp_path):
    import yaml

    doc = yaml.safe_load(path.read_text())
    doc["origin"] = [doc["origin"][0], doc["origin"][1], float(doc["origin"][2]) + yaw_rad]
    doc["image"] = str(path.parent / doc["image"])
    out = tmp_path / f"yawed-{path.stem}.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


@pytest.mark.parametrize("name", ["intel/intel_res0.05.yaml", "tb3-world/map.yaml",
                                  "nav2-depot/depot.yaml"])
def test_a_yawed_copy_of_each_shared_map_sheets_identically(shared_data, tmp_path, name):
    """The same wall faces on a copy of the map whose YAML origin yaw is turned by 3.14 rad:
    every card's wall ends (kind and distance) and stripe offset are the unyawed ones, and the
    plan's walls are the unyawed ones turned about the origin."""
    from lmplace.maps import load_map

    path = shared_data / "maps" / name
    plain = load_map(path, working_resolution_m=0.5)
    yawed = load_map(_yawed_copy(path, 3.14, tmp_path), working_resolution_m=0.5)
    assert yawed.grid.raster.yaw_rad == pytest.approx(plain.grid.raster.yaw_rad + 3.14)
    a = build_sheet(plain, layout_of(mounts_on(plain, 25)))
    b = build_sheet(yawed, layout_of(mounts_on(yawed, 25)))
    assert sum(e.ends is not None for e in a.entries) == 25
    for ea, eb in zip(a.entries, b.entries, strict=True):
        assert eb.ends is not None
        for x, y in zip(ea.ends, eb.ends, strict=True):
            assert y.kind == x.kind
            assert y.distance_m == pytest.approx(x.distance_m, abs=1e-6)
        assert eb.stripe_offset_m == pytest.approx(ea.stripe_offset_m, abs=1e-6)
        # the mount turned about the origin with the raster
        ra, rb = plain.grid.raster, yawed.grid.raster
        assert np.allclose(rb.to_local([eb.mount.x_m, eb.mount.y_m]),
                           ra.to_local([ea.mount.x_m, ea.mount.y_m]), atol=1e-9)


def test_many_notes_never_push_the_plan_off_the_page(sheet13):
    noisy = type(sheet13)(sheet13.map, sheet13.layout, sheet13.entries,
                          notes=[f"landmark {k}: a long note about this landmark's mount, "
                                 "repeated to fill the page" for k in range(200)])
    fig = sheet_pages(noisy, "letter")[0]
    x0, y0, x1, y1 = content_bbox_in(fig)
    w, h = fig.get_size_inches()
    assert y0 >= PAGE_MARGIN_IN - 0.02 and y1 <= h - PAGE_MARGIN_IN + 0.02
    assert fig.axes[0].get_position().height * h > 0.4 * h  # the plan keeps most of the page
    assert any("more lines of notes" in t.get_text() for t in fig.texts)


def _luminance(rgb) -> float:
    """WCAG relative luminance of an sRGB colour in 0..1."""
    c = np.asarray(rgb, dtype=float)[:3]
    c = np.where(c <= 0.03928, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2])


def test_wall_end_distance_labels_stand_out_over_black_walls(sheet13):
    """Each crop's wall-end label, rendered: the most common colour inside its box (the box,
    whatever lies under it: often a black wall) against its text colour reaches WCAG's 4.5:1
    (70 % white behind tab:purple gave about 2:1 over a wall)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import to_rgb

    labelled = [e for e in sheet13.entries if e.ends is not None][:3]
    assert labelled
    for entry in labelled:
        fig = _figure(3, 3)
        ax = fig.add_axes((0, 0, 1, 1))
        _crop_axes(ax, sheet13, entry, 2.0)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        image = np.asarray(canvas.buffer_rgba())[..., :3] / 255.0
        height = image.shape[0]
        labels = [t for t in ax.texts if re.match(r"[LR] \d", t.get_text())]
        assert len(labels) == 2
        for label in labels:
            box = label.get_bbox_patch().get_window_extent()
            x0, x1 = int(box.x0) + 1, int(box.x1) - 1
            y0, y1 = height - int(box.y1) + 1, height - int(box.y0) - 1
            patch = image[max(y0, 0):y1, max(x0, 0):x1].reshape(-1, 3)
            if len(patch) == 0:  # clipped out of the crop
                continue
            colours, counts = np.unique(np.round(patch, 2), axis=0, return_counts=True)
            background = colours[np.argmax(counts)]
            lighter, darker = sorted((_luminance(background),
                                      _luminance(to_rgb(label.get_color()))), reverse=True)
            assert (lighter + 0.05) / (darker + 0.05) >= 4.5, (label.get_text(), background)
