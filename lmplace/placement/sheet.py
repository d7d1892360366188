"""The installer's sheet: a printable PDF and an HTML page from a layout and its map
(docs/installing.md).

:func:`build_sheet` computes everything (mount points for layouts that lack them, the wall's ends
to the left and right of each mount on the native map) and returns a :class:`Sheet`;
:func:`write_sheet` writes ``sheet.pdf`` (:func:`sheet_pages`: a one-page vector overview plan,
a table of every landmark, four cards per A4/Letter page), ``sheet.html`` (self-contained: the
overview an embedded SVG, the crops PNG), the figures beside them, and the exports
(:mod:`lmplace.placement.exports`).

Every figure is drawn in the **map frame** (x right, y up) whatever the raster's yaw: the native
cells become paths through :meth:`Raster.to_map` (:func:`cell_outlines`: one compound path
per layer, each straight run of a wall's outline one segment), so mount points, normals and
the "faces yaw" of the text all agree with the picture.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lmplace.errors import InputError
from lmplace.placement.landmarks import LandmarkRecord, Layout
from lmplace.placement.mounts import MountOptions, MountPoint, WallEnd, mount_points, wall_ends

__all__ = ["Sheet", "SheetEntry", "build_sheet", "render_html", "write_sheet", "tolerance_of",
           "write_pdf", "sheet_pages", "sheet_images", "cell_outlines", "PAPER_IN",
           "PAGE_MARGIN_IN", "stripe_offset_m", "is_reflector_layout"]

CROP_HALF_M = 2.0


@dataclass(frozen=True)
class SheetEntry:
    """One landmark of the sheet: its number, record, mount and the wall's ends."""

    number: int
    record: LandmarkRecord
    mount: MountPoint | None
    ends: tuple[WallEnd, WallEnd] | None
    computed: bool  # the mount was computed here (the layout had none)
    reflector: bool = False  # a retro-reflector of a reflector layout, not a stripe of tape

    @property
    def installed(self) -> bool:
        return self.record.order == 0

    @property
    def stripe_offset_m(self) -> float:
        """Where the stripe's centre goes, metres to the installer's right of the mount point:
        0 unless a wall end is nearer than half the stripe; then slid to fit, or centred on the
        straight wall when the wall is shorter than the stripe. 0 for a reflector (it goes at
        its mount point)."""
        return 0.0 if self.reflector else stripe_offset_m(self.mount, self.ends)


def stripe_offset_m(mount: MountPoint | None, ends: tuple[WallEnd, WallEnd] | None) -> float:
    """Where the stripe's centre goes, metres to the installer's right of the mount point
    (:attr:`SheetEntry.stripe_offset_m`)."""
    if mount is None or ends is None:
        return 0.0
    half = 0.5 * mount.width_m
    left, right = ends[0].distance_m, ends[1].distance_m
    if left + right < 2 * half:
        return 0.5 * (right - left)
    return max(0.0, half - left) - max(0.0, half - right)


@dataclass
class Sheet:
    """A layout ready to print (:func:`build_sheet`)."""

    map: object
    layout: Layout
    entries: list[SheetEntry]
    title: str = "Landmark installation sheet"
    notes: list[str] = field(default_factory=list)
    reflector: bool = False  # the layout is a reflector scanner's (cards per reflector)

    @property
    def noun(self) -> str:
        """What the sheet installs: ``"Reflector"`` or ``"Landmark"``."""
        return "Reflector" if self.reflector else "Landmark"


def is_reflector_layout(layout: Layout) -> bool:
    """Whether ``layout`` was placed for a landmark-only reflector scanner (its ``sensor``
    key, written by ``lmplace place --sensor reflector``, names the reflector plugin)."""
    return str(layout.meta.get("sensor", "")).split("(")[0].strip() == "reflector"


def tolerance_of(record: LandmarkRecord) -> str | None:
    """The layout's tolerance for a landmark, as text (``None``: the layout has none)."""
    for key in ("tolerance_m", "tolerance"):
        if key in record.extra and record.extra[key] is not None:
            value = record.extra[key]
            if isinstance(value, str):  # from landmarks.csv
                try:
                    value = float(value)
                except ValueError:
                    pass
            if isinstance(value, (int, float)) and math.isfinite(value):
                return f"± {value:.2f} m along the wall"
            if isinstance(value, dict):
                return ", ".join(f"{k}: {v}" for k, v in value.items())
            return str(value)
    return None


def build_sheet(map_, layout: Layout, *, sensor=None, n_theta: int = 4,
                options: MountOptions | None = None, reflector: bool | None = None) -> Sheet:
    """Mount points and wall ends of every landmark of ``layout`` (already matched to ``map_``).

    Landmarks without a ``mount`` (older layouts, hand-written lists) get one computed from the
    ideal scans of ``sensor`` (default: ``likelihood-field`` with its defaults) and ``options``.
    ``reflector`` (default: :func:`is_reflector_layout`) makes reflector cards: the reflector's
    point, normal and mounting height, no stripe.
    """
    reflector = is_reflector_layout(layout) if reflector is None else bool(reflector)
    if getattr(map_, "grid", None) is None:
        raise InputError("the installer sheet needs an occupancy-grid map (ROS map YAML)",
                         source=getattr(map_, "source", None))
    records = layout.records
    missing = [r.id for r in records if r.mount is None]
    computed: dict[int, MountPoint | None] = {}
    notes = []
    if missing:
        from lmplace.registry import get_registry
        from lmplace.uniqueness import build_problem

        sensor = sensor or get_registry().create("sensor", "likelihood-field")
        problem = build_problem(map_, sensor, n_theta=n_theta)
        computed = dict(zip(missing, mount_points(problem, missing, options, strict=False),
                            strict=True))
        notes.append(f"{len(missing)} mount point(s) computed here (the layout had none), with "
                     f"height {(options or MountOptions()).height_m:g} m")
    entries = []
    for number, r in enumerate(records, start=1):
        mount = r.mount if r.mount is not None else computed.get(r.id)
        ends = wall_ends(map_.grid, mount) if mount is not None else None
        entries.append(SheetEntry(number, r, mount, ends, r.mount is None, reflector))
    bad = [e.number for e in entries if e.mount is None]
    if bad:
        notes.append(f"landmark(s) {', '.join(map(str, bad))}: no wall face seen by the sensor "
                     "(clutter); no mount point")
    if reflector:
        return Sheet(map_, layout, entries, title="Reflector installation sheet", notes=notes,
                     reflector=True)
    return Sheet(map_, layout, entries, notes=notes)


