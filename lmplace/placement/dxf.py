"""A reflector layout as a DXF drawing over the map's walls (``lmplace check ... --dxf``).

Layers: ``WALLS`` (the boundary between occupied and free native pixels, as lines merged
along rows and columns), ``REFLECTORS`` (a circle at each mount point, a line along its
normal, its id), ``UNCOVERED`` (a cross on each place that fails the coverage rule, when a
report is given). Units are metres in the map frame (``$INSUNITS`` 6), so a CAD drawing of the
building can be laid under it with the map's origin. Needs the optional ``ezdxf`` package
(``pip install 'lmplace[dxf]'``).

References
----------
ezdxf documentation, https://ezdxf.readthedocs.io (``ezdxf.new``, ``msp.add_line``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmplace.errors import InputError

__all__ = ["wall_segments", "write_layout_dxf"]


def wall_segments(grid) -> np.ndarray:
    """Segments ``(S, 2, 2)`` (map frame, metres) along every face between an occupied native
    pixel and a free or unknown one, consecutive faces merged into one segment."""
    occ = grid.occupied
    rows, cols = occ.shape
    pad = np.pad(occ, 1, constant_values=False)
    segs = []
    # horizontal faces: between row r-1 and r (y = r), where exactly one side is occupied
    horiz = pad[1:, 1:-1] != pad[:-1, 1:-1]  # (rows + 1, cols)
    for r in range(rows + 1):
        segs += [((c0, r), (c1, r)) for c0, c1 in _runs(horiz[r])]
    vert = pad[1:-1, 1:] != pad[1:-1, :-1]  # (rows, cols + 1)
    for c in range(cols + 1):
        segs += [((c, r0), (c, r1)) for r0, r1 in _runs(vert[:, c])]
    if not segs:
        return np.zeros((0, 2, 2))
    local = np.asarray(segs, dtype=np.float64) * grid.raster.resolution_m
    return grid.raster.to_map(local.reshape(-1, 2)).reshape(-1, 2, 2)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, end)`` of the runs of True (end exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(d[::2].tolist(), d[1::2].tolist(), strict=True))


def write_layout_dxf(path, grid, reflectors, *, report=None, normal_length_m: float = 0.3,
                     marker_radius_m: float = 0.05) -> Path:
    """Write the drawing (module docstring); returns the path.

    Parameters
    ----------
    path : path
    grid : OccupancyGrid
        The native map (``OccupancyGridMap.grid``).
    reflectors : lmplace.sensing.reflector.Reflectors
    report : lmplace.placement.coverage.CoverageReport, optional
        Its uncovered places are marked.
    """
    try:
        import ezdxf
    except ImportError:
        raise InputError("DXF export needs the ezdxf package: pip install 'lmplace[dxf]'",
                         field="--dxf") from None
    from lmplace._io import output_file

    path = Path(path)
    output_file(path)
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 6  # metres
    for name, color in (("WALLS", 7), ("REFLECTORS", 1), ("UNCOVERED", 3)):
        doc.layers.add(name, color=color)
    msp = doc.modelspace()
    for a, b in wall_segments(grid):
        msp.add_line(tuple(a), tuple(b), dxfattribs={"layer": "WALLS"})
    for i, sid in enumerate(reflectors.ids):
        p, n = reflectors.xy[i], reflectors.normals[i]
        msp.add_circle(tuple(p), marker_radius_m, dxfattribs={"layer": "REFLECTORS"})
        msp.add_line(tuple(p), tuple(p + normal_length_m * n), dxfattribs={"layer": "REFLECTORS"})
        msp.add_text(str(int(sid)), height=0.15, dxfattribs={"layer": "REFLECTORS"}
                     ).set_placement(tuple(p + (normal_length_m + 0.05) * n))
    if report is not None:
        h = 0.15
        for x, y in report.place_xy[~report.covered]:
            msp.add_line((x - h, y - h), (x + h, y + h), dxfattribs={"layer": "UNCOVERED"})
            msp.add_line((x - h, y + h), (x + h, y - h), dxfattribs={"layer": "UNCOVERED"})
    tmp = path.with_name(path.name + ".tmp")
    doc.saveas(tmp)
    tmp.replace(path)
    return path
