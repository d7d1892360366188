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
has at least one pixel per native row of it), when no re-cast beam finds a face in it, or when
the straight face through its mount point is shorter than the stripe plus a margin
(:meth:`MountOptions.min_face_m`): a speck or a short piece of furniture holds no stripe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmplace.errors import InputError
from lmplace.maps.grid import FREE, OCCUPIED

__all__ = ["MountOptions", "MountPoint", "NativeBeamHits", "NORMAL_RADIUS_PX", "SIDE_NORMALS",
           "RAY_NUDGE_PX", "RAY_QUANTUM_PX", "raster_rays", "mount_points", "native_beam_hits",
           "stripe_width_m", "wall_site_mask",
           "angular_resolution_rad", "clutter_threshold_px", "DEFAULT_LASER_RESOLUTION_DEG",
           "laser_resolution_deg_of_log", "resized_stripes", "straight_face_m", "WallEnd",
           "surface_mount_points",
           "face_at", "wall_ends"]

#: Outward unit normals (raster frame) of the four pixel faces: left, right, bottom, top.
SIDE_NORMALS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
#: Distances (native pixels) closer than this count as a tie when choosing the mount face.
_TIE_PX = 1e-6
#: ``(drow, dcol)`` of the neighbour beyond each face.
_SIDE_STEP = np.array([[0, -1], [0, 1], [-1, 0], [1, 0]], dtype=np.int64)
#: Angle between beams of the real laser when none is given (degrees): common 2-D safety and
#: navigation lidars scan at 0.25-0.5 degrees; at 0.5, 3 hits at 10 m need a 0.26 m stripe.
DEFAULT_LASER_RESOLUTION_DEG = 0.5
#: Radius (native pixels) of the neighbourhood whose exposed faces give the normal.
NORMAL_RADIUS_PX = 2.0
#: Sideways shift (native pixels) of an axis-parallel re-cast ray to its left, so that a ray
#: along a pixel line passes the same side of it whatever the map's yaw (:func:`native_beam_hits`).
RAY_NUDGE_PX = 1e-7
#: Grid (native pixels) that re-cast ray origins and direction components are rounded to in the
#: raster frame (:func:`raster_rays`): a power of two, so that rounded values are exact in
#: double precision for maps up to 2**22 pixels across, and far above the ~1e-12 px of rounding
#: error a frame change leaves.
RAY_QUANTUM_PX = 2.0 ** -30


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
        Angle between neighbouring beams of the real laser (default
        :data:`DEFAULT_LASER_RESOLUTION_DEG`; the planning sensor's few beams are a model of
        the scan, not the laser the tape must be seen by).
    stripe_height_m : float
        Vertical extent of the stripe, metres (covers tilt and floor unevenness).
    min_wall_px : int
        Sites with fewer occupied native pixels (capped at pixels per cell side) are clutter.
    wall_margin_m : float
        A site is a wall only when the straight face through its mount point is at least the
        stripe plus this long (:meth:`min_face_m`, :func:`wall_site_mask`), metres.
    """

    height_m: float = 0.3
    k_hits: int = 3
    detection_range_m: float | None = None
    angular_resolution_deg: float | None = None
    stripe_height_m: float = 0.1
    min_wall_px: int = 3
    wall_margin_m: float = 0.1

    def __post_init__(self):
        if not (isinstance(self.wall_margin_m, (int, float))
                and math.isfinite(self.wall_margin_m) and self.wall_margin_m >= 0):
            raise InputError(f"expected metres >= 0, got {self.wall_margin_m!r}",
                             field="wall_margin_m")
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

    @property
    def laser_resolution_rad(self) -> float:
        """The real laser's beam spacing (radians), :data:`DEFAULT_LASER_RESOLUTION_DEG` when
        not given."""
        deg = self.angular_resolution_deg
        return math.radians(DEFAULT_LASER_RESOLUTION_DEG if deg is None else deg)

    def min_face_m(self, max_range_m: float) -> float:
        """The shortest straight wall face a mount may sit on: stripe plus margin, metres."""
        return self.stripe_width_m(max_range_m) + self.wall_margin_m

    def stripe_width_m(self, max_range_m: float) -> float:
        """The stripe length along the wall (:func:`stripe_width_m`) for a sensor whose range
        is ``max_range_m`` (the detection range when none is given)."""
        return stripe_width_m(self.k_hits, self.detection_range_m or max_range_m,
                              self.laser_resolution_rad)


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


def _quantized(values: np.ndarray) -> np.ndarray:
    """``values`` rounded to the nearest multiple of :data:`RAY_QUANTUM_PX` (``-0.0`` is
    ``0.0``)."""
    return np.round(np.asarray(values, dtype=np.float64) / RAY_QUANTUM_PX) * RAY_QUANTUM_PX + 0.0


def raster_rays(raster, origins_xy_m, angles_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray origins ``(R, 2)`` (native pixel units) and unit directions ``dx, dy`` ``(R,)`` of
    map-frame rays, in the raster's local frame, quantized and nudged (module step 1).

    The same physical ray of a map and of its copy turned by a yaw comes out of the frame
    change with different last bits (``R(-yaw)`` applied to rotated points, ``θ - yaw`` for a
    heading ``θ`` that differs by the turn). Those bits decide which way a ray exactly through
    a pixel corner or along a pixel line goes, so the origins and the direction components are
    rounded to a multiple of :data:`RAY_QUANTUM_PX` first. The frame change errs by ~1e-12 px
    in an origin (coordinates of thousands of pixels at double precision) and ~1e-16 in a
    direction component, far below the quantum (~9.3e-10), and an origin at a working cell
    centre is itself a multiple of it. Two frames then give the same bits unless a value lies
    within that error of a rounding boundary: for a direction component of a generic bearing the
    odds are ~2e-7. The quantized direction is renormalized (a deterministic step) and an
    axis-parallel ray is then moved :data:`RAY_NUDGE_PX` to its left.
    """
    origin = _quantized(raster.to_local(np.asarray(origins_xy_m, dtype=np.float64))
                        / raster.resolution_m)
    angle = np.asarray(angles_rad, dtype=np.float64) - raster.yaw_rad
    dx, dy = _quantized(np.cos(angle)), _quantized(np.sin(angle))
    norm = np.hypot(dx, dy)
    dx, dy = dx / norm, dy / norm
    # A state at a working cell centre often sits on a native pixel line (an even number of
    # pixels per cell), so an axis-parallel beam would run along the line and pass the pixel
    # row on one side or the other by rounding. The ray is moved RAY_NUDGE_PX to its own left:
    # the same physical side in any frame. Only axis-parallel rays: a ray through a pixel
    # corner keeps the corner rule of the traversal.
    along = (dx == 0.0) | (dy == 0.0)
    origin = origin + RAY_NUDGE_PX * np.column_stack([-dy, dx]) * along[:, None]
    return origin, np.ascontiguousarray(dx), np.ascontiguousarray(dy)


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
    # The rays are quantized in the raster's own frame (:func:`raster_rays`), so that a copy of
    # the map turned by a multiple of 2π/n_theta casts bit-identical rays.
    origin, dx, dy = raster_rays(r, problem.states.xy[s_idx],
                                 problem.states.theta[s_idx]
                                 + np.asarray(problem.scans.bearings_rad)[k_idx])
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


