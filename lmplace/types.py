"""Typed values that flow between the steps (map → states → scans → uniqueness → placement → ...).

Shapes are documented per field; positions are metres in the map frame, angles radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Raster:
    """A regular grid placed in the map frame.

    Cell ``(row, col)`` covers ``[col, col+1) x [row, row+1)`` times ``resolution_m`` in the
    raster's local frame, whose origin is ``(origin_x_m, origin_y_m)`` in the map frame, rotated
    by ``yaw_rad`` (ROS map_server's ``origin``). Row 0 is the bottom row (y up), unlike image rows.
    Flat cell ids are ``row * cols + col``.
    """

    origin_x_m: float
    origin_y_m: float
    yaw_rad: float
    resolution_m: float
    rows: int
    cols: int

    def __post_init__(self):
        if not (self.resolution_m > 0 and np.isfinite(self.resolution_m)):
            raise ValueError(f"resolution_m must be > 0, got {self.resolution_m}")
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"raster must have at least one cell, got {self.rows}x{self.cols}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def size(self) -> int:
        return self.rows * self.cols

    def to_local(self, xy: np.ndarray) -> np.ndarray:
        """Map-frame points ``(..., 2)`` to the raster's local frame (metres)."""
        xy = np.asarray(xy, dtype=np.float64)
        d = xy - (self.origin_x_m, self.origin_y_m)
        if self.yaw_rad == 0.0:
            return d
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

    def to_map(self, xy_local: np.ndarray) -> np.ndarray:
        """Local-frame points ``(..., 2)`` to the map frame (metres)."""
        p = np.asarray(xy_local, dtype=np.float64)
        if self.yaw_rad != 0.0:
            c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
            p = np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], -1)
        return p + (self.origin_x_m, self.origin_y_m)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, cols, inside)`` of the cells holding map-frame points ``(..., 2)``."""
        local = self.to_local(xy) / self.resolution_m
        col = np.floor(local[..., 0]).astype(np.int64)
        row = np.floor(local[..., 1]).astype(np.int64)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return row, col, inside

    def sample(self, field: np.ndarray, xy: np.ndarray, outside: float = np.inf) -> np.ndarray:
        """Values of a per-cell ``field`` ``(rows, cols)`` at map-frame points ``(..., 2)``
        (nearest cell; ``outside`` for points off the raster)."""
        row, col, inside = self.cell_of(xy)
        out = np.full(inside.shape, outside, dtype=np.float64)
        out[inside] = field[row[inside], col[inside]]
        return out

    def centres(self, flat_ids: np.ndarray) -> np.ndarray:
        """Map-frame centres ``(n, 2)`` of cells given by flat ids."""
        flat_ids = np.asarray(flat_ids, dtype=np.int64)
        row, col = np.divmod(flat_ids, self.cols)
        local = np.stack([(col + 0.5) * self.resolution_m, (row + 0.5) * self.resolution_m], -1)
        return self.to_map(local)

    def bounds(self) -> tuple[float, float, float, float]:
        """Axis-aligned ``(xmin, ymin, xmax, ymax)`` of the raster in the map frame."""
        w, h = self.cols * self.resolution_m, self.rows * self.resolution_m
        corners = self.to_map(np.array([[0, 0], [w, 0], [0, h], [w, h]], dtype=float))
        lo, hi = corners.min(0), corners.max(0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


@dataclass(frozen=True)
class Sites:
    """Places a landmark can be mounted: stable integer ids and map-frame positions ``(N, 2)``."""

    ids: np.ndarray
    positions: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class FreeSpace:
    """Working-grid cells a robot can be at: map-frame centres ``(M, 2)`` and cell ids ``(M,)``."""

    positions: np.ndarray
    cell_ids: np.ndarray

    def __len__(self) -> int:
        return len(self.cell_ids)


@dataclass(frozen=True)
class DistanceGrid:
    """Euclidean distance (metres, between cell centres) to the nearest obstacle, per cell.

    ``obstacle_m`` has shape ``raster.shape``. Fast kernels look distances up here instead of
    calling :meth:`MapModel.obstacle_distance`; an endpoint off the raster scores ``max_dist``.
    """

    raster: Raster
    obstacle_m: np.ndarray


@dataclass(frozen=True)
class StateSpace:
    """The discrete state space X: free working cells × ``n_theta`` headings.

    ``xy`` ``(M, 2)`` map-frame positions, ``theta`` ``(M,)`` headings in the map frame,
    ``cell_ids`` ``(M,)`` working-cell ids, ``heading_index`` ``(M,)`` in ``0..n_theta-1``.
    States are ordered cell by cell, headings fastest.
    """

    xy: np.ndarray
    theta: np.ndarray
    cell_ids: np.ndarray
    heading_index: np.ndarray
    n_theta: int

    def __len__(self) -> int:
        return len(self.theta)

    @property
    def poses(self) -> np.ndarray:
        """``(M, 3)`` array of ``x, y, theta``."""
        return np.column_stack([self.xy, self.theta])


@dataclass(frozen=True)
class ScanBatch:
    """Laser scans of ``S`` poses with ``K`` beams each.

    ``ranges`` ``(S, K)`` metres, ``inf`` where a beam has no return within the range limit;
    ``hit_ids`` ``(S, K)`` site ids hit (``-1``: none or unknown); ``landmark`` ``(S, K)``
    bool, True where the beam reports a landmark; ``bearings_rad`` ``(K,)`` relative to the
    heading.
    """

    ranges: np.ndarray
    hit_ids: np.ndarray
    landmark: np.ndarray
    bearings_rad: np.ndarray

    def __len__(self) -> int:
        return self.ranges.shape[0]

    def scan(self, i: int) -> Scan:
        return Scan(self.ranges[i], self.landmark[i], self.bearings_rad, self.hit_ids[i])


@dataclass(frozen=True)
class Scan:
    """One laser scan: ``ranges`` ``(K,)`` (``inf``: no return), ``landmark`` ``(K,)`` bool,
    ``bearings_rad`` ``(K,)``, optional ``hit_ids`` ``(K,)`` (known in simulation only)."""

    ranges: np.ndarray
    landmark: np.ndarray
    bearings_rad: np.ndarray
    hit_ids: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ranges)


@dataclass(frozen=True)
class Placement:
    """The result of a placer.

    Attributes
    ----------
    landmark_ids : tuple of int
        New picks, in the order they were chosen (site ids).
    existing_ids : tuple of int
        Landmarks that were installed before and kept.
    objective_trace : ndarray, shape (n + 1,)
        Objective with the existing landmarks plus the first ``k`` picks, ``k = 0..n``
        (NaN where the placer does not evaluate the objective).
    gains : ndarray, shape (n,)
        ``objective_trace[k+1] - objective_trace[k]``.
    stop_count : int
        Picks the stopping rule keeps (``<= n`` when the placer was run past its stop point).
    n_candidates : int
        Candidates the placer chose from.
    placer : str
        Registered name of the placer.
    info : dict
        Extra facts (search radius, epsilon, timings, ...).
    """

    landmark_ids: tuple[int, ...]
    existing_ids: tuple[int, ...]
    objective_trace: np.ndarray
    gains: np.ndarray
    stop_count: int
    n_candidates: int
    placer: str
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def selected_ids(self) -> tuple[int, ...]:
        """Existing landmarks plus the picks the stopping rule keeps."""
        return self.existing_ids + self.landmark_ids[: self.stop_count]


@dataclass(frozen=True, eq=False)
class UniquenessResult:
    """Per-state uniqueness for one landmark set.

    Attributes
    ----------
    log_u : ndarray, shape (M,)
        ``log U(x, m) = -log sum_x~ p(z^{x*} | x~, m)`` (eq. 5, natural log).
    log_un : ndarray, shape (M,)
        Log normalized uniqueness (``"self"``: ``log p(z^{x*}|x,m) + log U``; ``"bound"``:
        ``log U + min_x log p(z^{x*}|x,∅)``).
    landmark_ids : tuple of int
    engine : str
        The engine's registered name (``"reference"``, ``"fast"``, ...).
    seconds : float
        Wall time of the evaluation (the fast engine's one-off screening is in ``info``).
    normalization : str
    info : dict
        Engine facts (surviving pairs, ...).
    """

    log_u: np.ndarray
    log_un: np.ndarray
    landmark_ids: tuple[int, ...]
    engine: str
    seconds: float
    normalization: str = "self"
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def u(self) -> np.ndarray:
        """``U(x, m)`` ``(M,)`` (may under/overflow; prefer ``log_u``)."""
        return np.exp(self.log_u)

    @property
    def u_n(self) -> np.ndarray:
        """Normalized uniqueness ``(M,)``, in ``(0, 1]`` for ``"self"``."""
        return np.exp(self.log_un)

    @property
    def average(self) -> float:
        """Mean normalized uniqueness (eq. 6)."""
        return float(np.mean(self.u_n))

    @property
    def minimum(self) -> float:
        """Minimum normalized uniqueness (*min u*)."""
        return float(np.min(self.u_n))