# -- vector walls ----------------------------------------------------------------------------

#: Matplotlib path codes (``matplotlib.path.Path``), here to keep the import lazy.
_MOVETO, _LINETO, _CLOSEPOLY = 1, 2, 79


def cell_outlines(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of the true cells of a boolean ``(rows, cols)`` mask as one compound path.

    Every cell side between a true cell and a false one (or the mask's edge) is a directed edge
    with the true cell on its left; the edges are chained into closed loops (outer contours
    counter-clockwise, holes clockwise) and each straight run becomes one segment. Filled with
    the nonzero (or even-odd) rule the path covers exactly the true cells: the winding number is
    1 inside them and 0 elsewhere, however the loops are split at cells that touch only by a
    corner. A straight wall of any length is 4 vertices; a whole floor's walls one path instead
    of thousands of rectangles (the sheet's overview, docs/installing.md).

    Returns ``(vertices, codes)``: ``(n, 2)`` float64 vertices in cell units (x = column,
    y = row, the cell ``(r, c)`` spans ``[c, c + 1] x [r, r + 1]``) and ``(n,)`` uint8
    ``matplotlib.path.Path`` codes (MOVETO, LINETO..., CLOSEPOLY per loop).
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {mask.shape}")
    rows, cols = mask.shape
    pad = np.zeros((rows + 2, cols + 2), dtype=bool)
    pad[1:-1, 1:-1] = mask
    inner = pad[1:-1, 1:-1]
    starts, ends = [], []
    # (neighbour that must be false, start corner, end corner), corners as (dx, dy) offsets
    for nb, (sx, sy), (ex, ey) in ((pad[:-2, 1:-1], (0, 0), (1, 0)),    # bottom side
                                   (pad[1:-1, 2:], (1, 0), (1, 1)),     # right side
                                   (pad[2:, 1:-1], (1, 1), (0, 1)),     # top side
                                   (pad[1:-1, :-2], (0, 1), (0, 0))):   # left side
        r, c = np.nonzero(inner & ~nb)
        starts.append(np.stack([c + sx, r + sy], 1))
        ends.append(np.stack([c + ex, r + ey], 1))
    start, end = np.concatenate(starts), np.concatenate(ends)
    if len(start) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.uint8)
    width = cols + 1
    start_key = start[:, 1] * width + start[:, 0]
    end_key = end[:, 1] * width + end[:, 0]
    order = np.argsort(start_key, kind="stable")
    first = np.searchsorted(start_key[order], end_key)  # an edge leaving where each one ends
    # at a corner two cells share diagonally two edges leave: the second goes to the other
    # edge that arrives there (any pairing keeps the winding numbers)
    taken = np.zeros(len(start), dtype=bool)
    nxt = np.empty(len(start), dtype=np.int64)
    for e in np.argsort(end_key, kind="stable"):
        k = first[e]
        if taken[order[k]]:
            k += 1
        taken[order[k]] = True
        nxt[e] = order[k]
    seen = np.zeros(len(start), dtype=bool)
    verts, codes = [], []
    for e0 in range(len(start)):
        if seen[e0]:
            continue
        loop = []
        e = e0
        while not seen[e]:
            seen[e] = True
            loop.append(e)
            e = nxt[e]
        p = start[loop].astype(np.float64)
        d = end[loop] - start[loop]
        keep = np.any(d != np.roll(d, 1, axis=0), axis=1)  # where the direction turns
        p = p[keep]
        verts.append(np.vstack([p, p[:1]]))
        codes.append(np.r_[_MOVETO, np.full(len(p) - 1, _LINETO), _CLOSEPOLY].astype(np.uint8))
    return np.concatenate(verts), np.concatenate(codes)


_FREE_COLOUR = "#eef2f6"
_UNKNOWN_COLOUR = "#d4d4d4"
_WALL_COLOUR = "#111111"


def _draw_walls(ax, grid, window=None, *, free: bool = True, unknown: bool = False,
                floor_image: bool = False) -> None:
    """The native map in the map frame: walls black vectors over a pale floor.

    Each layer is one compound path (:func:`cell_outlines`): unknown cells grey, free cells
    pale, the walls black on top. With ``floor_image`` the pale floor is instead one image at
    native resolution, drawn unsmoothed (``interpolation="none"``: a vector backend embeds the
    pixels as they are and scales them crisply) under the vector walls: on a scanned floor the
    free space's outline has more vertices than the walls (Intel: 20k against 16k), and it
    carries nothing the installer measures. ``window`` ``((x0, y0), (x1, y1))`` (map frame)
    limits the drawing to the raster cells that can appear in that box, whatever the yaw.
    """
    from matplotlib.collections import PathCollection
    from matplotlib.path import Path as MplPath

    from lmplace.maps.grid import FREE as FREE_CELL
    from lmplace.maps.grid import OCCUPIED as OCC_CELL

    r = grid.raster
    r0, r1, c0, c1 = 0, r.rows, 0, r.cols
    if window is not None:
        (wx0, wy0), (wx1, wy1) = window
        corners = r.to_local(np.array([[wx0, wy0], [wx1, wy0], [wx0, wy1], [wx1, wy1]]))
        lo, hi = corners.min(0) / r.resolution_m, corners.max(0) / r.resolution_m
        c0, c1 = max(0, int(math.floor(lo[0])) - 1), min(r.cols, int(math.ceil(hi[0])) + 1)
        r0, r1 = max(0, int(math.floor(lo[1])) - 1), min(r.rows, int(math.ceil(hi[1])) + 1)
        if c1 <= c0 or r1 <= r0:
            return
    cells = grid.cells[r0:r1, c0:c1]
    layers = []
    if unknown:
        layers.append((~np.isin(cells, (FREE_CELL, OCC_CELL)), _UNKNOWN_COLOUR, "unknown"))
    if free and floor_image:
        from matplotlib.colors import to_rgba

        from lmplace.maps.figures import raster_imshow

        rgba = np.zeros((*cells.shape, 4))
        rgba[cells == FREE_CELL] = to_rgba(_FREE_COLOUR)
        ox, oy = r.to_map(np.array([c0, r0]) * r.resolution_m)  # the window's first cell
        sub = dataclasses.replace(r, origin_x_m=float(ox), origin_y_m=float(oy),
                                  rows=cells.shape[0], cols=cells.shape[1])
        raster_imshow(ax, rgba, sub, interpolation="none", zorder=0.9, label="floor")
    elif free:
        layers.append((cells == FREE_CELL, _FREE_COLOUR, "free"))
    layers.append((cells == OCC_CELL, _WALL_COLOUR, "walls"))
    for mask, colour, label in layers:
        verts, codes = cell_outlines(mask)
        if not len(verts):
            continue
        local = (verts + [c0, r0]) * r.resolution_m
        path = MplPath(r.to_map(local), codes)
        # an edge of the face colour, a hair wide, closes the antialiasing seam between layers
        ax.add_collection(PathCollection([path], facecolors=colour, edgecolors=colour,
                                         linewidths=0.25, rasterized=False, label=label))


def _known_bounds(grid) -> tuple[float, float, float, float]:
    """Map-frame ``(xmin, ymin, xmax, ymax)`` of the mapped (free or occupied) native cells."""
    from lmplace.maps.grid import FREE as FREE_CELL
    from lmplace.maps.grid import OCCUPIED as OCC_CELL

    r = grid.raster
    known = np.isin(grid.cells, (FREE_CELL, OCC_CELL))
    if not known.any():
        return r.bounds()
    rows, cols = np.flatnonzero(known.any(1)), np.flatnonzero(known.any(0))
    res = r.resolution_m
    local = np.array([[cols[0], rows[0]], [cols[-1] + 1, rows[0]], [cols[0], rows[-1] + 1],
                      [cols[-1] + 1, rows[-1] + 1]], dtype=float) * res
    xy = r.to_map(local)
    lo, hi = xy.min(0), xy.max(0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def nice_length_m(span_m: float) -> float:
    """A 1, 2 or 5 × 10^k length near a fifth of ``span_m`` (a scale bar's)."""
    target = max(span_m, 1e-9) / 5
    k = math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * 10 ** k <= target:
            return m * 10 ** k
    return 10 ** k


def _scale_bar(ax, length_m: float, *, fontsize: float = 7) -> None:
    """A black-and-white bar of ``length_m`` (two halves) at the lower left of ``ax``."""
    from matplotlib.patches import Rectangle

    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    h = 0.012 * (y1 - y0) if (y1 - y0) > 0 else 0.1
    bx, by = x0 + 0.03 * (x1 - x0), y0 + 0.035 * (y1 - y0)
    half = 0.5 * length_m
    ax.add_patch(Rectangle((bx, by), half, h, fc="black", ec="black", lw=0.6, zorder=6))
    ax.add_patch(Rectangle((bx + half, by), half, h, fc="white", ec="black", lw=0.6, zorder=6))
    label = f"{length_m:g} m"
    ax.text(bx + length_m / 2, by + 1.6 * h, label, ha="center", va="bottom",
            fontsize=fontsize, zorder=6, bbox={"fc": "white", "ec": "none", "pad": 0.5,
                                               "alpha": 0.8})


def _north_arrow(ax, *, size: float = 0.07, fontsize: float = 7) -> None:
    """An arrow along the map frame's +y axis (the plan's up) at the upper right of ``ax``."""
    x, y = 0.95, 0.97 - size - 0.035
    ax.annotate("", xy=(x, y + size), xytext=(x, y), xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "color": "black", "lw": 1.2}, zorder=6)
    ax.text(x, y - 0.01, "map +y", transform=ax.transAxes, ha="center", va="top",
            fontsize=fontsize, zorder=6, bbox={"fc": "white", "ec": "none", "pad": 0.5,
                                               "alpha": 0.8})


def _figure(width_in: float, height_in: float):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in))


