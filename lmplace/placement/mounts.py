"""Mount points: where on the wall the tape of a placed landmark goes (docs/installing.md).

A placed landmark is a *site*, an occupied working cell. The installer needs a point on a wall
face, the direction the face looks at, a height and a stripe size. They come from the native
map (``OccupancyGridMap.grid``) and the ideal scans of the placement problem:

1. Every ideal beam whose working-grid hit is the site is re-cast on the native grid from the same
   pose and direction (:func:`native_beam_hits`). A beam *sees the site's wall* when its native hit
   pixel lies inside the site's working cell and the pixel it entered from (the face's outside
   neighbour) is free. The hit face is the side of the hit pixel the ray entered through.
2. The dominant face side (``-x``, ``+x``, ``-y``, ``+y`` of the raster) is the side most of those
   beams hit; the mount point is the centre of the face of that side closest to the mean hit point
   on it, so it lies exactly on the boundary of an occupied and a free native pixel.
3. The outward normal is the mean of the outward normals of the exposed faces (occupied pixel,
   free neighbour) within :data:`NORMAL_RADIUS_PX` native pixels of the mount point that do not
   face away from the dominant side: a wall not aligned with the raster is a staircase of two face
   sides, whose mean is the wall's normal. It always points into the free pixel at the mount point.
4. The stripe width along the wall gives at least ``k_hits`` beam hits at ``detection_range_m``
   for a laser of angular resolution ``dθ``: a stripe of width ``w`` facing the sensor at range
   ``R`` spans ``2 atan(w / 2R)`` of bearing, and any half-open arc of ``k dθ`` holds ``k`` beams
   whatever their phase, so ``w = 2 R tan(k dθ / 2)`` (:func:`stripe_width_m`). Seen obliquely the
   stripe spans less. Its vertical extent is a parameter centred on the laser plane.

A site is *clutter* (:func:`wall_site_mask`) when its working cell holds fewer than
``min(min_wall_px, working / native resolution)`` occupied native pixels (a wall crossing the cell
has at least one pixel per native row of it), or when no re-cast beam finds a face in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED

__all__ = ["MountOptions", "MountPoint", "NativeBeamHits", "NORMAL_RADIUS_PX", "SIDE_NORMALS",
           "mount_points", "native_beam_hits", "stripe_width_m", "wall_site_mask",
           "angular_resolution_rad", "clutter_threshold_px", "WallEnd", "face_at", "wall_ends"]

#: Outward unit normals (raster frame) of the four pixel faces: left, right, bottom, top.
SIDE_NORMALS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
#: ``(drow, dcol)`` of the neighbour beyond each face.
_SIDE_STEP = np.array([[0, -1], [0, 1], [-1, 0], [1, 0]], dtype=np.int64)
#: Radius (native pixels) of the neighbourhood whose exposed faces give the normal.
NORMAL_RADIUS_PX = 2.0


@dataclass(frozen=True)
class MountOptions:
    """How mount points are sized and which sites count as walls.

    Parameters
    ----------
    height_m : float
        Height of the laser plane above the floor: the stripe's centre line, metres.
    k_hits : int
        Beam hits the stripe must give at the detection range.
    detection_range_m : float, optional
        Range at which ``k_hits`` are wanted (default: the sensor's ``max_range_m``).
    angular_resolution_deg : float, optional
        Angle between neighbouring beams of the real laser (default: the planning sensor's).
    stripe_height_m : float
        Vertical extent of the stripe, metres (covers tilt and floor unevenness).
    min_wall_px : int
        Sites with fewer occupied native pixels (capped at pixels per cell side) are clutter.
    """

    height_m: float = 0.3
    k_hits: int = 3
    detection_range_m: float | None = None
    angular_resolution_deg: float | None = None
    stripe_height_m: float = 0.1
    min_wall_px: int = 3

    def __post_init__(self):
        for name in ("height_m", "stripe_height_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"expected metres > 0, got {value!r}", field=name)
        for name in ("detection_range_m", "angular_resolution_deg"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float))
                                          and math.isfinite(value) and value > 0):
                raise InputError(f"expected a number > 0, got {value!r}", field=name)
        for name in ("k_hits", "min_wall_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(f"expected a whole number >= 1, got {value!r}", field=name)


@dataclass(frozen=True)
class MountPoint:
    """Where and how to mount one landmark (map frame, metres).

    Attributes
    ----------
    site_id : int
        The landmark's site (working cell id).
    x_m, y_m : float
        The mount point: centre of an exposed native pixel face.
    normal_x, normal_y : float
        Outward unit normal of the wall (into free space).
    height_m : float
        Height of the stripe's centre line above the floor.
    width_m : float
        Stripe length along the wall.
    stripe_height_m : float
        Stripe extent across the laser plane.
    beams : int
        Ideal beams (states × beams) that hit this site's wall on the native map.
    range_min_m, range_max_m : float
        Shortest and longest range of those beams.
    beams_behind : int
        Of ``beams``, those hitting faces on the opposite side of the wall (the other side of a
        thin wall between two rooms): the model counts the whole site as landmark, so a large
        share there means tape on both faces.
    """

    site_id: int
    x_m: float
    y_m: float
    normal_x: float
    normal_y: float
    height_m: float
    width_m: float
    stripe_height_m: float
    beams: int
    range_min_m: float
    range_max_m: float
    beams_behind: int = 0

    @property
    def yaw_rad(self) -> float:
        """Heading of the outward normal in the map frame."""
        return math.atan2(self.normal_y, self.normal_x)

    def as_dict(self) -> dict:
        """The ``mount`` mapping of landmarks.yaml."""
        return {"x": round(self.x_m, 6), "y": round(self.y_m, 6),
                "normal": [round(self.normal_x, 6), round(self.normal_y, 6)],
                "yaw_deg": round(math.degrees(self.yaw_rad), 3),
                "height_m": round(self.height_m, 6), "width_m": round(self.width_m, 6),
                "stripe_height_m": round(self.stripe_height_m, 6), "beams": int(self.beams),
                "range_m": [round(self.range_min_m, 4), round(self.range_max_m, 4)],
                "beams_behind": int(self.beams_behind)}


@dataclass(frozen=True)
class NativeBeamHits:
    """Ideal beams re-cast on the native grid that hit a free-facing face inside their site.

    All arrays are ``(B,)``: ``site`` (working id), ``row``, ``col`` (hit native pixel),
    ``side`` (0..3, see :data:`SIDE_NORMALS`), ``point`` ``(B, 2)`` (hit point, raster frame,
    native pixel units) and ``range_m``.
    """

    site: np.ndarray
    row: np.ndarray
    col: np.ndarray
    side: np.ndarray
    point: np.ndarray
    range_m: np.ndarray


def _native(map_):
    grid = getattr(map_, "grid", None)
    lookup = getattr(map_, "native_to_working", None)
    if grid is None or lookup is None:
        raise InputError(f"mount points need an occupancy-grid map with a native grid, got "
                         f"{type(map_).__name__}", source=getattr(map_, "source", None))
    return grid, lookup


def angular_resolution_rad(bearings_rad) -> float:
    """Smallest angle between neighbouring beams (radians); ``inf`` for one beam."""
    b = np.sort(np.asarray(bearings_rad, dtype=np.float64).ravel())
    if len(b) < 2:
        return math.inf
    return float(np.min(np.diff(b)))


def stripe_width_m(k_hits: int, detection_range_m: float, angular_resolution: float) -> float:
    """Stripe width (m) holding ``k_hits`` beams at ``detection_range_m``: ``2 R tan(k dθ / 2)``.

    ``angular_resolution`` ``dθ`` in radians. A stripe facing the sensor, centred on the foot of
    the perpendicular, spans the bearings ``[-k dθ / 2, k dθ / 2)``, which hold ``k`` beams of any
    phase.
    """
    if not (0 < k_hits * angular_resolution < math.pi):
        raise InputError(f"expected k_hits x angular resolution below 180 degrees, got "
                         f"{k_hits} x {math.degrees(angular_resolution):g}",
                         field="angular_resolution_deg")
    return float(2.0 * detection_range_m * math.tan(0.5 * k_hits * angular_resolution))


def clutter_threshold_px(map_, min_wall_px: int) -> int:
    """Occupied native pixels a site needs: ``min(min_wall_px, pixels per working cell side)``."""
    grid, _ = _native(map_)
    per_side = max(1, int(round(map_.working_resolution_m / grid.resolution_m)))
    return int(min(min_wall_px, per_side))


def occupied_pixels(map_, site_ids) -> np.ndarray:
    """Occupied native pixels ``(N,)`` in each site's working cell."""
    grid, lookup = _native(map_)
    counts = np.bincount(lookup[grid.occupied].ravel(), minlength=map_.working.raster.size)
    return counts[np.asarray(site_ids, dtype=np.int64)]


def native_beam_hits(problem, site_ids) -> NativeBeamHits:
    """Re-cast the ideal beams that hit ``site_ids`` on the native grid (module step 1).

    Parameters
    ----------
    problem : UniquenessProblem
        Its ideal scans (``hit_ids``) say which beams see a site.
    site_ids : array_like of int
    """
    from lmplace.maps.raycast import cast_rays

    map_ = problem.map
    grid, lookup = _native(map_)
    site_ids = np.asarray(site_ids, dtype=np.int64).ravel()
    hits = problem.scans.hit_ids
    s_idx, k_idx = np.nonzero(np.isin(hits, site_ids) & (hits >= 0))
    target = hits[s_idx, k_idx]
    r = grid.raster
    res = r.resolution_m
    origin = r.to_local(problem.states.xy[s_idx]) / res
    angle = problem.states.theta[s_idx] + np.asarray(problem.scans.bearings_rad)[k_idx] - r.yaw_rad
    dx, dy = np.cos(angle), np.sin(angle)
    # A working hit counts when the ray enters the cell within max range; its native pixel may
    # lie up to a cell diagonal farther.
    max_t = (problem.sensor.max_range_m + math.sqrt(2.0) * map_.working_resolution_m) / res
    hit, t_in, _ = cast_rays(grid.cells, np.ascontiguousarray(origin[:, 0]),
                             np.ascontiguousarray(origin[:, 1]), dx, dy, max_t)
    ok = hit >= 0
    ok[ok] = lookup.ravel()[hit[ok]] == target[ok]
    hit, t_in, target = hit[ok], t_in[ok], target[ok]
    ox, oy, dx, dy = origin[ok, 0], origin[ok, 1], dx[ok], dy[ok]
    row, col = np.divmod(hit, r.cols)
    px, py = ox + t_in * dx, oy + t_in * dy
    # Entry face: the side whose line the entry point is on, among those the ray can enter by.
    gap = np.stack([np.where(dx > 0, np.abs(px - col), np.inf),
                    np.where(dx < 0, np.abs(px - col - 1), np.inf),
                    np.where(dy > 0, np.abs(py - row), np.inf),
                    np.where(dy < 0, np.abs(py - row - 1), np.inf)], axis=1)
    side = np.argmin(gap, axis=1)
    nr, nc = row + _SIDE_STEP[side, 0], col + _SIDE_STEP[side, 1]
    inside = (nr >= 0) & (nr < r.rows) & (nc >= 0) & (nc < r.cols)
    free = np.zeros(len(row), dtype=bool)
    free[inside] = grid.cells[nr[inside], nc[inside]] == FREE
    return NativeBeamHits(target[free], row[free], col[free], side[free],
                          np.column_stack([px[free], py[free]]), t_in[free] * res)


def wall_site_mask(problem, site_ids, *, min_wall_px: int = 3) -> np.ndarray:
    """Bool ``(N,)``: is each site a wall (not clutter)? See the module docstring.

    Maps without a native occupancy grid have no clutter test: every site passes.
    """
    site_ids = np.asarray(site_ids, dtype=np.int64).ravel()
    if getattr(problem.map, "grid", None) is None:
        return np.ones(len(site_ids), dtype=bool)
    enough = occupied_pixels(problem.map, site_ids) >= clutter_threshold_px(problem.map,
                                                                             min_wall_px)
    seen = native_beam_hits(problem, site_ids[enough]).site
    return enough & np.isin(site_ids, seen)


def _face_centre(row, col, side) -> np.ndarray:
    """Face centres ``(..., 2)`` in raster pixel units (x = column axis)."""
    row, col, side = np.asarray(row), np.asarray(col), np.asarray(side)
    x = col + np.choose(side, [0.0, 1.0, 0.5, 0.5])
    y = row + np.choose(side, [0.5, 0.5, 0.0, 1.0])
    return np.stack([x, y], axis=-1)


def exposed_faces(cells: np.ndarray, row0: int, row1: int, col0: int, col1: int):
    """Faces of occupied pixels in rows ``row0:row1``, cols ``col0:col1`` with a free neighbour:
    ``(row, col, side)`` arrays."""
    rows, cols = cells.shape
    out_r, out_c, out_s = [], [], []
    rr, cc = np.mgrid[max(row0, 0):min(row1, rows), max(col0, 0):min(col1, cols)]
    rr, cc = rr.ravel(), cc.ravel()
    occ = cells[rr, cc] == OCCUPIED
    rr, cc = rr[occ], cc[occ]
    for side, (dr, dc) in enumerate(_SIDE_STEP):
        nr, nc = rr + dr, cc + dc
        inside = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        free = np.zeros(len(rr), dtype=bool)
        free[inside] = cells[nr[inside], nc[inside]] == FREE
        out_r.append(rr[free])
        out_c.append(cc[free])
        out_s.append(np.full(int(free.sum()), side))
    return np.concatenate(out_r), np.concatenate(out_c), np.concatenate(out_s)


def face_normal(cells: np.ndarray, point_px: np.ndarray, side: int,
                radius_px: float = NORMAL_RADIUS_PX) -> np.ndarray:
    """Outward unit normal (raster frame) at a face centre ``point_px`` on face ``side``
    (module step 3)."""
    r0 = int(math.floor(point_px[1] - radius_px)) - 1
    c0 = int(math.floor(point_px[0] - radius_px)) - 1
    r1 = int(math.ceil(point_px[1] + radius_px)) + 1
    c1 = int(math.ceil(point_px[0] + radius_px)) + 1
    fr, fc, fs = exposed_faces(cells, r0, r1, c0, c1)
    centres = _face_centre(fr, fc, fs).reshape(-1, 2)
    near = np.hypot(*(centres - point_px).T) <= radius_px + 1e-9
    normals = SIDE_NORMALS[fs[near]]
    dominant = SIDE_NORMALS[side]
    normals = normals[normals @ dominant >= 0]
    total = normals.sum(axis=0) + dominant * 1e-9  # the face itself is always among them
    return total / np.hypot(*total)


def mount_points(problem, site_ids, options: MountOptions | None = None, *,
                 strict: bool = True) -> list[MountPoint | None]:
    """Mount points of ``site_ids`` (module steps 1-4), in the given order.

    Parameters
    ----------
    problem : UniquenessProblem
    site_ids : sequence of int
    options : MountOptions, optional
    strict : bool
        Raise for a site without a wall face; with ``False`` its entry is ``None`` (a clutter
        site placed with ``--allow-clutter``, or an installed landmark off the walls).

    Raises
    ------
    InputError
        A site no re-cast beam sees on a wall face (clutter, or not visible at all), or a map
        without a native occupancy grid.
    """
    options = options or MountOptions()
    map_ = problem.map
    grid, _ = _native(map_)
    site_ids = [int(s) for s in site_ids]
    beams = native_beam_hits(problem, site_ids)
    r = grid.raster
    res = r.resolution_m
    dtheta = (math.radians(options.angular_resolution_deg)
              if options.angular_resolution_deg is not None
              else angular_resolution_rad(problem.scans.bearings_rad))
    detection = options.detection_range_m or problem.sensor.max_range_m
    width = stripe_width_m(options.k_hits, detection, dtheta)
    yaw_c, yaw_s = math.cos(r.yaw_rad), math.sin(r.yaw_rad)
    out = []
    for site in site_ids:
        mine = beams.site == site
        if not mine.any():
            if not strict:
                out.append(None)
                continue
            x, y = map_.working.raster.centres([site])[0]
            raise InputError(f"site {site} at ({x:.2f}, {y:.2f}) has no wall face that an ideal "
                             "beam hits on the native map (clutter or not visible)",
                             field="landmarks")
        side_counts = np.bincount(beams.side[mine], minlength=4)
        side = int(np.argmax(side_counts))
        on = mine & (beams.side == side)
        rows, cols = beams.row[on], beams.col[on]
        faces = np.unique(np.column_stack([rows, cols]), axis=0)
        centres = _face_centre(faces[:, 0], faces[:, 1], np.full(len(faces), side))
        mean_hit = beams.point[on].mean(axis=0)
        d = np.hypot(*(centres - mean_hit).T)
        best = int(np.lexsort((faces[:, 1], faces[:, 0], d))[0])  # ties: lowest row, col
        point_px = centres[best]
        n_local = face_normal(grid.cells, point_px, side)
        xy = r.to_map(point_px * res)
        normal = (yaw_c * n_local[0] - yaw_s * n_local[1], yaw_s * n_local[0] + yaw_c * n_local[1])
        ranges = beams.range_m[mine]
        out.append(MountPoint(site, float(xy[0]), float(xy[1]), float(normal[0]),
                              float(normal[1]), options.height_m, width,
                              options.stripe_height_m, int(mine.sum()), float(ranges.min()),
                              float(ranges.max()), int(side_counts[side ^ 1])))
    return out


@dataclass(frozen=True)
class WallEnd:
    """Where the wall face through a mount point ends, in one direction along the wall.

    ``distance_m``: straight-line distance from the mount point to the end of the last face;
    ``kind``: ``"corner"`` (the wall turns towards the room: an inside corner), ``"opening"`` (the
    wall stops or turns away: a door edge or an outside corner), ``"unknown"`` (unmapped pixels),
    ``"map edge"`` or ``"limit"`` (longer than the search); ``x_m, y_m``: the end point.
    """

    distance_m: float
    kind: str
    x_m: float
    y_m: float


def face_at(grid, x_m: float, y_m: float) -> tuple[int, int, int] | None:
    """``(row, col, side)`` of the exposed face whose centre is the map point, if any."""
    r = grid.raster
    p = r.to_local([x_m, y_m]) / r.resolution_m
    for side in range(4):
        n = SIDE_NORMALS[side]
        behind = p - 0.25 * n
        front = p + 0.25 * n
        row, col = int(math.floor(behind[1])), int(math.floor(behind[0]))
        frow, fcol = int(math.floor(front[1])), int(math.floor(front[0]))
        centre = _face_centre(row, col, side)
        if np.abs(centre - p).max() > 1e-6:
            continue
        if not (0 <= row < r.rows and 0 <= col < r.cols and 0 <= frow < r.rows
                and 0 <= fcol < r.cols):
            continue
        if grid.cells[row, col] == OCCUPIED and grid.cells[frow, fcol] == FREE:
            return row, col, side
    return None


def wall_ends(grid, mount: MountPoint, *, max_m: float = 30.0,
              max_step_px: int = 2) -> tuple[WallEnd, WallEnd] | None:
    """The wall's ends to the installer's left and right (facing the wall), on the native map.

    Walks from the face under the mount point along the face's pixel row both ways. At each step
    along the wall the next face is the occupied pixel, at most ``max_step_px`` pixels out of or
    into the wall (a wall not aligned with the raster is a staircase of faces; real maps have
    ragged walls), whose pixel in front is not occupied (free, or unknown: a wall's front row
    is often unmapped on real maps). The walk stops where there is none: ``corner`` when the
    wall goes on outwards (it turns towards the room), ``unknown`` when the next pixel along is
    unknown, ``opening`` otherwise (a door edge or an outside corner). ``None`` when the mount
    point is not on an exposed face of ``grid`` (e.g. a layout made on another map).
    """
    face = face_at(grid, mount.x_m, mount.y_m)
    if face is None:
        return None
    row0, col0, side = face
    r = grid.raster
    cells = grid.cells
    dn = _SIDE_STEP[side]
    # Facing the wall (along -n) the installer's right is (-n_y, n_x): (drow, dcol) = (n_x, -n_y).
    n = SIDE_NORMALS[side]
    right_step = np.array([int(round(n[0])), int(round(-n[1]))], dtype=np.int64)
    max_steps = int(max_m / r.resolution_m)

    def state(rr, cc):
        if not (0 <= rr < r.rows and 0 <= cc < r.cols):
            return None
        return int(cells[rr, cc])

    def exposed(rr, cc):
        return state(rr, cc) == OCCUPIED and state(rr + dn[0], cc + dn[1]) not in (OCCUPIED, None)

    offsets = [0]
    for k in range(1, max_step_px + 1):
        offsets += [k, -k]
    ends = []
    for t in (-right_step, right_step):  # left first, then right
        rr, cc = row0, col0
        kind = "limit"
        for _ in range(max_steps):
            qr, qc = rr + t[0], cc + t[1]
            q = state(qr, qc)
            if q is None:
                kind = "map edge"
                break
            nxt = None
            for d in offsets:
                cr, cc2 = qr + d * dn[0], qc + d * dn[1]
                if not exposed(cr, cc2):
                    continue
                # out: the wall bulges (pixels up to it occupied); in: it recedes (none are)
                between = [state(qr + j * dn[0], qc + j * dn[1])
                           for j in (range(0, d) if d > 0 else range(d + 1, 1))]
                if d > 0 and all(v == OCCUPIED for v in between) or \
                        d < 0 and all(v != OCCUPIED for v in between) or d == 0:
                    nxt = (cr, cc2)
                    break
            if nxt is not None:
                rr, cc = nxt
                continue
            kind = "corner" if q == OCCUPIED else "unknown" if q != FREE else "opening"
            break
        end_px = _face_centre(rr, cc, side) + 0.5 * np.array([t[1], t[0]], dtype=float)
        xy = r.to_map(end_px * r.resolution_m)
        ends.append(WallEnd(float(np.hypot(xy[0] - mount.x_m, xy[1] - mount.y_m)), kind,
                            float(xy[0]), float(xy[1])))
    return ends[0], ends[1]
