"""Deterministic synthetic environments for tests, examples and studies.

Each environment is drawn on a *design grid* of 0.5 m cells (free, wall, or unknown exterior)
and rendered at 0.05 m with origin (0, 0) and yaw 0: a wall cell becomes a 0.2 m thick wall
through the cell's centre (with arms joining neighbouring wall cells), the rest of a wall cell's
pixels take the state of the free / exterior neighbour on their side. Walls therefore survive
resampling to 0.5 m as exactly one occupied cell, and ``grid.resample(0.5)`` reproduces the
design grid exactly (occupied = wall, free = free, unknown = exterior). Free space is closed:
no free cell touches the exterior (4- or 8-connected).

Kinds (see ``docs/maps.md``; sizes are outer dimensions, states at 0.5 m with 4 headings):

``symmetric``
    30.5 x 12 m, the paper's Fig. 3 (left): a straight 2 m corridor with five identical
    5.5 x 4 m rooms on each side, every door (1.5 m) centred on its room. Mirror-symmetric about
    both the corridor's axis and the building's middle: 1,146 free cells, 4,584 states.
``office``
    The same shell and corridor, but rooms differ: unequal widths, a double room with two doors,
    off-centre doors, a few cabinets and a pillar. Only partly symmetric: 1,131 free cells,
    4,524 states.
``irregular``
    24 x 17 m L-shaped floor: rooms of different sizes around a bent corridor, a hall with
    scattered obstacles: already fairly unique. 952 free cells, 3,808 states.
``KIND-tiled-T`` (e.g. ``office-tiled-4``)
    ``T`` copies of ``KIND`` on a grid of tiles (:func:`tiled_design`), sharing walls, with
    the corridor ends opened between neighbours in a row of tiles and a door between rows;
    every tile but the first gets two pillars at seeded positions, so the copies are alike
    but not identical (a building of one type, for scaling benchmarks).
``corridor``
    80 x 3.5 m (outer faces of the walls): a long featureless 2.5 m wide corridor with closed
    ends and two shallow door niches, like the paper's building 103. 796 free cells, 3,184
    states. The raster is 80 x 4.5 m (an exterior row above and below for the niches).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from lmplace.types import Raster

__all__ = ["ENVIRONMENTS", "LAYOUTS", "make_environment", "design_grid", "render_design",
           "tiled_design", "LAYOUT_RESOLUTION_M", "NATIVE_RESOLUTION_M"]

LAYOUT_RESOLUTION_M = 0.5
NATIVE_RESOLUTION_M = 0.05
_K = 10  # native cells per design cell
_CORE = (3, 7)  # wall core: native cells 3..6 of 0..9 (0.2 m, centred)

# design codes
_EXT, _FREE, _WALL = 0, 1, 2


class _Design:
    """A design grid: ``rows x cols`` cells of 0.5 m, row 0 at the bottom."""

    def __init__(self, rows: int, cols: int):
        self.a = np.full((rows, cols), _EXT, np.int8)

    def room(self, r0: int, r1: int, c0: int, c1: int) -> None:
        """Walls on the border of rows ``r0..r1`` x cols ``c0..c1`` (inclusive), free inside."""
        self.a[r0:r1 + 1, c0:c1 + 1] = _WALL
        self.a[r0 + 1:r1, c0 + 1:c1] = _FREE

    def free(self, r0: int, r1: int, c0: int, c1: int) -> None:
        self.a[r0:r1 + 1, c0:c1 + 1] = _FREE

    def wall(self, r0: int, r1: int, c0: int, c1: int) -> None:
        self.a[r0:r1 + 1, c0:c1 + 1] = _WALL


def _symmetric() -> np.ndarray:
    d = _Design(24, 61)
    d.room(0, 23, 0, 60)
    d.wall(9, 9, 0, 60)  # corridor walls, corridor rows 10..13
    d.wall(14, 14, 0, 60)
    for c in (12, 24, 36, 48):
        d.wall(0, 23, c, c)
    d.free(10, 13, 1, 59)
    for c0 in (0, 12, 24, 36, 48):  # rooms c0+1..c0+11, door centred (c0+5..c0+7)
        d.free(9, 9, c0 + 5, c0 + 7)
        d.free(14, 14, c0 + 5, c0 + 7)
    return d.a


def _office() -> np.ndarray:
    d = _Design(24, 61)
    d.room(0, 23, 0, 60)
    d.wall(9, 9, 0, 60)
    d.wall(14, 14, 0, 60)
    d.free(10, 13, 1, 59)
    for c in (12, 24, 48):  # bottom: 11, 11, double (23), 11 wide
        d.wall(0, 9, c, c)
    for c in (10, 24, 36, 50):  # top: 9, 13, 11, 13, 9 wide
        d.wall(14, 23, c, c)
    for c0, c1 in ((3, 5), (17, 19), (28, 30), (41, 43), (55, 57)):  # bottom doors
        d.free(9, 9, c0, c1)
    for c0, c1 in ((4, 6), (11, 13), (29, 31), (45, 47), (52, 54)):  # top doors
        d.free(14, 14, c0, c1)
    d.wall(1, 2, 30, 33)  # cabinets and a table
    d.wall(4, 5, 44, 45)
    d.wall(21, 22, 16, 18)
    d.wall(1, 1, 56, 58)
    d.wall(11, 12, 42, 42)  # a pillar in the corridor
    return d.a


def _irregular() -> np.ndarray:
    d = _Design(34, 48)
    d.wall(0, 19, 0, 47)  # main block
    d.wall(19, 33, 0, 21)  # wing
    d.free(1, 18, 1, 46)
    d.free(19, 32, 1, 20)
    # bent corridor: along row 7..9 from the west, then north through cols 23..25
    d.wall(6, 6, 0, 33)
    d.wall(10, 10, 0, 22)
    d.wall(10, 19, 22, 22)
    d.wall(6, 19, 26, 26)
    d.wall(6, 6, 26, 47)
    # south rooms: widths 6, 9, 5, 12 (cols 1..6, 8..16, 18..22, 24..32 / 34..46)
    for c in (7, 17, 23, 33):
        d.wall(0, 6, c, c)
    for c0, c1 in ((3, 4), (14, 15), (19, 20), (29, 30), (36, 37)):
        d.free(6, 6, c0, c1)
    d.free(7, 9, 23, 25)  # corridor corner
    d.free(10, 18, 23, 25)
    # east hall (cols 27..46, rows 7..18) with obstacles, two openings to the corridor
    d.free(12, 13, 26, 26)
    d.free(17, 18, 26, 26)
    d.wall(9, 10, 30, 31)
    d.wall(14, 14, 35, 39)
    d.wall(11, 12, 43, 44)
    d.wall(16, 17, 41, 41)
    # north-west rooms (rows 11..18, cols 1..21): two rooms of 8 and 12 columns
    d.wall(10, 19, 9, 9)
    d.free(10, 10, 4, 5)
    d.free(10, 10, 15, 17)
    d.wall(14, 15, 3, 4)
    # wing (rows 20..32, cols 1..20): an irregular office with a partition and a column
    d.wall(19, 19, 0, 21)
    d.free(19, 19, 12, 13)
    d.wall(19, 26, 7, 7)
    d.free(23, 24, 7, 7)
    d.wall(26, 26, 7, 14)
    d.wall(28, 29, 16, 17)
    d.wall(31, 32, 1, 3)
    d.free(19, 19, 23, 25)  # corridor ends at the main block's north wall
    d.wall(19, 19, 22, 26)
    return d.a


def _corridor() -> np.ndarray:
    d = _Design(9, 160)
    d.room(1, 7, 0, 159)  # walls rows 1 and 7, corridor rows 2..6 (2.5 m)
    for c0, row, back in ((40, 1, 0), (111, 7, 8)):  # door niches, 1.5 m wide, 0.5 m deep
        d.wall(back, back, c0 - 1, c0 + 3)
        d.free(row, row, c0, c0 + 2)
    return d.a


LAYOUTS: dict[str, Callable[[], np.ndarray]] = {
    "symmetric": _symmetric,
    "office": _office,
    "irregular": _irregular,
    "corridor": _corridor,
}


def _tile_grid(tiles: int) -> tuple[int, int]:
    """Rows x columns of tiles: the most square factorization (8 -> 2 x 4)."""
    rows = max(r for r in range(1, int(math.isqrt(tiles)) + 1) if tiles % r == 0)
    return rows, tiles // rows


def tiled_design(kind: str, tiles: int, *, pillars: int = 2) -> np.ndarray:
    """Design codes of ``tiles`` copies of ``kind`` on a grid of tiles (deterministic).

    Neighbouring tiles share their outer wall. Within a row of tiles the shared wall is opened
    over the rows where both sides are free (the corridor ends join); between rows of tiles a
    3-cell door is opened at the first place where the cells on both sides are free. Tile
    ``i >= 1`` gets ``pillars`` single wall cells at free cells whose 5 x 5 neighbourhood is
    free, chosen by ``numpy.random.default_rng(i)``, so the copies are alike but not
    identical. ``tiles = 1`` is ``kind`` itself.

    Raises
    ------
    InputError
        For an unknown kind or ``tiles < 1``.
    """
    if isinstance(tiles, bool) or int(tiles) != tiles or tiles < 1:
        raise InputError(f"expected a whole number of tiles >= 1, got {tiles!r}", field="tiles")
    base = _design(kind)
    th, tw = base.shape
    n_rows, n_cols = _tile_grid(int(tiles))
    out = np.full((n_rows * (th - 1) + 1, n_cols * (tw - 1) + 1), _EXT, np.int8)
    for i in range(int(tiles)):
        tr, tc = divmod(i, n_cols)
        tile = base.copy()
        if i:
            free = tile == _FREE
            open5 = np.ones_like(free)
            for dr in range(-2, 3):
                for dc in range(-2, 3):
                    open5 &= np.roll(np.roll(free, dr, 0), dc, 1)
            spots = np.flatnonzero(open5)
            rng = np.random.default_rng(i)
            for s in rng.choice(spots, size=min(pillars, len(spots)), replace=False):
                tile.flat[s] = _WALL
        r0, c0 = tr * (th - 1), tc * (tw - 1)
        view = out[r0:r0 + th, c0:c0 + tw]
        np.copyto(view, tile, where=view != _WALL)  # shared walls stay walls
    for tr in range(n_rows):  # join corridor ends within a row of tiles
        r0 = tr * (th - 1)
        for tc in range(1, n_cols):
            c = tc * (tw - 1)
            rows = np.arange(r0 + 1, r0 + th - 1)
            both = (out[rows, c - 1] == _FREE) & (out[rows, c + 1] == _FREE)
            out[rows[both], c] = _FREE
    for tr in range(1, n_rows):  # a door between rows of tiles, in each column of tiles
        r = tr * (th - 1)
        for tc in range(n_cols):
            c0 = tc * (tw - 1)
            for c in range(c0 + 1, c0 + tw - 4):
                span = slice(c, c + 3)
                if (np.all(out[r - 1, span] == _FREE) and np.all(out[r + 1, span] == _FREE)
                        and np.all(out[r - 1, c - 1:c + 4] != _EXT)):
                    out[r, span] = _FREE
                    break
    return out


def design_grid(kind: str) -> OccupancyGrid:
    """The environment's 0.5 m design as an :class:`OccupancyGrid` (what resampling gives)."""
    a = _design(kind)
    cells = np.select([a == _WALL, a == _FREE], [OCCUPIED, FREE], UNKNOWN).astype(np.int8)
    return OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, LAYOUT_RESOLUTION_M, *a.shape))