def wall_site_mask(problem, site_ids, *, min_wall_px: int | None = None,
                   options: MountOptions | None = None,
                   min_face_m: float | None = None) -> np.ndarray:
    """Bool ``(N,)``: is each site a wall (not clutter)? See the module docstring.

    A wall site has enough occupied native pixels (``min_wall_px``, default
    ``options.min_wall_px``), a face some re-cast ideal beam hits, and a straight face through
    its mount point at least ``options.min_face_m`` long (stripe plus margin, measured with
    :func:`wall_ends`; ``min_face_m`` instead when given, e.g. a reflector's width plus the
    margin): specks and short pieces of furniture hold no stripe. Maps without a native
    occupancy grid have no clutter test: every site passes.
    """
    options = options or MountOptions()
    min_wall_px = options.min_wall_px if min_wall_px is None else min_wall_px
    site_ids = np.asarray(site_ids, dtype=np.int64).ravel()
    if getattr(problem.map, "grid", None) is None:
        return np.ones(len(site_ids), dtype=bool)
    enough = occupied_pixels(problem.map, site_ids) >= clutter_threshold_px(problem.map,
                                                                             min_wall_px)
    seen = native_beam_hits(problem, site_ids[enough]).site
    keep = enough & np.isin(site_ids, seen)
    need = options.min_face_m(problem.sensor.max_range_m) if min_face_m is None \
        else float(min_face_m)
    idx = np.flatnonzero(keep)
    grid = problem.map.grid
    for i, mount in zip(idx, mount_points(problem, site_ids[idx], options, strict=False),
                        strict=True):
        keep[i] = mount is not None and straight_face_m(grid, mount, need) >= need - 1e-9
    return keep


