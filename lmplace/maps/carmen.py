"""CARMEN text logs: laser scans, odometry and (corrected) poses; building a map from a log.

Only ``FLASER`` and ``ODOM`` lines are read (formats in ``shared/data/logs/FORMAT.md``)::

    FLASER n r_1 .. r_n  x y theta  odom_x odom_y odom_theta  ipc_ts host logger_ts
    ODOM x y theta tv rv accel ipc_ts host logger_ts

Every other message (``PARAM``, ``NEFF``, ``SYNC``, comments, ...) is skipped. In the
GMapping-corrected Radish logs the pose on each FLASER line is the corrected pose (ground truth)
and the ODOM chain is re-anchored to it after every scan, so the last ODOM before scan ``k+1``
taken relative to scan ``k``'s pose is a noisy odometry increment.

References
----------
CARMEN robot navigation toolkit, log file format (``carmen/src/logtools``);
Radish data sets (Howard & Roy, 2003).
"""

from __future__ import annotations

import gzip
import math
import warnings
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lmplace._io import check_input_file
from lmplace.errors import InputError, LmplaceWarning
from lmplace.geometry import relative_pose, wrap_angle

_ODOM_TOKENS = 10
#: Largest log file read (bytes; the Radish logs are tens of MB).
MAX_LOG_BYTES = 8_000_000_000
#: Longest line read (a FLASER line of 1,000 beams is under 10 kB).
MAX_LINE_CHARS = 1_000_000
#: Peak bytes held per range reading while the log is parsed (a Python float in a list,
#: then the float64 arrays).
BYTES_PER_READING = 48