def _save(fig, fmt: str, dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    return buf.getvalue()


def _plan_axes(ax, sheet: Sheet, *, fontsize: float = 8) -> None:
    """The overview plan on ``ax``: vector walls, numbered mounts with their normals, scale bar
    and north arrow, all in the map frame."""
    grid = sheet.map.grid
    xmin, ymin, xmax, ymax = _known_bounds(grid)
    points = [[e.mount.x_m, e.mount.y_m] if e.mount is not None else [e.record.x, e.record.y]
              for e in sheet.entries]
    if points:
        pts = np.array(points)
        xmin, ymin = min(xmin, pts[:, 0].min()), min(ymin, pts[:, 1].min())
        xmax, ymax = max(xmax, pts[:, 0].max()), max(ymax, pts[:, 1].max())
    span = max(xmax - xmin, ymax - ymin, 1e-6)
    pad = 0.06 * span
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - 2 * pad, ymax + 2 * pad)  # room for the scale bar and the arrow
    ax.set_aspect("equal", adjustable="box")
    ax.set_xticks([])
    ax.set_yticks([])
    _draw_walls(ax, grid, floor_image=True)
    arrow = span / 40
    for e in sheet.entries:
        if e.mount is None:
            xy = np.array([e.record.x, e.record.y])
            ax.plot(*xy, "x", color="tab:red", ms=6, zorder=4)
            label_at = xy + np.array([0.0, 1.5 * arrow])
        else:
            xy = np.array([e.mount.x_m, e.mount.y_m])
            n = np.array([e.mount.normal_x, e.mount.normal_y])
            ax.annotate("", xy=xy + arrow * n, xytext=xy, zorder=4,
                        arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.0})
            ax.plot(*xy, "o", color="tab:green" if e.installed else "tab:orange", ms=4,
                    mec="black", mew=0.4, zorder=4)
            label_at = xy + 2.0 * arrow * n
        ax.text(*label_at, str(e.number), fontsize=fontsize, weight="bold", ha="center",
                va="center", zorder=5, bbox={"boxstyle": "circle,pad=0.15", "fc": "white",
                                             "ec": "black", "lw": 0.5})
    _scale_bar(ax, nice_length_m(xmax - xmin), fontsize=fontsize)
    _north_arrow(ax, fontsize=fontsize)