def straight_face_m(grid, mount: MountPoint, up_to_m: float = 30.0) -> float:
    """Length (m) of the straight wall face through a mount point, from its end on the left to
    its end on the right (:func:`wall_ends`), each side followed at most ``up_to_m``; 0 when
    the point is on no face."""
    ends = wall_ends(grid, mount, max_m=up_to_m + grid.resolution_m)
    return 0.0 if ends is None else ends[0].distance_m + ends[1].distance_m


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
    if getattr(map_, "grid", None) is None and hasattr(map_, "surface_hits"):
        return surface_mount_points(problem, site_ids, options, strict=strict)
    grid, _ = _native(map_)
    site_ids = [int(s) for s in site_ids]
    beams = native_beam_hits(problem, site_ids)
    r = grid.raster
    res = r.resolution_m
    width = options.stripe_width_m(problem.sensor.max_range_m)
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
        # summed in sorted order: the same total whatever order the states come in (a yawed
        # copy lists its headings in another order)
        mean_hit = np.sort(beams.point[on], axis=0).sum(axis=0) / int(on.sum())
        d = np.hypot(*(centres - mean_hit).T)
        # Ties (a mean hit halfway between faces) by rules that turn with the map (lowest row
        # and column would not): the face on the straighter wall (normal nearest the side's),
        # then the leftmost for a person facing the wall.
        tied = np.flatnonzero(d <= d.min() + _TIE_PX)
        normals = [face_normal(grid.cells, centres[i], side) for i in tied]
        right = centres[tied] @ np.array([-SIDE_NORMALS[side, 1], SIDE_NORMALS[side, 0]])
        straight = np.array([n @ SIDE_NORMALS[side] for n in normals])
        pick = int(np.lexsort((faces[tied, 1], faces[tied, 0], np.round(right / _TIE_PX),
                               -np.round(straight / _TIE_PX)))[0])
        point_px = centres[tied[pick]]
        n_local = normals[pick]
        xy = r.to_map(point_px * res)
        normal = (yaw_c * n_local[0] - yaw_s * n_local[1], yaw_s * n_local[0] + yaw_c * n_local[1])
        ranges = beams.range_m[mine]
        out.append(MountPoint(site, float(xy[0]), float(xy[1]), float(normal[0]),
                              float(normal[1]), options.height_m, width,
                              options.stripe_height_m, int(mine.sum()), float(ranges.min()),
                              float(ranges.max()), int(side_counts[side ^ 1])))
    return out


def surface_mount_points(problem, site_ids, options: MountOptions | None = None, *,
                         strict: bool = True) -> list[MountPoint | None]:
    """Mount points on a map without a native grid (point clouds, meshes): from its surfaces.

    The map gives ``surface_hits(origins, angles, max_range_m) -> (ranges, site ids, normals)``
    (the Open3D plugin's maps): the ideal beams whose working hit is the site are cast on the
    exact geometry; of those that hit the site, the dominant face is the surface normal (the
    mesh's faces, the cloud's fitted surface) most hits share within 30 degrees; the mount
    point is its hit nearest their mean, the normal their mean, ``beams_behind`` the hits on a
    face looking the other way. The height is the
    map's ``sensor_height_m`` (the sensor plane above the floor) when it has one, else
    ``options.height_m``; the stripe as for grids.
    """
    options = options or MountOptions()
    map_ = problem.map
    site_ids = [int(s) for s in site_ids]
    hits = problem.scans.hit_ids
    s_idx, k_idx = np.nonzero(np.isin(hits, site_ids) & (hits >= 0))
    target = hits[s_idx, k_idx]
    origins = problem.states.xy[s_idx]
    angles = problem.states.theta[s_idx] + np.asarray(problem.scans.bearings_rad)[k_idx]
    max_t = problem.sensor.max_range_m + math.sqrt(2.0) * map_.working_resolution_m
    ranges, ids, normals = map_.surface_hits(origins, angles, max_t)
    ok = (ids == target) & np.isfinite(ranges)
    points = origins + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], -1)
    width = options.stripe_width_m(problem.sensor.max_range_m)
    height = getattr(map_, "sensor_height_m", None) or options.height_m
    out: list[MountPoint | None] = []
    for site in site_ids:
        mine = ok & (target == site)
        if not mine.any():
            if not strict:
                out.append(None)
                continue
            x, y = problem.map.candidates().positions[
                list(problem.map.candidates().ids).index(site)]
            raise InputError(f"site {site} at ({x:.2f}, {y:.2f}) has no surface that an ideal "
                             "beam hits on the map's geometry", field="landmarks")
        n = normals[mine]
        # the dominant face: the normal most hits share (within 30 degrees), as the grid's
        # dominant side; a corner cell's other face and the far side of a thin wall are left
        # out of the mean
        close = (n @ n.T) > math.cos(math.radians(30.0))
        dominant = n[int(np.argmax(close.sum(1)))]
        agree = n @ dominant > math.cos(math.radians(30.0))
        normal = n[agree].sum(0)
        normal /= np.hypot(*normal)
        p = points[mine][agree]
        best = int(np.argmin(np.hypot(*(p - p.mean(0)).T)))
        r = ranges[mine]
        behind = int((n @ dominant < -math.cos(math.radians(30.0))).sum())
        out.append(MountPoint(site, float(p[best, 0]), float(p[best, 1]), float(normal[0]),
                              float(normal[1]), float(height), width, options.stripe_height_m,
                              int(mine.sum()), float(r.min()), float(r.max()), behind))
    return out