@dataclass(frozen=True)
class MapTransform:
    """Rigid transform from a log's frame to a map's frame: ``p_map = Rot(yaw)·p_log + t``.

    Headings gain ``yaw``. ``x_m, y_m`` is the translation ``t`` (metres).
    """

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0

    @classmethod
    def parse(cls, text: str, *, field: str = "--map-transform") -> MapTransform:
        """From ``"x,y,yaw_deg"`` (InputError otherwise)."""
        parts = [p.strip() for p in str(text).split(",")]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = []
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise InputError(f"expected x,y,yaw_deg (three numbers), got {text!r}", field=field)
        return cls(*values)

    def apply(self, poses: np.ndarray) -> np.ndarray:
        """Transform poses ``(..., 3)`` (or points ``(..., 2)``) from the log to the map frame."""
        p = np.asarray(poses, dtype=np.float64)
        yaw = math.radians(self.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        out = p.copy()
        out[..., 0] = c * p[..., 0] - s * p[..., 1] + self.x_m
        out[..., 1] = s * p[..., 0] + c * p[..., 1] + self.y_m
        if p.shape[-1] >= 3:
            out[..., 2] = wrap_angle(p[..., 2] + yaw)
        return out


@dataclass(frozen=True)
class CarmenLog:
    """Scans of a CARMEN log, in file order.

    Attributes
    ----------
    ranges : ndarray, shape (S, K)
        Metres; ``inf`` for no return (maximum readings and readings <= 0).
    bearings_rad : ndarray, shape (K,)
        ``linspace(-pi/2, pi/2, K)`` relative to the heading.
    poses : ndarray, shape (S, 3)
        The pose on each FLASER line (corrected: ground truth in the Radish logs).
    odometry : ndarray, shape (S, 3)
        ``odometry[k]`` (``k >= 1``) is the increment from scan ``k-1`` to scan ``k`` in the
        robot frame of scan ``k-1``: the last ODOM before scan ``k`` relative to scan
        ``k-1``'s pose; when no ODOM line lies between them, the difference of the FLASER lines'
        odometry poses. ``odometry[0]`` is zero.
    odom_poses : ndarray, shape (S, 3)
        The odometry pose on each FLASER line.
    timestamps : ndarray, shape (S,)
        ``ipc_ts`` of each FLASER line (seconds).
    max_reading_m : float
        Readings at or above this were taken as no return (``inf`` if none).
    line_numbers : ndarray, shape (S,)
        1-based line of each FLASER line in the file.
    skipped : int
        Malformed lines skipped (``skip_malformed=True``).
    source : str
        The file read.
    odom_yaw_rad : float
        Rotation of the frame ``odom_poses`` are given in against the odometry's own frame
        (:meth:`transformed` adds the map transform's yaw; nav2's update trigger works on the
        odometry frame's axes).
    """

    ranges: np.ndarray
    bearings_rad: np.ndarray
    poses: np.ndarray
    odometry: np.ndarray
    odom_poses: np.ndarray
    timestamps: np.ndarray
    max_reading_m: float
    line_numbers: np.ndarray
    skipped: int = 0
    source: str = ""
    info: dict = field(default_factory=dict)
    odom_yaw_rad: float = 0.0

    def __len__(self) -> int:
        return self.ranges.shape[0]

    @property
    def n_beams(self) -> int:
        return self.ranges.shape[1]

    def transformed(self, transform: MapTransform) -> CarmenLog:
        """The log with ``poses`` and ``odom_poses`` mapped by ``transform`` (increments,
        being relative, are unchanged)."""
        return replace(self, poses=transform.apply(self.poses),
                       odom_poses=transform.apply(self.odom_poses),
                       odom_yaw_rad=self.odom_yaw_rad + math.radians(transform.yaw_deg))

    def slice(self, start: int = 0, stop: int | None = None) -> CarmenLog:
        """Scans ``start:stop``; the first kept scan's odometry becomes zero."""
        s = slice(start, stop)
        odo = self.odometry[s].copy()
        if len(odo):
            odo[0] = 0.0
        return replace(self, ranges=self.ranges[s], poses=self.poses[s], odometry=odo,
                       odom_poses=self.odom_poses[s], timestamps=self.timestamps[s],
                       line_numbers=self.line_numbers[s])

    def scan(self, k: int):
        """Scan ``k`` as a :class:`lmplace.types.Scan` (no landmark detections)."""
        from lmplace.types import Scan

        r = self.ranges[k]
        return Scan(r, np.zeros(r.shape, dtype=bool), self.bearings_rad)

    def endpoints(self, k: int, max_range_m: float = math.inf) -> np.ndarray:
        """Map-frame endpoints ``(n, 2)`` of scan ``k``'s returns within ``max_range_m``."""
        r = self.ranges[k]
        ok = np.isfinite(r) & (r <= max_range_m)
        x, y, th = self.poses[k]
        a = th + self.bearings_rad[ok]
        return np.column_stack([x + r[ok] * np.cos(a), y + r[ok] * np.sin(a)])


def _open_text(path: Path):
    with open(path, "rb") as fh:
        magic = fh.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _floats(tokens, what: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what}: non-finite value")
    return values


def read_carmen_log(path, *, skip_malformed: bool = False,
                    max_reading_m: float | None = None, check_truth: bool = True) -> CarmenLog:
    """Read FLASER scans and ODOM odometry from a CARMEN log (plain or gzip).

    Parameters
    ----------
    path : str or Path
        The log file (gzip detected by its magic bytes).
    skip_malformed : bool
        Skip malformed or truncated FLASER/ODOM lines (counted in ``skipped``) instead of
        raising.
    max_reading_m : float, optional
        Readings ``>=`` this mean no return (``inf``). By default the largest reading of the
        log is taken when it occurs more than once (the laser's maximum value: 81.83 m in
        Intel, 81.91 m in Freiburg 079, 50 m in ACES); readings ``<= 0`` are always no return.
    check_truth : bool
        Compare the odometry with the corrected poses (:func:`check_odometry`) and warn in one
        line when they disagree (an odometry that never reverses, or often far off).

    Returns
    -------
    CarmenLog

    Raises
    ------
    InputError
        ``path: line N: ...`` for a malformed line (unless skipped), scans of different beam
        counts, or a log without FLASER lines.
    """
    path = Path(path)
    ranges: list[list[float]] = []
    poses, odom_poses, stamps, lines = [], [], [], []
    last_odom: list[np.ndarray | None] = []  # per scan k: the last ODOM pose before scan k
    pending_odom = None
    skipped = 0
    n_beams = None
    lineno = 0
    from lmplace.resources import check_memory, default_memory_limit_bytes

    check_input_file(path, what="CARMEN log", max_bytes=MAX_LOG_BYTES)
    limit = default_memory_limit_bytes()  # once: reading /proc per scan would be slow
    reading_budget = limit // (BYTES_PER_READING * 2)
    readings = 0
    n_negative = 0
    try:
        fh = _open_text(path)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=path) from None
    with fh:
        while True:
            try:
                line = fh.readline(MAX_LINE_CHARS + 1)
            except (EOFError, OSError, zlib.error) as exc:
                raise InputError(f"truncated or corrupt compressed file ({str(exc)[:80]})",
                                 source=path, field=f"line {lineno + 1}") from None
            if not line:
                break
            lineno += 1
            if len(line) > MAX_LINE_CHARS:
                raise InputError(f"line longer than {MAX_LINE_CHARS:,} characters (not a "
                                 "CARMEN log?)", source=path, field=f"line {lineno}")
            tokens = line.split()
            if not tokens:
                continue
            kind = tokens[0]
            if kind not in ("FLASER", "ODOM"):
                continue
            try:
                if kind == "ODOM":
                    if len(tokens) < _ODOM_TOKENS:
                        raise ValueError(f"ODOM needs {_ODOM_TOKENS} fields, got {len(tokens)}")
                    pending_odom = np.array(_floats(tokens[1:4], "ODOM pose"))
                    continue
                if len(tokens) < 2:
                    raise ValueError("FLASER without a beam count")
                try:
                    n = int(tokens[1])
                except ValueError:
                    raise ValueError(f"FLASER beam count {tokens[1]!r} is not an integer") from None
                if n < 1:
                    raise ValueError(f"FLASER beam count must be >= 1, got {n}")
                need = n + 11
                if len(tokens) < need:
                    raise ValueError(f"FLASER with {n} beams needs {need} fields, got "
                                     f"{len(tokens)} (truncated?)")
                if n_beams is not None and n != n_beams:
                    raise ValueError(f"FLASER has {n} beams, earlier scans {n_beams}")
                r = _floats(tokens[2:2 + n], "FLASER ranges")
                pose = _floats(tokens[2 + n:5 + n], "FLASER pose")
                opose = _floats(tokens[5 + n:8 + n], "FLASER odometry pose")
                ts = _floats(tokens[8 + n:9 + n], "FLASER timestamp")[0]
            except ValueError as exc:
                if skip_malformed:
                    skipped += 1
                    continue
                raise InputError(str(exc), source=path, field=f"line {lineno}") from None
            n_beams = n
            readings += n
            if readings > reading_budget:  # checked as each scan is read, not every few
                check_memory(readings * BYTES_PER_READING * 2, limit,
                             f"reading the log {path} ({len(ranges) + 1:,} scans so far)",
                             shrink="cut the log into parts (a study's scans = [start, stop])")
            n_negative += sum(1 for v in r if v < 0)
            ranges.append(r)
            poses.append(pose)
            odom_poses.append(opose)
            stamps.append(ts)
            lines.append(lineno)
            last_odom.append(pending_odom)
            pending_odom = None
    if not ranges:
        raise InputError("no FLASER lines found", source=path)
    if n_negative:
        warnings.warn(f"{path}: {n_negative:,} negative range readings taken as no return",
                      LmplaceWarning, stacklevel=2)
    rng = np.asarray(ranges, dtype=np.float64)
    if max_reading_m is None:
        top = float(rng.max())
        max_reading_m = top if np.count_nonzero(rng == top) > 1 else math.inf
    elif not (max_reading_m > 0):
        raise InputError(f"max_reading_m must be > 0, got {max_reading_m}", source=path)
    rng = np.where((rng >= max_reading_m) | (rng <= 0.0), np.inf, rng)
    poses_a = np.asarray(poses, dtype=np.float64)
    odom_a = np.asarray(odom_poses, dtype=np.float64)
    poses_a[:, 2] = wrap_angle(poses_a[:, 2])
    odom_a[:, 2] = wrap_angle(odom_a[:, 2])
    increments = np.zeros_like(poses_a)
    for k in range(1, len(poses_a)):
        o = last_odom[k]
        if o is not None:
            increments[k] = relative_pose(poses_a[k - 1], o)
        else:
            increments[k] = relative_pose(odom_a[k - 1], odom_a[k])
    n = rng.shape[1]
    log = CarmenLog(
        ranges=rng,
        bearings_rad=np.linspace(-np.pi / 2, np.pi / 2, n),
        poses=poses_a,
        odometry=increments,
        odom_poses=odom_a,
        timestamps=np.asarray(stamps, dtype=np.float64),
        max_reading_m=float(max_reading_m),
        line_numbers=np.asarray(lines, dtype=np.int64),
        skipped=skipped,
        source=str(path),
    )
    if check_truth:
        warn_on_odometry(log)
    return log