def _design(kind: str) -> np.ndarray:
    base, sep, count = kind.rpartition("-tiled-")
    if sep and base in LAYOUTS and count.isdigit():
        return tiled_design(base, int(count))
    try:
        return LAYOUTS[kind]()
    except KeyError:
        raise InputError(f"unknown environment {kind!r} (known: {', '.join(LAYOUTS)})",
                         field="kind") from None


def render_design(design: np.ndarray) -> OccupancyGrid:
    """Render design codes (0 exterior, 1 free, 2 wall; 0.5 m) at 0.05 m (see module doc)."""
    rows, cols = design.shape
    state = np.select([design == _FREE, design == _WALL], [FREE, OCCUPIED], UNKNOWN)
    cells = np.repeat(np.repeat(state, _K, 0), _K, 1).astype(np.int8)
    padded = np.pad(design, 1, constant_values=_EXT)
    lo, hi = _CORE
    side = np.zeros(_K, np.int64)  # -1 / 0 / +1: which neighbour a pixel row/col faces
    side[:lo] = -1
    side[hi:] = 1
    for r, c in zip(*np.nonzero(design == _WALL), strict=True):
        block = np.empty((_K, _K), np.int8)
        for a in range(_K):
            for b in range(_K):
                oy, ox = side[a], side[b]
                states = [padded[r + 1 + dy, c + 1 + dx]
                          for dy, dx in ((oy, 0), (0, ox), (oy, ox)) if (dy, dx) != (0, 0)]
                if _FREE in states:
                    block[a, b] = FREE
                elif _EXT in states:
                    block[a, b] = UNKNOWN
                else:
                    block[a, b] = OCCUPIED
        block[lo:hi, lo:hi] = OCCUPIED
        if padded[r + 1, c + 2] == _WALL:
            block[lo:hi, lo:] = OCCUPIED
        if padded[r + 1, c] == _WALL:
            block[lo:hi, :hi] = OCCUPIED
        if padded[r + 2, c + 1] == _WALL:
            block[lo:, lo:hi] = OCCUPIED
        if padded[r, c + 1] == _WALL:
            block[:hi, lo:hi] = OCCUPIED
        cells[r * _K:(r + 1) * _K, c * _K:(c + 1) * _K] = block
    raster = Raster(0.0, 0.0, 0.0, NATIVE_RESOLUTION_M, rows * _K, cols * _K)
    return OccupancyGrid(cells, raster)


def make_environment(kind: str) -> OccupancyGrid:
    """The synthetic environment ``kind`` at 0.05 m (see the module docstring).

    Raises
    ------
    InputError
        For an unknown kind, listing the known ones.
    """
    return render_design(_design(kind))


ENVIRONMENTS: dict[str, Callable[[], OccupancyGrid]] = {
    kind: (lambda kind=kind: make_environment(kind)) for kind in LAYOUTS
}
