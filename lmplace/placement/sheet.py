"""The installer's sheet: a printable HTML page from a layout and its map (docs/installing.md).

:func:`build_sheet` computes everything (mount points for layouts that lack them, the wall's ends
to the left and right of each mount on the native map) and returns a :class:`Sheet`;
:func:`write_sheet` writes ``sheet.html`` (self-contained: figures embedded as PNG data URIs),
the figures beside it, and the exports (:mod:`lmplace.placement.exports`).
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lmplace.errors import InputError
from lmplace.placement.landmarks import LandmarkRecord, Layout
from lmplace.placement.mounts import MountOptions, MountPoint, WallEnd, mount_points, wall_ends

__all__ = ["Sheet", "SheetEntry", "build_sheet", "render_html", "write_sheet", "tolerance_of"]

CROP_HALF_M = 2.0


@dataclass(frozen=True)
class SheetEntry:
    """One landmark of the sheet: its number, record, mount and the wall's ends."""

    number: int
    record: LandmarkRecord
    mount: MountPoint | None
    ends: tuple[WallEnd, WallEnd] | None
    computed: bool  # the mount was computed here (the layout had none)

    @property
    def installed(self) -> bool:
        return self.record.order == 0

    @property
    def stripe_offset_m(self) -> float:
        """Where the stripe's centre goes, metres to the installer's right of the mount point:
        0 unless a wall end is nearer than half the stripe; then slid to fit, or centred on the
        straight wall when the wall is shorter than the stripe."""
        if self.mount is None or self.ends is None:
            return 0.0
        half = 0.5 * self.mount.width_m
        left, right = self.ends[0].distance_m, self.ends[1].distance_m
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
                options: MountOptions | None = None) -> Sheet:
    """Mount points and wall ends of every landmark of ``layout`` (already matched to ``map_``).

    Landmarks without a ``mount`` (older layouts, hand-written lists) get one computed from the
    ideal scans of ``sensor`` (default: ``likelihood-field`` with its defaults) and ``options``.
    """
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
        entries.append(SheetEntry(number, r, mount, ends, r.mount is None))
    bad = [e.number for e in entries if e.mount is None]
    if bad:
        notes.append(f"landmark(s) {', '.join(map(str, bad))}: no wall face seen by the sensor "
                     "(clutter); no mount point")
    return Sheet(map_, layout, entries, notes=notes)


# -- figures ---------------------------------------------------------------------------------

def _plot_frame(raster):
    """``to_plot(xy)``: map frame when the raster has no yaw, else the raster's frame."""
    if raster.yaw_rad == 0:
        return lambda xy: np.asarray(xy, dtype=float)
    return lambda xy: raster.to_local(xy)


def _figure(width_in: float, height_in: float):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), constrained_layout=True)


def _png(fig, dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _draw_map(ax, grid, window=None):
    from lmplace.maps.figures import _rgb

    r = grid.raster
    x0, y0 = (r.origin_x_m, r.origin_y_m) if r.yaw_rad == 0 else (0.0, 0.0)
    rgb = _rgb(grid)
    r0, r1, c0, c1 = 0, r.rows, 0, r.cols
    if window is not None:
        (wx0, wy0), (wx1, wy1) = window
        c0 = max(0, int(math.floor((wx0 - x0) / r.resolution_m)))
        c1 = min(r.cols, int(math.ceil((wx1 - x0) / r.resolution_m)))
        r0 = max(0, int(math.floor((wy0 - y0) / r.resolution_m)))
        r1 = min(r.rows, int(math.ceil((wy1 - y0) / r.resolution_m)))
        if c1 <= c0 or r1 <= r0:
            return
    res = r.resolution_m
    ax.imshow(rgb[r0:r1, c0:c1], origin="lower", interpolation="nearest",
              extent=(x0 + c0 * res, x0 + c1 * res, y0 + r0 * res, y0 + r1 * res))


def overview_png(sheet: Sheet) -> bytes:
    """The whole native map with each mount numbered, an arrow along its normal."""
    grid = sheet.map.grid
    r = grid.raster
    to_plot = _plot_frame(r)
    w, h = r.cols * r.resolution_m, r.rows * r.resolution_m
    aspect = h / w
    fig = _figure(10, max(3.0, min(14.0, 10 * aspect)) + 0.6)
    ax = fig.add_subplot()
    _draw_map(ax, grid)
    arrow = max(w, h) / 40
    for e in sheet.entries:
        if e.mount is None:
            xy = to_plot([e.record.x, e.record.y])
            ax.plot(*xy, "x", color="tab:red", ms=8)
        else:
            xy = to_plot([e.mount.x_m, e.mount.y_m])
            n = to_plot([e.mount.x_m + e.mount.normal_x, e.mount.y_m + e.mount.normal_y]) - xy
            ax.annotate("", xy=xy + arrow * n, xytext=xy,
                        arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.5})
            ax.plot(*xy, "o", color="tab:orange" if not e.installed else "tab:green", ms=7,
                    mec="black", mew=0.6)
        label_at = xy if e.mount is None else xy + 1.8 * arrow * n
        ax.text(*label_at, str(e.number), fontsize=9, weight="bold", ha="center",
                va="center", bbox={"boxstyle": "circle,pad=0.2", "fc": "white", "ec": "black",
                                   "lw": 0.6})
    frame = "map frame" if r.yaw_rad == 0 else f"raster frame (yaw {r.yaw_rad:.3g} rad)"
    ax.set_xlabel(f"x [m], {frame}")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{len(sheet.entries)} landmarks (orange: to install, green: installed; "
                 "arrow: the face's outward normal)", fontsize=10)
    return _png(fig)