# -- building a map from a corrected log ----------------------------------------------------

def _traverse_kernel():
    import numba as nb

    @nb.njit(cache=True, nogil=True)
    def count(x0, y0, x1, y1, is_hit, rows, cols, hits, passes):
        """Amanatides-Woo traversal from (x0, y0) to (x1, y1) (cell units): every cell before
        the end cell gets a pass, the end cell a hit (if is_hit) or a pass.

        A beam through a grid vertex steps diagonally: the two cells touching the vertex get no
        pass (the beam only grazed them, so it proves neither free; as in
        :mod:`lmplace.maps.raycast`, a corner between two cells is not an opening)."""
        for i in range(x0.shape[0]):
            cx = int(math.floor(x0[i]))
            cy = int(math.floor(y0[i]))
            ex = int(math.floor(x1[i]))
            ey = int(math.floor(y1[i]))
            dx = x1[i] - x0[i]
            dy = y1[i] - y0[i]
            sx = 1 if dx > 0 else -1
            sy = 1 if dy > 0 else -1
            tdx = abs(1.0 / dx) if dx != 0 else math.inf
            tdy = abs(1.0 / dy) if dy != 0 else math.inf
            if dx > 0:
                tmx = (cx + 1 - x0[i]) * tdx
            elif dx < 0:
                tmx = (x0[i] - cx) * tdx
            else:
                tmx = math.inf
            if dy > 0:
                tmy = (cy + 1 - y0[i]) * tdy
            elif dy < 0:
                tmy = (y0[i] - cy) * tdy
            else:
                tmy = math.inf
            n_max = abs(ex - cx) + abs(ey - cy) + 1
            # vertex tolerance: 1e-9 cells along the beam, in units of the segment parameter
            tol = 1e-9 / max(math.hypot(dx, dy), 1e-300)
            t_enter = 0.0
            for _ in range(n_max):
                if (cx == ex and cy == ey) or t_enter >= 1.0:
                    break
                if 0 <= cx < cols and 0 <= cy < rows:
                    passes[cy, cx] += 1
                if abs(tmx - tmy) <= tol:
                    t_enter = max(tmx, tmy)
                    tmx += tdx
                    tmy += tdy
                    cx += sx
                    cy += sy
                elif tmx < tmy:
                    t_enter = tmx
                    tmx += tdx
                    cx += sx
                else:
                    t_enter = tmy
                    tmy += tdy
                    cy += sy
            if 0 <= ex < cols and 0 <= ey < rows:
                if is_hit[i]:
                    hits[ey, ex] += 1
                else:
                    passes[ey, ex] += 1

    return count


