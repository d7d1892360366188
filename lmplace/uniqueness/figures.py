"""Uniqueness maps and tables: the paper's Fig. 3 style picture and a per-state CSV.

References
----------
Meyer-Delius et al., ICRA 2011, Fig. 3: uniqueness per pose projected onto the grid by
minimizing over the orientation; the lighter, the more unique; landmarks highlighted. Here the
default projection is the mean over headings (the minimum is an option, named in the title and
the colour bar) and the colours of walls and of cells without states are off the U_n scale
(docs/uniqueness.md, "Figures").
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lmplace._io import atomic_write, save_figure
from lmplace.errors import InputError
from lmplace.types import Raster, StateSpace
from lmplace.uniqueness.problem import UniquenessProblem
from lmplace.uniqueness.result import UniquenessResult

__all__ = ["REDUCTIONS", "WALL_VALUE", "check_reduction", "cell_minimum", "cell_reduce",
           "draw_uniqueness", "figure_size", "masked_value", "plot_uniqueness",
           "uniqueness_colorbar", "write_uniqueness_csv"]

#: How a cell's headings are combined into one pixel: ``"mean"`` (default; the average U_n of
#: the states in the cell, so the picture agrees with the average in the title) or ``"min"``
#: (the paper's Fig. 3: the worst heading).
REDUCTIONS = ("mean", "min")

#: Colours of what is not a state: walls (occupied working cells), cells a mask excludes from
#: mounting, and cells that hold no state (unknown space, free cells outside the state space).
#: None of them is on the U_n colour scale (viridis: dark violet = 0, yellow = 1).
WALL_COLOUR = "#8c8c8c"
MASKED_COLOUR = "#c0392b"
NO_STATE_COLOUR = "#f2f2f2"
LANDMARK_COLOUR = "#ff2d2d"
EXISTING_COLOUR = "#00bcd4"
U_N_CMAP = "viridis"
#: The value of a wall cell in the drawn image (below the U_n scale: drawn in WALL_COLOUR).
WALL_VALUE = -1.0


def masked_value(top: float) -> float:
    """The value of a masked site in the drawn image (above the U_n scale ``[0, top]``:
    drawn in MASKED_COLOUR)."""
    return 2.0 * top + 1.0


def check_reduction(reduce: str, *, field: str = "reduce") -> str:
    """``reduce`` if it is one of :data:`REDUCTIONS`, else an :class:`InputError`."""
    if reduce not in REDUCTIONS:
        raise InputError(f"expected one of {', '.join(REDUCTIONS)}, got {reduce!r}",
                         field=field)
    return reduce


def cell_reduce(states: StateSpace, u_n: np.ndarray, raster: Raster,
                reduce: str = "mean") -> np.ndarray:
    """Per working cell the mean (or minimum) of ``u_n`` over its headings, ``(rows, cols)``;
    NaN where the cell holds no state."""
    check_reduction(reduce)
    ids = np.asarray(states.cell_ids, dtype=np.int64)
    u = np.asarray(u_n, dtype=np.float64)
    if reduce == "min":
        out = np.full(raster.size, np.inf)
        np.minimum.at(out, ids, u)
        out[np.isinf(out)] = np.nan
    else:
        total = np.bincount(ids, weights=u, minlength=raster.size)
        count = np.bincount(ids, minlength=raster.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return out.reshape(raster.shape)


def cell_minimum(states: StateSpace, u_n: np.ndarray, raster: Raster) -> np.ndarray:
    """Per working cell the minimum of ``u_n`` over its headings (:func:`cell_reduce`)."""
    return cell_reduce(states, u_n, raster, "min")


def figure_size(bounds, panels: int = 1, *, colorbar: bool = True) -> tuple[float, float]:
    """Figure size (inches) for ``panels`` map panels stacked vertically.

    The width grows with the floor's extent (about 6 m per inch, 6-16 in), so a 90 m floor at
    0.5 m gets about 8 pixels per cell at 130 dpi and its landmark numbers stay legible; each
    panel gets its map's aspect plus room for a two-line title.
    """
    xmin, ymin, xmax, ymax = bounds
    width_m, height_m = max(xmax - xmin, 1e-9), max(ymax - ymin, 1e-9)
    width = float(np.clip(width_m / 6.0, 6.0, 16.0))
    map_w = width - (1.3 if colorbar else 0.6)
    panel_h = float(np.clip(map_w * height_m / width_m, 1.5, 14.0)) + 0.9
    return width, panels * panel_h + 0.3


def draw_uniqueness(ax, map, states: StateSpace, u_n: np.ndarray, landmark_xy=None, *,
                    title: str = "", existing_xy=None, vmax: float | None = None,
                    reduce: str = "mean", masked_site_ids=None, number: bool = True):
    """Paper Fig. 3 style on a matplotlib axis.

    Per cell the mean (``reduce="mean"``, default) or minimum (``"min"``) of ``U_n`` over its
    headings on the viridis scale (dark = ambiguous, yellow = unique); walls grey, cells that
    hold no state near-white, sites excluded by a mask (``masked_site_ids``) red, so none of
    them reads as a U_n value. Landmarks are red squares numbered in placement order
    (``number``), existing ones cyan. Axes are the map frame: a raster whose origin has a yaw
    is drawn rotated (:func:`lmplace.maps.figures.raster_imshow`), so landmarks and poses (map
    frame) land on their cells. Returns the U_n image (for a colour bar).
    """
    import matplotlib.pyplot as plt

    from lmplace.maps.figures import raster_imshow, set_raster_limits

    grid = map.distance_grid(working=True)
    raster = grid.raster
    image = cell_reduce(states, u_n, raster, reduce)
    top = vmax if vmax is not None else max(float(np.nanmax(image)) if np.isfinite(
        image).any() else 1.0, 1e-12)
    # One image: U_n clipped to [0, top] where a cell holds states (values past the ends took
    # the end colours before), else the cell's kind as a value off the scale: a wall below it
    # (the colour map's "under"), a masked site above it ("over"), no state NaN ("bad").
    # Two layers cost twice the resampling and colouring at the output's size, which is most
    # of a figure's drawing (docs/uniqueness.md, "Figures").
    drawn = np.isfinite(image)
    cells = np.where(grid.obstacle_m == 0, WALL_VALUE, np.nan)
    if masked_site_ids is not None and len(masked_site_ids):
        flat = cells.ravel()
        ids = np.asarray(masked_site_ids, dtype=np.int64)
        flat[ids[(ids >= 0) & (ids < flat.size)]] = masked_value(top)
        cells = flat.reshape(cells.shape)
    cells[drawn] = np.clip(image[drawn], 0.0, top)
    ax.set_facecolor(NO_STATE_COLOUR)
    cmap = plt.get_cmap(U_N_CMAP).with_extremes(under=WALL_COLOUR, over=MASKED_COLOUR,
                                                bad=NO_STATE_COLOUR)
    shown = raster_imshow(ax, cells, raster, cmap=cmap, vmin=0.0, vmax=top)
    size = max(12.0, min(40.0, 2000.0 / max(raster.cols, 1)))
    if existing_xy is not None and len(existing_xy):
        ax.scatter(existing_xy[:, 0], existing_xy[:, 1], s=size, marker="s",
                   facecolor="none", edgecolor=EXISTING_COLOUR, linewidth=1.5,
                   label="existing landmarks")
    if landmark_xy is not None and len(landmark_xy):
        landmark_xy = np.asarray(landmark_xy, dtype=np.float64).reshape(-1, 2)
        ax.scatter(landmark_xy[:, 0], landmark_xy[:, 1], s=size, marker="s",
                   color=LANDMARK_COLOUR, edgecolor="black", linewidth=0.5, label="landmarks",
                   zorder=3)
        if number:
            offset = 0.6 * raster.resolution_m
            _draw_numbers(ax, landmark_xy + offset)
    set_raster_limits(ax, raster)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=9, loc="left")
    return shown


def _draw_numbers(ax, xy, *, fontsize: float = 6.0, colour: str = "black",
                 background: str = "white", zorder: float = 4.0):
    """Write 1, 2, ... at the points ``xy`` (data units, the text's lower left), each on a
    rounded box of ``background`` (alpha 0.75), as two collections.

    The look of one ``ax.annotate(str(k), ..., bbox=round)`` per point, at the cost of two
    artists: hundreds of annotations take seconds to lay out and draw (each is a text and a
    patch measured by the constrained layout), two collections of glyph paths milliseconds.
    The glyphs are in points (:class:`matplotlib.textpath.TextPath`) placed at data offsets,
    like scatter markers. Returns ``(boxes, glyphs)``; ``glyphs`` has the gid
    ``"landmark numbers"`` and its strings in ``glyphs.numbers``.
    """
    from matplotlib.collections import PathCollection
    from matplotlib.patches import BoxStyle
    from matplotlib.path import get_path_collection_extents
    from matplotlib.transforms import Affine2D

    class PointPaths(PathCollection):
        # matplotlib's extent of a collection counts only paths in data units: this one counts
        # paths in points at data offsets, so the constrained layout makes room for a number
        # beside a border wall (as it did for the text) and the colour bar does not cover it
        def get_window_extent(self, renderer=None):
            return get_path_collection_extents(self.get_transform(), self.get_paths(), [],
                                               self.get_offsets(), self.get_offset_transform())

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    box_style = BoxStyle("round", pad=0.1)
    digits = _digit_paths(fontsize)
    glyphs, boxes = [], []
    for k in range(1, len(xy) + 1):
        path = _number_path(str(k), digits)
        # the control points' hull, not Path.get_extents (Bezier extrema in Python: 20 ms)
        x0, x1 = float(path.vertices[:, 0].min()), float(path.vertices[:, 0].max())
        top = max(float(path.vertices[:, 1].max()), fontsize * 0.75)
        glyphs.append(path)
        boxes.append(box_style(x0, 0.0, x1 - x0, top, fontsize))
    points = Affine2D().scale(1.0 / 72.0) + ax.figure.dpi_scale_trans  # points -> pixels
    made = []
    for paths, style, z in ((boxes, {"facecolors": background, "alpha": 0.75}, zorder),
                            (glyphs, {"facecolors": colour}, zorder + 0.01)):
        collection = PointPaths(paths, offsets=xy, offset_transform=ax.transData,
                                edgecolors="none", linewidths=0, zorder=z, **style)
        collection.set_transform(points)
        ax.add_collection(collection, autolim=False)
        collection.set_clip_on(False)  # as text: a number beside a border wall stays whole
        made.append(collection)
    made[1].set_gid("landmark numbers")
    made[1].numbers = [str(k) for k in range(1, len(xy) + 1)]
    return tuple(made)


@functools.lru_cache(maxsize=8)
def _digit_paths(fontsize: float) -> dict:
    """Per digit character its glyph path (points, baseline at 0) and its advance (points),
    laid out once per font size: a :class:`~matplotlib.textpath.TextPath` per number costs a
    font lookup and a layout each (hundreds of numbers: a fifth of a second)."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextPath, text_to_path

    font = FontProperties(size=fontsize)
    return {d: (TextPath((0.0, 0.0), d, prop=font),
                text_to_path.get_text_width_height_descent(d, font, ismath=False)[0])
            for d in "0123456789"}


def _number_path(text: str, digits: dict):
    """The glyph path of the digit string ``text``: its digits' cached paths side by side at
    their advances (digits have no kerning in matplotlib's fonts: the layout of a
    :class:`~matplotlib.textpath.TextPath` of ``text``)."""
    from matplotlib.path import Path as MplPath

    parts, x = [], 0.0
    for d in text:
        path, advance = digits[d]
        parts.append(MplPath(path.vertices + (x, 0.0), path.codes))
        x += advance
    return parts[0] if len(parts) == 1 else MplPath.make_compound_path(*parts)


def uniqueness_colorbar(fig, shown, axes, reduce: str = "mean", *, masked: bool = False):
    """The U_n colour bar with the reduction named, and below the panels a legend of the
    colours that are not U_n (walls, cells without states, masked sites) and the markers."""
    from matplotlib.patches import Patch

    what = "mean" if reduce == "mean" else "minimum"
    bar = fig.colorbar(shown, ax=axes, fraction=0.025, pad=0.01,
                       label=f"U_n, {what} over headings")
    handles = [Patch(color=WALL_COLOUR, label="wall"),
               Patch(fc=NO_STATE_COLOUR, ec="#999999", label="no state")]
    if masked:
        handles.append(Patch(color=MASKED_COLOUR, label="mask: not mountable"))
    seen = set()
    for ax in np.atleast_1d(axes):
        for h, name in zip(*ax.get_legend_handles_labels(), strict=True):
            if name not in seen:
                seen.add(name)
                handles.append(h)
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    return bar


def write_uniqueness_csv(problem: UniquenessProblem, result: UniquenessResult,
                         path: str | Path) -> Path:
    """One row per state: ``x, y, theta`` (metres, radians), ``U`` and ``U_n``.

    The text of :func:`csv.writer` (``\\r\\n`` line ends; numbers never need quoting), made in
    one pass over Python floats: ~20 ms for 20,000 states instead of a writer call per row.
    """
    path = Path(path)
    st = problem.states
    xy = np.asarray(st.xy, dtype=np.float64)
    columns = (xy[:, 0].tolist(), xy[:, 1].tolist(),
               np.asarray(st.theta, dtype=np.float64).tolist(), result.u.tolist(),
               result.u_n.tolist())
    row = "%.6f,%.6f,%.6f,%.9g,%.9g\r\n"
    with atomic_write(path, "w", newline="") as fh:
        fh.write("x,y,theta,U,U_n\r\n")
        fh.write("".join([row % values for values in zip(*columns, strict=True)]))
    return path


def plot_uniqueness(problem: UniquenessProblem, u_n: np.ndarray, path: str | Path, *,
                    landmark_ids: Sequence[int] = (), title: str | None = None,
                    dpi: int = 130, reduce: str = "mean") -> Path:
    """Write a PNG of the uniqueness map (paper Fig. 3 style, :func:`draw_uniqueness`)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    raster = problem.map.distance_grid(working=True).raster
    sites = problem.map.candidates()
    at = {int(i): k for k, i in enumerate(sites.ids)}
    landmark_xy = sites.positions[[at[int(i)] for i in landmark_ids]].reshape(-1, 2)
    what = "mean" if reduce == "mean" else "minimum"
    if title is None:
        title = f"{len(landmark_ids)} landmarks"
    title += f"; cells: U_n {what} over headings; average U_n {float(np.mean(u_n)):.3f}"
    if raster.yaw_rad:
        title += f"  (map frame, origin yaw {np.degrees(raster.yaw_rad):.1f}°)"
    fig, ax = plt.subplots(figsize=figure_size(problem.map.bounds), layout="constrained")
    shown = draw_uniqueness(ax, problem.map, problem.states, u_n, landmark_xy, vmax=1.0,
                            reduce=reduce)
    ax.set_title(title, fontsize=9, loc="left")
    uniqueness_colorbar(fig, shown, ax, reduce)
    save_figure(fig, path, dpi=dpi, bbox_inches="tight", pad_inches=0.1)  # keeps the y label
    plt.close(fig)
    return path
