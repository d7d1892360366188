"""Resampling occupancy grids to the working resolution (docs/design.md, section 3).

A working cell is **occupied** if any source cell in it is occupied (thin walls survive), else
**free** if at least half of its source cells are free, else **unknown**. Source cells are
assigned to working cells by their centres (a centre on a boundary goes to the upper cell), so
ratios need not be integers; working cells at the far edges may cover fewer source cells (partial
cells), and the rule counts only the source cells present (a sliver holding no source centre is
unknown). When the working resolution is finer than the source, a working cell that holds no
source centre takes the value of the source cell holding its own centre.

The working raster has the same origin and yaw as the source and
``ceil(rows * resolution / working_resolution)`` rows (likewise columns).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["working_shape", "source_to_target_index", "resample_cells"]

_REL_TOL = 1e-9


def working_shape(rows: int, cols: int, resolution_m: float,
                  working_resolution_m: float) -> tuple[int, int]:
    """Rows and columns of the working raster (``ceil``, tolerant to rounding of the ratio)."""
    ratio = resolution_m / working_resolution_m

    def n(k: int) -> int:
        x = k * ratio
        return max(1, math.ceil(x - _REL_TOL * max(1.0, x)))

    return n(rows), n(cols)


def source_to_target_index(n_source: int, resolution_m: float, working_resolution_m: float,
                           n_target: int) -> np.ndarray:
    """Working index ``(n_source,)`` holding each source cell's centre, along one axis.

    Cells are half-open; a centre on a working boundary (exactly, up to a relative rounding
    tolerance of 1e-9 cell) belongs to the upper cell.
    """
    centres = (np.arange(n_source) + 0.5) * (resolution_m / working_resolution_m)
    return np.minimum(np.floor(centres + _REL_TOL).astype(np.int64), n_target - 1)


def resample_cells(cells: np.ndarray, resolution_m: float,
                   working_resolution_m: float) -> np.ndarray:
    """Resample int8 cells (``1`` occupied, ``0`` free, ``-1`` unknown) by the rule above.

    Parameters
    ----------
    cells : ndarray of int8, shape (rows, cols)
        Source cells, row 0 at the bottom.
    resolution_m, working_resolution_m : float
        Source and working cell sizes, metres.

    Returns
    -------
    ndarray of int8, shape ``working_shape(rows, cols, ...)``
    """
    rows, cols = cells.shape
    wrows, wcols = working_shape(rows, cols, resolution_m, working_resolution_m)
    ri = source_to_target_index(rows, resolution_m, working_resolution_m, wrows)
    ci = source_to_target_index(cols, resolution_m, working_resolution_m, wcols)
    flat = (ri[:, None] * wcols + ci[None, :]).ravel()
    size = wrows * wcols
    total = np.bincount(flat, minlength=size)
    n_occ = np.bincount(flat, weights=(cells == 1).ravel(), minlength=size)
    n_free = np.bincount(flat, weights=(cells == 0).ravel(), minlength=size)
    out = np.full(size, -1, np.int8)
    out[(total > 0) & (2 * n_free >= total)] = 0
    out[n_occ > 0] = 1
    empty = np.flatnonzero(total == 0)
    if len(empty):  # finer working grid: take the source cell holding the working centre
        wr, wc = np.divmod(empty, wcols)
        sr = np.floor((wr + 0.5) * (working_resolution_m / resolution_m)).astype(np.int64)
        sc = np.floor((wc + 0.5) * (working_resolution_m / resolution_m)).astype(np.int64)
        ok = (sr < rows) & (sc < cols)
        out[empty[ok]] = cells[sr[ok], sc[ok]]
    return out.reshape(wrows, wcols)