_COUNT = None


def count_hits_and_passes(log: CarmenLog, raster, max_range_m: float = 10.0, *,
                          clear_no_return: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per cell of ``raster``: how many beam endpoints fell in it (``hits``) and how many beams
    passed through it (``passes``), ``(rows, cols)`` int32 each.

    Returns within ``max_range_m`` end in a hit; longer returns clear the cells up to
    ``max_range_m`` without a hit; no-return beams are ignored unless ``clear_no_return``.
    """
    global _COUNT
    if _COUNT is None:
        _COUNT = _traverse_kernel()
    hits = np.zeros(raster.shape, dtype=np.int32)
    passes = np.zeros(raster.shape, dtype=np.int32)
    res = raster.resolution_m
    for k in range(len(log)):
        r = log.ranges[k]
        use = np.isfinite(r) | clear_no_return
        rr = np.minimum(np.where(np.isfinite(r), r, max_range_m), max_range_m)[use]
        is_hit = (np.isfinite(r) & (r <= max_range_m))[use]
        x, y, th = log.poses[k]
        a = th + log.bearings_rad[use]
        origin = raster.to_local(np.array([[x, y]]))[0] / res
        ends = raster.to_local(np.column_stack([x + rr * np.cos(a), y + rr * np.sin(a)])) / res
        n = len(rr)
        _COUNT(np.full(n, origin[0]), np.full(n, origin[1]), ends[:, 0].copy(),
               ends[:, 1].copy(), is_hit, raster.rows, raster.cols, hits, passes)
    return hits, passes


def build_map_from_log(log: CarmenLog, resolution_m: float, *, max_range_m: float = 10.0,
                       margin_m: float = 1.0, log_odds_hit: float = 0.85,
                       log_odds_pass: float = -0.4, occupied_thresh: float = 0.65,
                       free_thresh: float = 0.196, clear_no_return: bool = False):
    """Occupancy grid of a log with corrected poses: the standard inverse sensor model.

    Each cell's log-odds is ``hits · log_odds_hit + passes · log_odds_pass`` (defaults: a hit
    is p = 0.7, a pass p = 0.4, as in GMapping/Thrun table 9.2); a cell is occupied when its
    probability exceeds ``occupied_thresh``, free below ``free_thresh`` and unknown otherwise
    (the ROS map_server defaults). The grid (axis-aligned, origin at the lower-left corner)
    covers every pose and used endpoint plus ``margin_m``.

    Returns
    -------
    OccupancyGrid

    References
    ----------
    Thrun, Burgard, Fox, *Probabilistic Robotics* (2005), table 9.1-9.2 (occupancy grid
    mapping with an inverse sensor model).
    """
    from lmplace.maps.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
    from lmplace.types import Raster

    if not (resolution_m > 0 and math.isfinite(resolution_m)):
        raise InputError(f"expected a number > 0, got {resolution_m}", field="resolution")
    if not (max_range_m > 0):
        raise InputError(f"expected a number > 0, got {max_range_m}", field="max_range")
    if not (0 < free_thresh < occupied_thresh < 1):
        raise InputError("expected 0 < free_thresh < occupied_thresh < 1", field="thresholds")
    pts = [log.poses[:, :2]]
    for k in range(len(log)):
        r = log.ranges[k]
        use = np.isfinite(r) | clear_no_return
        rr = np.minimum(np.where(np.isfinite(r), r, max_range_m), max_range_m)[use]
        a = log.poses[k, 2] + log.bearings_rad[use]
        pts.append(log.poses[k, :2] + rr[:, None] * np.column_stack([np.cos(a), np.sin(a)]))
    allp = np.concatenate(pts)
    lo = np.floor((allp.min(0) - margin_m) / resolution_m) * resolution_m
    hi = allp.max(0) + margin_m
    cols = int(math.ceil((hi[0] - lo[0]) / resolution_m))
    rows = int(math.ceil((hi[1] - lo[1]) / resolution_m))
    if rows * cols > 200_000_000:
        raise InputError(f"the map would have {rows}x{cols} cells; use a coarser resolution",
                         field="resolution")
    raster = Raster(float(lo[0]), float(lo[1]), 0.0, float(resolution_m), rows, cols)
    hits, passes = count_hits_and_passes(log, raster, max_range_m,
                                         clear_no_return=clear_no_return)
    lodds = hits * log_odds_hit + passes * log_odds_pass
    p = 1.0 / (1.0 + np.exp(-lodds))
    cells = np.full(raster.shape, UNKNOWN, dtype=np.int8)
    cells[p < free_thresh] = FREE
    cells[p > occupied_thresh] = OCCUPIED
    return OccupancyGrid(cells, raster)


# -- odometry against the truth ------------------------------------------------------------------

#: An increment going back more than this (metres along the heading) counts as backward.
BACKWARD_M = 0.03
#: An increment is "off" when its translation differs from the truth's by more than this...
OFF_M = 0.25
#: ... or its turn by more than this (degrees).
OFF_DEG = 20.0
#: A log warns when more than this share of its increments is off.
OFF_SHARE = 0.05
#: ... or when its odometry never goes backward while the truth does at least this often.
MIN_REVERSALS = 5


@dataclass(frozen=True)
class OdometryCheck:
    """How a log's odometry increments compare with the increments of its truth poses.

    Attributes (scan indices ``k``: the increment from scan ``k-1`` to ``k``)
    ----------
    n_increments : int
    truth_backward : ndarray of int
        Where the truth goes back more than :data:`BACKWARD_M` along its heading.
    odometry_backward : ndarray of int
        Where the odometry does.
    reversed_as_forward : ndarray of int
        Where the truth goes back (as above) and the odometry forward.
    off : ndarray of int
        Where the odometry's translation differs from the truth's by more than ``off_m`` or its
        turn by more than ``off_deg``.
    error_m, error_deg : ndarray, shape (S - 1,)
        Per increment: translation and turn difference.
    """

    n_increments: int
    truth_backward: np.ndarray
    odometry_backward: np.ndarray
    reversed_as_forward: np.ndarray
    off: np.ndarray
    error_m: np.ndarray
    error_deg: np.ndarray
    off_m: float = OFF_M
    off_deg: float = OFF_DEG

    @property
    def never_reverses(self) -> bool:
        """The odometry never goes backward while the truth does (:data:`MIN_REVERSALS` times or
        more): its translation has no sign."""
        return len(self.odometry_backward) == 0 and len(self.truth_backward) >= MIN_REVERSALS

    @property
    def too_often_off(self) -> bool:
        return len(self.off) > OFF_SHARE * max(self.n_increments, 1)

    @property
    def ok(self) -> bool:
        return not (self.never_reverses or self.too_often_off)

    def warning(self, source: str = "") -> str | None:
        """One line for a log whose odometry disagrees with its truth, or None."""
        if self.ok:
            return None
        parts = []
        if self.never_reverses:
            parts.append(f"its odometry never goes backward while the truth does "
                         f"{len(self.truth_backward):,} times (first scans "
                         f"{_first(self.truth_backward)})")
        if self.too_often_off:
            parts.append(f"{len(self.off):,} of {self.n_increments:,} increments are off the "
                         f"truth by more than {self.off_m:g} m or {self.off_deg:g} deg (first "
                         f"scans {_first(self.off)})")
        prefix = f"{source}: " if source else ""
        return (prefix + "; ".join(parts) + "; see `lmplace maps check-log`, "
                "`localize --odometry-sign-from-truth`")

    def report(self) -> str:
        """The full diagnosis, several lines."""
        e, d = self.error_m, self.error_deg
        lines = [
            f"increments: {self.n_increments:,}",
            f"truth goes back > {BACKWARD_M * 100:g} cm: {len(self.truth_backward):,} "
            f"(first scans {_first(self.truth_backward)})",
            f"odometry goes back > {BACKWARD_M * 100:g} cm: {len(self.odometry_backward):,} "
            f"(first scans {_first(self.odometry_backward)})",
            f"truth back, odometry forward: {len(self.reversed_as_forward):,} (first scans "
            f"{_first(self.reversed_as_forward)})",
            f"off by > {self.off_m:g} m or > {self.off_deg:g} deg: {len(self.off):,} (first "
            f"scans {_first(self.off)})",
        ]
        if len(e):
            lines.append(f"translation error per increment: median {np.median(e):.3f} m, 95th "
                         f"percentile {np.percentile(e, 95):.3f} m, max {e.max():.3f} m")
            lines.append(f"turn error per increment: median {np.median(d):.2f} deg, 95th "
                         f"percentile {np.percentile(d, 95):.2f} deg, max {d.max():.2f} deg")
        if self.never_reverses:
            lines.append("verdict: the odometry's translation has no sign (it never reverses); "
                         "`localize --odometry-sign-from-truth` restores it from the truth")
        elif self.too_often_off:
            lines.append("verdict: the odometry is often far off the truth")
        else:
            lines.append("verdict: odometry consistent with the truth")
        return "\n".join(lines)


def _first(idx: np.ndarray, n: int = 5) -> str:
    if not len(idx):
        return "none"
    head = ", ".join(str(int(k)) for k in idx[:n])
    return head + (", ..." if len(idx) > n else "")


def truth_increments(log: CarmenLog) -> np.ndarray:
    """Increments ``(S, 3)`` of the truth poses (robot frame of the previous scan; row 0 zero)."""
    out = np.zeros_like(log.poses)
    if len(log) > 1:
        out[1:] = relative_pose(log.poses[:-1], log.poses[1:])
    return out


def check_odometry(log: CarmenLog, *, off_m: float = OFF_M,
                   off_deg: float = OFF_DEG) -> OdometryCheck:
    """Compare a log's odometry increments with those of its truth poses
    (:class:`OdometryCheck`)."""
    t = truth_increments(log)[1:]
    o = np.asarray(log.odometry, dtype=np.float64)[1:]
    error_m = np.hypot(o[:, 0] - t[:, 0], o[:, 1] - t[:, 1])
    error_deg = np.degrees(np.abs(wrap_angle(o[:, 2] - t[:, 2])))
    truth_back = t[:, 0] < -BACKWARD_M
    odo_back = o[:, 0] < -BACKWARD_M
    off = (error_m > off_m) | (error_deg > off_deg)
    k = np.arange(1, len(o) + 1)
    return OdometryCheck(len(o), k[truth_back], k[odo_back], k[truth_back & (o[:, 0] > 0)],
                         k[off], error_m, error_deg, float(off_m), float(off_deg))


class OdometryWarning(LmplaceWarning):
    """The one line of :func:`warn_on_odometry` (its own class, so that a reader that
    has already said it, as a study does once for all its trials, can silence repeats)."""


def warn_on_odometry(log: CarmenLog, *, stacklevel: int = 3) -> OdometryCheck:
    """:func:`check_odometry`, with its one warning line (:class:`OdometryWarning`, an
    :class:`LmplaceWarning`) when the odometry disagrees with the truth."""
    result = check_odometry(log)
    line = result.warning(log.source)
    if line:
        warnings.warn(line, OdometryWarning, stacklevel=stacklevel)
    return result


def odometry_sign_from_truth(log: CarmenLog) -> CarmenLog:
    """A CORRECTION, not a reading: the log with the sign of each odometry increment's
    translation taken from the truth. Where the truth's increment goes backward along the
    heading (``dx < 0``) and the odometry's forward, or the other way round, the odometry's
    ``(dx, dy)`` is negated; its turn is kept. For logs whose odometry has lost the sign of its
    translation (Freiburg 079: :func:`check_odometry`). It uses the truth, so results on a
    corrected log are not what the filter would do with the robot's own odometry.
    """
    t = truth_increments(log)
    o = np.array(log.odometry, dtype=np.float64)
    flip = (t[:, 0] * o[:, 0]) < 0
    flip[0] = False
    o[flip, :2] *= -1.0
    return replace(log, odometry=o, info={**log.info, "odometry_sign_from_truth":
                                          int(np.count_nonzero(flip))})