def overview_figure(sheet: Sheet, width_in: float = 10.0):
    """The whole native map as vectors, each mount numbered with its normal (map frame)."""
    xmin, ymin, xmax, ymax = _known_bounds(sheet.map.grid)
    aspect = (ymax - ymin + 1e-6) / (xmax - xmin + 1e-6)
    fig = _figure(width_in, max(3.0, min(1.4 * width_in, width_in * aspect)) + 0.5)
    ax = fig.add_axes((0.01, 0.01, 0.98, 0.98 - 0.4 / fig.get_figheight()))
    _plan_axes(ax, sheet)
    ax.set_title(f"{len(sheet.entries)} {sheet.noun.lower()}s, map frame (orange: to install, "
                 "green: "
                 "installed; arrow: the face's outward normal)", fontsize=9)
    return fig


_SVG_PATH_DATA = re.compile(rb' d="[^"]*"')
_SVG_LONG_NUMBER = re.compile(rb"(\d\.\d\d)\d+")


def overview_svg(sheet: Sheet) -> bytes:
    """The overview plan as SVG, its path coordinates cut to two decimals (under 0.01 pt,
    0.004 mm on the page; Matplotlib writes six, a third of the file on a scanned floor)."""
    svg = _save(overview_figure(sheet), "svg")
    return _SVG_PATH_DATA.sub(lambda m: _SVG_LONG_NUMBER.sub(rb"\1", m.group(0)), svg)


#: Text colour of a crop's wall-end distance labels: a dark purple (the ends' markers are
#: tab:purple), well above WCAG's 4.5:1 contrast on the labels' opaque white background.
WALL_END_LABEL_COLOUR = "#4b1d70"


def _wall_end_label(ax, xy, text: str, fontsize: float):
    """A wall-end distance label that stays legible over black walls: an opaque white box
    edged in the ends' purple, and a white halo round the glyphs (before: 70 % white behind
    tab:purple, grey and faint where the label lay over a wall)."""
    from matplotlib import patheffects

    return ax.text(*xy, text, fontsize=fontsize, color=WALL_END_LABEL_COLOUR, clip_on=True,
                   zorder=5, ha="center", va="bottom",
                   bbox={"fc": "white", "ec": "tab:purple", "lw": 0.5, "pad": 0.3,
                         "alpha": 1.0},
                   path_effects=[patheffects.withStroke(linewidth=2.0, foreground="white")])


def _crop_axes(ax, sheet: Sheet, entry: SheetEntry, half_m: float, *,
               fontsize: float = 7) -> None:
    """The map around one mount (map frame): stripe, normal, the wall's ends, a 1 m bar."""
    grid = sheet.map.grid
    m = entry.mount
    centre = np.array([m.x_m, m.y_m] if m is not None else [entry.record.x, entry.record.y])
    ax.set_xlim(centre[0] - half_m, centre[0] + half_m)
    ax.set_ylim(centre[1] - half_m, centre[1] + half_m)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xticks([])
    ax.set_yticks([])
    _draw_walls(ax, grid, (centre - half_m, centre + half_m), unknown=True)
    if m is not None:
        n = np.array([m.normal_x, m.normal_y])
        t = np.array([-n[1], n[0]])  # the installer's right, facing the wall
        c = centre + entry.stripe_offset_m * t
        if entry.reflector:  # the reflector, as wide as it is, on the face
            ax.plot(*(centre + 0.05 * n), "s", color="tab:orange", ms=7, mec="black", mew=0.6,
                    zorder=3, label=f"reflector {m.width_m:.2f} m")
        else:
            stripe = np.array([c - 0.5 * m.width_m * t, c + 0.5 * m.width_m * t]) + 0.03 * n
            ax.plot(stripe[:, 0], stripe[:, 1], "-", color="tab:orange", lw=4, alpha=0.9,
                    solid_capstyle="butt", zorder=3, label=f"stripe {m.width_m:.2f} m")
        ax.annotate("", xy=centre + 0.6 * n, xytext=centre, zorder=4,
                    arrowprops={"arrowstyle": "-|>", "color": "tab:blue", "lw": 1.5})
        ax.plot(*centre, "o", color="tab:red", ms=4, mec="black", mew=0.5, zorder=5)
        if entry.ends is not None:
            for side, end in zip(("L", "R"), entry.ends, strict=True):
                xy = np.array([end.x_m, end.y_m])
                ax.plot(*xy, "D", color="tab:purple", ms=3.5, zorder=5, clip_on=True)
                _wall_end_label(ax, xy + 0.12 * n, f"{side} {end.distance_m:.2f} m",
                                fontsize)
    else:
        ax.plot(*centre, "x", color="tab:red", ms=7, zorder=5)
    from matplotlib.patches import Rectangle

    bx, by = centre[0] - 0.92 * half_m, centre[1] - 0.92 * half_m
    ax.add_patch(Rectangle((bx, by), 1.0, 0.05 * half_m, fc="black", ec="black", lw=0.5,
                           zorder=6))
    ax.text(bx + 0.5, by + 0.07 * half_m, "1 m", fontsize=fontsize, ha="center", va="bottom",
            zorder=6, bbox={"fc": "white", "ec": "none", "pad": 0.3, "alpha": 0.8})


