"""Helpers of the reliability tests (docs/reliability.md): a small walled map, running the CLI
in-process and checking that a refusal is one line."""

from __future__ import annotations

import numpy as np

from lmplace.cli import main
from lmplace.maps.grid import OccupancyGrid
from lmplace.types import Raster


def box_grid(n: int = 20, resolution_m: float = 0.1) -> OccupancyGrid:
    """A walled ``n x n`` room with a pillar."""
    cells = np.zeros((n, n), dtype=np.int8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = 1
    cells[n // 2, n // 3] = 1
    return OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, resolution_m, n, n))


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``lmplace argv`` in this process: (status, stdout, stderr)."""
    status = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def one_error_line(err: str) -> str:
    """The stderr of a refused command: exactly one line, no traceback."""
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert "Traceback" not in err
    assert len(lines) == 1, err
    return lines[0]