def crop_png(sheet: Sheet, entry: SheetEntry, half_m: float = CROP_HALF_M) -> bytes:
    """The map around one mount: the stripe (orange), the normal (blue), the wall's ends."""
    grid = sheet.map.grid
    to_plot = _plot_frame(grid.raster)
    m = entry.mount
    centre = to_plot([m.x_m, m.y_m]) if m is not None else to_plot([entry.record.x,
                                                                    entry.record.y])
    fig = _figure(4.2, 4.2)
    ax = fig.add_subplot()
    _draw_map(ax, grid, (centre - half_m, centre + half_m))
    if m is not None:
        t = np.array([-m.normal_y, m.normal_x])  # the installer's right, facing the wall
        p = np.array([m.x_m, m.y_m])
        c = p + entry.stripe_offset_m * t
        stripe = to_plot(np.array([c - 0.5 * m.width_m * t, c + 0.5 * m.width_m * t]))
        ax.plot(stripe[:, 0], stripe[:, 1], "-", color="tab:orange", lw=5, alpha=0.85,
                solid_capstyle="butt", label=f"stripe {m.width_m:.2f} m")
        tip = to_plot(p + 0.6 * np.array([m.normal_x, m.normal_y]))
        ax.annotate("", xy=tip, xytext=centre,
                    arrowprops={"arrowstyle": "-|>", "color": "tab:blue", "lw": 2})
        ax.plot(*centre, "o", color="tab:red", ms=6, mec="black", label="mount point")
        if entry.ends is not None:
            for side, end in zip(("L", "R"), entry.ends, strict=True):
                xy = to_plot([end.x_m, end.y_m])
                ax.plot(*xy, "D", color="tab:purple", ms=5)
                ax.text(*xy, f" {side} {end.distance_m:.2f} m", fontsize=8, color="tab:purple",
                        clip_on=True)
    ax.set_xlim(centre[0] - half_m, centre[0] + half_m)
    ax.set_ylim(centre[1] - half_m, centre[1] + half_m)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.set_title(f"landmark {entry.number}", fontsize=10)
    if m is not None:
        ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    return _png(fig, dpi=100)


# -- HTML ------------------------------------------------------------------------------------

_CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #111; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
.meta { color: #444; font-size: 0.9em; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #999; padding: 0.2em 0.5em; text-align: left; }
th { background: #eee; }
img { max-width: 100%; }
.overview img { width: 100%; }
.landmark { border: 1px solid #333; padding: 0.6em; margin: 1em 0; page-break-inside: avoid;
            break-inside: avoid; display: flex; gap: 1em; align-items: flex-start; }
.landmark img { width: 26em; }
.landmark h2 { margin-top: 0; }
.warn { color: #a00; }
@media print { .landmark { page-break-inside: avoid; } .overview { page-break-after: always; } }
"""


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _fmt_end(end: WallEnd) -> str:
    return f"{end.distance_m:.2f} m to {end.kind}"


def _facts(sheet: Sheet, e: SheetEntry) -> list[tuple[str, str]]:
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
        rows.append(("warning", f"{m.beams_behind} of those beams see the other face of this "
                                "wall: tape both faces"))
    if e.computed:
        rows.append(("note", "mount computed for the sheet (the layout had none)"))
    return rows


def render_html(sheet: Sheet, *, images: dict[str, bytes] | None = None) -> str:
    """The sheet as one HTML page; ``images`` (name → PNG) are made when not given."""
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
              f'<img src="{_data_uri(images["overview"])}" alt="overview plan with numbered '
              'landmarks">', "</section>",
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
                  f'<img src="{_data_uri(images[f"landmark-{e.number}"])}" '
                  f'alt="map around landmark {e.number}">',
                  "<div>", f"<h2>Landmark {e.number}</h2>", '<table class="facts">', "<tbody>"]
        for key, value in _facts(sheet, e):
            cls = ' class="warn"' if key == "warning" else ""
            parts.append(f"<tr{cls}><th>{esc(key)}</th><td>{esc(value)}</td></tr>")
        parts += ["</tbody>", "</table>", "</div>", "</section>"]
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


def sheet_images(sheet: Sheet) -> dict[str, bytes]:
    images = {"overview": overview_png(sheet)}
    for e in sheet.entries:
        images[f"landmark-{e.number}"] = crop_png(sheet, e)
    return images


def write_sheet(sheet: Sheet, out_dir: Path | str, *, mask_radius_m: float = 0.0,
                frame_id: str = "map") -> dict[str, Path]:
    """Write ``sheet.html``, ``figures/*.png``, ``markers.yaml``/``.json``,
    ``mount_mask.yaml``/``.pgm`` and ``landmarks.geojson`` into ``out_dir``."""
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
    for name, png in images.items():
        paths[name] = out / "figures" / f"{name}.png"
        paths[name].write_bytes(png)
    paths["html"] = out / "sheet.html"
    paths["html"].write_text(render_html(sheet, images=images), encoding="utf-8")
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


CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run")


def print_pdf(html_path: Path | str, pdf_path: Path | str, *, chromium: str = CHROMIUM) -> Path:
    """Print the sheet to PDF with headless Chromium (``--print-to-pdf``)."""
    import shutil
    import subprocess

    exe = shutil.which(chromium) or shutil.which("chromium")
    if exe is None:
        raise InputError("--pdf needs Chromium (apt-get install chromium); the HTML sheet "
                         "prints from any browser", field="--pdf")
    pdf_path = Path(pdf_path).resolve()
    cmd = [exe, *CHROMIUM_ARGS, "--no-pdf-header-footer", f"--print-to-pdf={pdf_path}",
           Path(html_path).resolve().as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if done.returncode != 0 or not pdf_path.is_file():
        raise InputError(f"chromium could not print the sheet: {done.stderr.strip()[-200:]}",
                         field="--pdf")
    return pdf_path