def crop_png(sheet: Sheet, entry: SheetEntry, half_m: float = CROP_HALF_M) -> bytes:
    """The map around one mount as a PNG (the HTML cards)."""
    fig = _figure(4.0, 4.0)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.9))
    _crop_axes(ax, sheet, entry, half_m, fontsize=8)
    ax.set_title(f"landmark {entry.number} (map frame, map +y up)", fontsize=10)
    return _save(fig, "png", dpi=100)


# -- HTML ------------------------------------------------------------------------------------

_CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #111; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
.meta { color: #444; font-size: 0.9em; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #999; padding: 0.2em 0.5em; text-align: left; }
th { background: #eee; }
img { max-width: 100%; }
.overview img { width: 100%; max-height: 95vh; object-fit: contain; }
.landmark { border: 1px solid #333; padding: 0.6em; margin: 1em 0; page-break-inside: avoid;
            break-inside: avoid; display: flex; gap: 1em; align-items: flex-start; }
.landmark img { width: 26em; }
.landmark h2 { margin-top: 0; }
.warn { color: #a00; }
@media print { .landmark { page-break-inside: avoid; } .overview img { max-height: 24cm; } }
"""


def _data_uri(name: str, data: bytes) -> str:
    mime = "image/svg+xml" if name.endswith(".svg") else "image/png"
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def _fmt_end(end: WallEnd) -> str:
    return f"{end.distance_m:.2f} m to {end.kind}"


def _reflector_facts(e: SheetEntry) -> list[tuple[str, str]]:
    """A reflector's card: where it goes, which way it faces, how high; no stripe."""
    m = e.mount
    rows = [("site", f"{e.record.id} (working cell centre {e.record.x:.2f}, {e.record.y:.2f})")]
    if e.installed:
        rows.append(("status", "already installed (kept)"))
    if m is None:
        rows.append(("mount", "none: no wall face here"))
        return rows
    rows += [
        ("reflector (map frame)", f"x = {m.x_m:.3f} m, y = {m.y_m:.3f} m"),
        ("faces", f"yaw {math.degrees(m.yaw_rad):.1f}° (normal {m.normal_x:+.3f}, "
                  f"{m.normal_y:+.3f}): its reflecting side towards the arrow"),
        ("mounting height", f"{m.height_m:.2f} m above the floor (reflector centre, the "
                            "scanner's plane)"),
        ("size", f"{m.width_m:.2f} m × {m.stripe_height_m:.2f} m (or the reflector you use: "
                 "its centre at the mount point)"),
    ]
    if e.ends is not None:
        rows += [("along the wall, left", _fmt_end(e.ends[0])),
                 ("along the wall, right", _fmt_end(e.ends[1]))]
    tol = tolerance_of(e.record)
    if tol is not None:
        rows.append(("tolerance", tol))
    if m.beams:
        rows.append(("seen from", f"{m.beams} places, {m.range_min_m:.1f}-{m.range_max_m:.1f} m "
                                  "away"))
    return rows


def _facts(sheet: Sheet, e: SheetEntry) -> list[tuple[str, str]]:
    if e.reflector:
        return _reflector_facts(e)
    m = e.mount
    rows = [("site", f"{e.record.id} (working cell centre {e.record.x:.2f}, {e.record.y:.2f})")]
    if e.installed:
        rows.append(("status", "already installed (kept)"))
    if m is None:
        rows.append(("mount", "none: no wall face seen by the sensor (clutter)"))
        return rows
    yaw = math.degrees(m.yaw_rad)
    rows += [
        ("mount point (map frame)", f"x = {m.x_m:.3f} m, y = {m.y_m:.3f} m"),
        ("wall faces", f"yaw {yaw:.1f}° (normal {m.normal_x:+.3f}, {m.normal_y:+.3f})"),
        ("height", f"{m.height_m:.2f} m above the floor (stripe centre, the laser plane)"),
        ("size", f"{m.width_m:.2f} m along the wall × {m.stripe_height_m:.2f} m high"),
    ]
    if e.ends is not None:
        left, right = e.ends
        rows += [("along the wall, left", _fmt_end(left)),
                 ("along the wall, right", _fmt_end(right))]
        run = left.distance_m + right.distance_m
        offset = e.stripe_offset_m
        if run < m.width_m:
            rows.append(("warning", f"the straight wall here is {run:.2f} m, shorter than the "
                                    "stripe: centre it on the wall and wrap the rest round the "
                                    "corner, or shorten it"))
        if abs(offset) < 1e-9:
            rows.append(("stripe", "centred on the mount point"))
        else:
            why = ("centred on the straight wall" if run < m.width_m
                   else "a wall end is nearer than half the stripe")
            rows.append(("stripe", f"centre {abs(offset):.2f} m to the "
                                   f"{'right' if offset > 0 else 'left'} of the mount point "
                                   f"({why})"))
    else:
        rows.append(("along the wall", "not on a wall face of this map"))
    tol = tolerance_of(e.record)
    if tol is not None:
        rows.append(("tolerance", tol))
    rows.append(("seen by", f"{m.beams} ideal beams, ranges {m.range_min_m:.1f}-"
                            f"{m.range_max_m:.1f} m"))
    if m.beams and m.beams_behind >= 0.25 * m.beams:
        if e.ends is not None and run < m.width_m:
            # seen from both sides and shorter than the stripe: a speck or a piece of
            # furniture (kept with --allow-clutter, or a hand-written site), not a wall
            rows.append(("warning", f"{m.beams_behind} of those beams see the other side of "
                                    f"this {run:.2f} m piece: a free-standing speck or piece "
                                    "of furniture, not a wall to tape; move the landmark to "
                                    "a wall"))
        else:
            rows.append(("warning", f"{m.beams_behind} of those beams see the other face of "
                                    "this wall: tape both faces"))
    if e.computed:
        rows.append(("note", "mount computed for the sheet (the layout had none)"))
    return rows


def render_html(sheet: Sheet, *, images: dict[str, bytes] | None = None) -> str:
    """The sheet as one HTML page; ``images`` (file name → bytes, :func:`sheet_images`) are
    made when not given."""
    from lmplace import __version__

    images = images if images is not None else sheet_images(sheet)
    esc = html.escape
    meta = sheet.layout.meta
    grid = sheet.map.grid
    parts = [
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f"<title>{esc(sheet.title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
        f"<h1>{esc(sheet.title)}</h1>",
        '<p class="meta">'
        f"layout: {esc(str(sheet.layout.source))}<br>"
        f"map: {esc(str(getattr(sheet.map, 'source', None) or meta.get('map', '')))} "
        f"({grid.raster.cols}×{grid.raster.rows} px at {grid.resolution_m:g} m); "
        "coordinates in the map frame, metres; "
        f"{len(sheet.entries)} landmarks; lmplace {esc(__version__)}</p>",
    ]
    for note in sheet.notes:
        parts.append(f'<p class="warn">{esc(note)}</p>')
    parts += ['<section class="overview">', "<h2>Overview</h2>",
              f'<img src="{_data_uri("overview.svg", images["overview.svg"])}" '
              'alt="overview plan with numbered landmarks">', "</section>",
              '<section class="summary">', "<h2>Summary</h2>", "<table>",
              "<thead><tr><th>#</th><th>x [m]</th><th>y [m]</th><th>faces (yaw)</th>"
              "<th>height [m]</th><th>size [m]</th><th>left</th><th>right</th></tr></thead>",
              "<tbody>"]
    for e in sheet.entries:
        m = e.mount
        if m is None:
            parts.append(f"<tr><td>{e.number}</td><td colspan=\"7\">no mount point "
                         "(clutter)</td></tr>")
            continue
        left, right = (_fmt_end(x) for x in e.ends) if e.ends else ("-", "-")
        parts.append(f"<tr><td>{e.number}</td><td>{m.x_m:.3f}</td><td>{m.y_m:.3f}</td>"
                     f"<td>{math.degrees(m.yaw_rad):.1f}°</td><td>{m.height_m:.2f}</td>"
                     f"<td>{m.width_m:.2f} × {m.stripe_height_m:.2f}</td>"
                     f"<td>{esc(left)}</td><td>{esc(right)}</td></tr>")
    parts += ["</tbody>", "</table>", "</section>"]
    for e in sheet.entries:
        parts += [f'<section class="landmark" id="landmark-{e.number}">',
                  f'<img src="{_data_uri("x.png", images[f"landmark-{e.number}.png"])}" '
                  f'alt="map around landmark {e.number}">',
                  "<div>", f"<h2>{sheet.noun} {e.number}</h2>", '<table class="facts">',
                  "<tbody>"]
        for key, value in _facts(sheet, e):
            cls = ' class="warn"' if key == "warning" else ""
            parts.append(f"<tr{cls}><th>{esc(key)}</th><td>{esc(value)}</td></tr>")
        parts += ["</tbody>", "</table>", "</div>", "</section>"]
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


def sheet_images(sheet: Sheet) -> dict[str, bytes]:
    """The HTML's figures by file name: ``overview.svg`` (vector) and ``landmark-N.png``."""
    images = {"overview.svg": overview_svg(sheet)}
    for e in sheet.entries:
        images[f"landmark-{e.number}.png"] = crop_png(sheet, e)
    return images


def write_sheet(sheet: Sheet, out_dir: Path | str, *, mask_radius_m: float = 0.0,
                frame_id: str = "map", paper: str | None = "a4") -> dict[str, Path]:
    """Write ``sheet.html``, ``sheet.pdf`` (on ``paper``; ``None``: no PDF),
    ``figures/overview.svg`` and ``figures/landmark-N.png``, ``markers.yaml``/``.json``,
    ``mount_mask.yaml``/``.pgm`` and ``landmarks.geojson`` into ``out_dir``."""
    from lmplace._io import write_bytes_atomic, write_text_atomic
    from lmplace.maps.ros import write_ros_map
    from lmplace.placement.exports import (
        geojson,
        marker_array,
        mount_mask,
        write_geojson,
        write_marker_array,
    )

    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    images = sheet_images(sheet)
    paths = {}
    for name, data in images.items():
        paths[name] = write_bytes_atomic(out / "figures" / name, data)
    paths["html"] = write_text_atomic(out / "sheet.html", render_html(sheet, images=images))
    if paper is not None:
        paths["pdf"] = write_pdf(sheet, out / "sheet.pdf", paper=paper)
    mounts = [e.mount for e in sheet.entries]
    numbers = [e.number for e in sheet.entries]
    offsets = [e.stripe_offset_m for e in sheet.entries]
    array = marker_array(mounts, frame_id=frame_id, numbers=numbers, offsets_m=offsets)
    paths["markers_yaml"] = write_marker_array(array, out / "markers.yaml")
    paths["markers_json"] = write_marker_array(array, out / "markers.json")
    paths["mask"] = out / "mount_mask.yaml"
    write_ros_map(mount_mask(sheet.map.grid, mounts, radius_m=mask_radius_m), paths["mask"])
    extra = [{"installed": e.installed, **({"tolerance": tolerance_of(e.record)}
                                          if tolerance_of(e.record) else {})}
             for e in sheet.entries]
    paths["geojson"] = write_geojson(geojson(mounts, numbers=numbers, extra=extra,
                                             offsets_m=offsets), out / "landmarks.geojson")
    return paths


# -- the printable PDF -----------------------------------------------------------------------

#: Paper sizes, inches (portrait).
PAPER_IN = {"a4": (8.27, 11.69), "letter": (8.5, 11.0)}
#: Nothing is drawn nearer the paper's edge than this (printers' unprintable border).
PAGE_MARGIN_IN = 0.5
CARDS_PER_PAGE = 4
_TABLE_COLUMNS = (("#", 0.35), ("x [m]", 0.7), ("y [m]", 0.7), ("faces", 0.6),
                  ("height", 0.55), ("size [m]", 0.85), ("left", 1.3), ("right", 1.3),
                  ("status", 0.9))
_CHAR_EM = 0.6  # a generous mean glyph width of DejaVu Sans, in ems, for wrapping


def _wrap(text: str, width_in: float, fontsize: float) -> list[str]:
    import textwrap

    chars = max(8, int(width_in * 72 / (_CHAR_EM * fontsize)))
    return textwrap.wrap(text, chars, break_long_words=True, break_on_hyphens=False) or [""]


def _table_rows(sheet: Sheet) -> list[tuple[str, ...]]:
    rows = []
    for e in sheet.entries:
        m = e.mount
        status = "installed" if e.installed else "to install"
        if m is None:
            rows.append((str(e.number), f"{e.record.x:.2f}", f"{e.record.y:.2f}", "-", "-", "-",
                         "no mount", "(clutter)", status))
            continue
        left, right = (_fmt_end(x) for x in e.ends) if e.ends else ("-", "-")
        rows.append((str(e.number), f"{m.x_m:.3f}", f"{m.y_m:.3f}",
                     f"{math.degrees(m.yaw_rad):.1f}°", f"{m.height_m:.2f}",
                     f"{m.width_m:.2f} × {m.stripe_height_m:.2f}", left, right, status))
    return rows


def _page(paper: str, landscape: bool = False):
    w, h = PAPER_IN[paper]
    return _figure(*((h, w) if landscape else (w, h)))


def _header(fig, title: str, lines: list[tuple[str, str]], *, fontsize: float = 8,
            max_in: float = 2.5) -> float:
    """Title and wrapped lines at the top of a page, at most ``max_in`` inches of them (the
    rest is elided: the cards carry every note); returns the inches used from the top."""
    w_in, h_in = fig.get_size_inches()
    m = PAGE_MARGIN_IN
    y = m
    fig.text(m / w_in, 1 - y / h_in, title, fontsize=14, weight="bold", va="top")
    y += 0.32
    step = 1.35 * fontsize / 72
    wrapped = [(line, colour) for text, colour in lines
               for line in _wrap(text, w_in - 2 * m, fontsize)]
    room = max(1, int((max_in - 0.32) / step))
    if len(wrapped) > room:
        wrapped = wrapped[:room - 1] + [(f"… and {len(wrapped) - room + 1} more lines of notes "
                                         "(see the cards)", "#aa0000")]
    for line, colour in wrapped:
        fig.text(m / w_in, 1 - y / h_in, line, fontsize=fontsize, color=colour, va="top")
        y += step
    return y + 0.08


def _overview_page(sheet: Sheet, paper: str, meta_line: str):
    xmin, ymin, xmax, ymax = _known_bounds(sheet.map.grid)
    fig = _page(paper, landscape=(xmax - xmin) > 1.15 * (ymax - ymin))
    w_in, h_in = fig.get_size_inches()
    m = PAGE_MARGIN_IN
    lines = [(meta_line, "#333333")] + [(note, "#aa0000") for note in sheet.notes]
    top = _header(fig, sheet.title, lines)
    fig.text(m / w_in, 1 - top / h_in, "Overview (map frame; orange: to install, green: "
             "installed; blue arrow: the face's outward normal)", fontsize=9, weight="bold",
             va="top")
    top += 0.25
    ax = fig.add_axes((m / w_in, m / h_in, 1 - 2 * m / w_in, 1 - (top + m) / h_in))
    _plan_axes(ax, sheet, fontsize=7)
    return fig


def _table_pages(sheet: Sheet, paper: str) -> list:
    fontsize = 7.5
    row_in = 1.45 * fontsize / 72
    w_in, h_in = PAPER_IN[paper]
    m = PAGE_MARGIN_IN
    avail = h_in - 2 * m - 0.5 - row_in  # title and the column heads
    per_page = max(1, int(avail // row_in))
    rows = _table_rows(sheet)
    n_pages = max(1, -(-len(rows) // per_page))
    scale = min(1.0, (w_in - 2 * m - 0.06) / sum(wd for _, wd in _TABLE_COLUMNS))
    pages = []
    for p in range(n_pages):
        fig = _page(paper)
        title = f"All {sheet.noun.lower()}s" + (f" ({p + 1} of {n_pages})" if n_pages > 1
                                                else "")
        fig.text(m / w_in, 1 - m / h_in, title, fontsize=12, weight="bold", va="top")
        y = m + 0.45
        x = m + 0.03
        for head, wd in _TABLE_COLUMNS:
            fig.text(x / w_in, 1 - y / h_in, head, fontsize=fontsize, weight="bold", va="top")
            x += wd * scale
        y += row_in
        for k, row in enumerate(rows[p * per_page:(p + 1) * per_page]):
            if k % 2 == 0:
                from matplotlib.patches import Rectangle

                fig.patches.append(Rectangle((m / w_in, 1 - (y + row_in - 0.02) / h_in),
                                             (w_in - 2 * m) / w_in, row_in / h_in,
                                             transform=fig.transFigure, fc="#eeeeee",
                                             ec="none", zorder=0))
            x = m + 0.03
            for value, (_, wd) in zip(row, _TABLE_COLUMNS, strict=True):
                fig.text(x / w_in, 1 - y / h_in, value, fontsize=fontsize, va="top")
                x += wd * scale
            y += row_in
        pages.append(fig)
    return pages


def _card(fig, sheet: Sheet, entry: SheetEntry, top_in: float, height_in: float) -> None:
    """One landmark's card in the band ``top_in .. top_in + height_in`` (inches from the top)."""
    from matplotlib.patches import Rectangle

    w_in, h_in = fig.get_size_inches()
    m = PAGE_MARGIN_IN
    pad = 0.1
    fig.patches.append(Rectangle((m / w_in, 1 - (top_in + height_in) / h_in),
                                 (w_in - 2 * m) / w_in, height_in / h_in,
                                 transform=fig.transFigure, fc="none", ec="#333333", lw=0.8))
    side = min(height_in - 2 * pad, 0.42 * (w_in - 2 * m))
    ax = fig.add_axes(((m + pad) / w_in, 1 - (top_in + pad + side) / h_in, side / w_in,
                       side / h_in))
    _crop_axes(ax, sheet, entry, CROP_HALF_M, fontsize=6)
    x_key = m + 2 * pad + side + 0.05
    x_val = x_key + 1.7
    val_w = w_in - m - pad - x_val
    facts = _facts(sheet, entry)
    fontsize = 7.5
    while True:  # the largest font whose wrapped facts fit the card
        wrapped = [(k, _wrap(v, val_w, fontsize)) for k, v in facts]
        line = 1.3 * fontsize / 72
        need = 0.3 + line * sum(len(v) for _, v in wrapped)
        if need <= height_in - 2 * pad or fontsize <= 5:
            break
        fontsize -= 0.5
    y = top_in + pad
    fig.text(x_key / w_in, 1 - y / h_in, f"{sheet.noun} {entry.number}", fontsize=11,
             weight="bold", va="top")
    y += 0.3
    for key, values in wrapped:
        colour = "#aa0000" if key == "warning" else "black"
        fig.text(x_key / w_in, 1 - y / h_in, key, fontsize=fontsize, weight="bold", va="top",
                 color=colour)
        for v in values:
            fig.text(x_val / w_in, 1 - y / h_in, v, fontsize=fontsize, va="top", color=colour)
            y += line


def _card_pages(sheet: Sheet, paper: str) -> list:
    w_in, h_in = PAPER_IN[paper]
    m = PAGE_MARGIN_IN
    gap = 0.15
    head = 0.35
    height = (h_in - 2 * m - head - (CARDS_PER_PAGE - 1) * gap) / CARDS_PER_PAGE
    pages = []
    entries = sheet.entries
    n_pages = -(-len(entries) // CARDS_PER_PAGE)
    for p in range(n_pages):
        fig = _page(paper)
        chunk = entries[p * CARDS_PER_PAGE:(p + 1) * CARDS_PER_PAGE]
        fig.text(m / w_in, 1 - m / h_in, f"{sheet.noun}s {chunk[0].number}–{chunk[-1].number} "
                 f"(page {p + 1} of {n_pages}; facing the wall: left and right)",
                 fontsize=9, weight="bold", va="top")
        for k, e in enumerate(chunk):
            _card(fig, sheet, e, m + head + k * (height + gap), height)
        pages.append(fig)
    return pages


def _meta_line(sheet: Sheet) -> str:
    from lmplace import __version__

    grid = sheet.map.grid
    src = getattr(sheet.map, "source", None) or sheet.layout.meta.get("map", "")
    return (f"layout: {sheet.layout.source}; map: {src} ({grid.raster.cols}×{grid.raster.rows} "
            f"px at {grid.resolution_m:g} m); coordinates in the map frame, metres; "
            f"{len(sheet.entries)} landmarks; lmplace {__version__}")


def sheet_pages(sheet: Sheet, paper: str = "a4") -> list:
    """The PDF's pages as matplotlib Figures: the overview plan (one page), the table of all
    landmarks (as few pages as needed), then :data:`CARDS_PER_PAGE` cards per page."""
    if paper not in PAPER_IN:
        raise InputError(f"expected one of {', '.join(PAPER_IN)}, got {paper!r}",
                         field="--paper")
    return [_overview_page(sheet, paper, _meta_line(sheet)), *_table_pages(sheet, paper),
            *_card_pages(sheet, paper)]


def write_pdf(sheet: Sheet, path: Path | str, *, paper: str = "a4") -> Path:
    """Write the printable sheet (:func:`sheet_pages`) as one vector PDF."""
    from matplotlib.backends.backend_pdf import PdfPages

    from lmplace._io import atomic_write

    path = Path(path)
    with atomic_write(path, "wb") as fh, PdfPages(fh, metadata={"Title": sheet.title,
                                                               "Creator": "lmplace sheet"}) as pdf:
        for fig in sheet_pages(sheet, paper):
            pdf.savefig(fig)
    return path