@dataclass(frozen=True)
class WallEnd:
    """Where the wall face through a mount point ends, in one direction along the wall.

    ``distance_m``: straight-line distance from the mount point (the centre of its face) to the
    end of the last face;
    ``kind``: ``"corner"`` (the wall turns towards the room: an inside corner), ``"opening"`` (the
    wall stops or turns away: a door edge or an outside corner), ``"unknown"`` (unmapped pixels),
    ``"map edge"`` or ``"limit"`` (longer than the search); ``x_m, y_m``: the end point.
    """

    distance_m: float
    kind: str
    x_m: float
    y_m: float


#: How far (native pixels) a map point may be from a face centre and still name that face: the
#: layout file rounds coordinates to 1e-6 m, which on a map whose origin has a yaw moves a mount
#: point off the exact face centre (faces are half a pixel apart, so this is unambiguous).
FACE_TOLERANCE_PX = 1e-3


def face_at(grid, x_m: float, y_m: float) -> tuple[int, int, int] | None:
    """``(row, col, side)`` of the exposed face whose centre is the map point (within
    :data:`FACE_TOLERANCE_PX`), if any."""
    r = grid.raster
    p = r.to_local([x_m, y_m]) / r.resolution_m
    for side in range(4):
        n = SIDE_NORMALS[side]
        behind = p - 0.25 * n
        front = p + 0.25 * n
        row, col = int(math.floor(behind[1])), int(math.floor(behind[0]))
        frow, fcol = int(math.floor(front[1])), int(math.floor(front[0]))
        centre = _face_centre(row, col, side)
        if np.abs(centre - p).max() > FACE_TOLERANCE_PX:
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
    start_px = _face_centre(row0, col0, side)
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
        # measured in pixels from the face under the mount point, not from the file's rounded
        # map coordinates: the same bits on a yawed copy (a distance of k/40 m would otherwise
        # print as 3.42 on one map and 3.43 on the other)
        span_px = np.hypot(*(end_px - start_px))
        ends.append(WallEnd(float(span_px * r.resolution_m), kind, float(xy[0]), float(xy[1])))
    return ends[0], ends[1]


def laser_resolution_deg_of_log(path) -> float:
    """The beam spacing (degrees) of a recorded log's laser: a ROS bag's ``angle_increment``
    or a CARMEN log's bearings (:func:`lmplace.maps.logs.read_log`)."""
    from lmplace.maps.logs import read_log

    spacing = angular_resolution_rad(read_log(path).bearings_rad)
    if not (math.isfinite(spacing) and spacing > 0):
        raise InputError("the log's scans have fewer than two distinct bearings", source=path,
                         field="angle_increment")
    return math.degrees(spacing)


def resized_stripes(mounts, options: MountOptions, max_range_m: float) -> list:
    """``mounts`` with the stripe width of ``options`` (another laser): the mount point and
    the normal do not depend on the laser, only the width does; ``None`` entries stay."""
    import dataclasses

    width = options.stripe_width_m(max_range_m)
    return [None if m is None else dataclasses.replace(m, width_m=width) for m in mounts]
