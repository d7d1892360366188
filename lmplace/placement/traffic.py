"""Traffic weights: weight each state by how often robots are there (docs/installing.md).

The objectives already take per-state weights (eq. 6 of the paper with ``w_x``, see
docs/design.md); this module makes them from where robots actually drive:

- a recorded **CARMEN log** (:func:`log_traffic_weights`): every logged pose ``(x, y, θ)`` (in the
  map frame, after ``--map-transform``) adds a Gaussian kernel of standard deviation
  ``kernel_m`` in position, truncated at ``TRUNCATE`` standard deviations, times a wrapped
  Gaussian of ``kernel_heading_deg`` over the ``n_theta`` headings, normalized over the headings
  so each pose adds ``exp(-d² / 2σ²)`` in total: a robot driving east makes the east-facing states
  of its corridor count, not the west-facing ones;
- a **ROS map_server raster** (:func:`raster_traffic_weights`): a YAML + image over the map, dark
  = busy (``1 - shade``, or ``shade`` with ``negate: 1``, as occupancy is read); each state takes
  the value of the pixel under it, for every heading.

Weights are scaled to mean 1 over the states; ``floor`` (a fraction of that mean) keeps states
no robot visited from dropping out of the objective entirely.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial import cKDTree

from lmplace.errors import InputError
from lmplace.types import StateSpace

__all__ = ["TRUNCATE", "environment_traffic", "heading_kernel", "log_traffic_weights",
           "raster_traffic_weights", "traffic_weights", "traffic_weights_reference",
           "pose_traffic_weights"]

#: Kernels are cut off at this many standard deviations.
TRUNCATE = 3.0


def heading_kernel(pose_theta: np.ndarray, n_theta: int, kernel_heading_deg: float) -> np.ndarray:
    """``(P, n_theta)``: wrapped Gaussian weight of heading ``2πj/n_theta`` for each pose,
    normalized to sum 1 per pose."""
    theta = 2.0 * np.pi * np.arange(n_theta) / n_theta
    diff = np.angle(np.exp(1j * (theta[None, :] - np.asarray(pose_theta)[:, None])))
    sigma = math.radians(kernel_heading_deg)
    k = np.exp(-0.5 * (diff / sigma) ** 2)
    return k / k.sum(axis=1, keepdims=True)


def _finish(weights: np.ndarray, floor: float) -> np.ndarray:
    if not (math.isfinite(floor) and floor >= 0):
        raise InputError(f"expected a number >= 0, got {floor!r}", field="traffic floor")
    total = weights.mean() if weights.size else 0.0
    if not total > 0:
        raise InputError("no logged pose lies within the kernel of any state (is the log in the "
                         "map's frame? pass --map-transform)", field="traffic")
    weights = weights / total + floor
    return weights / weights.mean()


def _check_kernels(kernel_m: float, kernel_heading_deg: float) -> None:
    for name, value in (("kernel_m", kernel_m), ("kernel_heading_deg", kernel_heading_deg)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise InputError(f"expected a number > 0, got {value!r}", field=name)


def pose_traffic_weights(states: StateSpace, poses: np.ndarray, *, kernel_m: float = 0.5,
                         kernel_heading_deg: float = 45.0, floor: float = 0.0) -> np.ndarray:
    """State weights ``(M,)`` from map-frame poses ``(P, 3)`` (module docstring, log case).

    Exact sum over the pose–cell pairs within ``TRUNCATE · kernel_m`` (a k-d tree finds them);
    :func:`traffic_weights_reference` is the plain double loop.
    """
    _check_kernels(kernel_m, kernel_heading_deg)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    poses = poses[np.all(np.isfinite(poses), axis=1)]
    n_theta = states.n_theta
    cell_xy = states.xy[::n_theta]  # states are cell by cell, headings fastest
    w = np.zeros((len(cell_xy), n_theta))
    if len(poses):
        pairs = cKDTree(cell_xy).sparse_distance_matrix(
            cKDTree(poses[:, :2]), TRUNCATE * kernel_m, output_type="coo_matrix")
        g = np.exp(-0.5 * (pairs.data / kernel_m) ** 2)
        kh = heading_kernel(poses[:, 2], n_theta, kernel_heading_deg)
        np.add.at(w, pairs.row, g[:, None] * kh[pairs.col])
    return _finish(w.ravel(), floor)


def traffic_weights_reference(states: StateSpace, poses: np.ndarray, *, kernel_m: float = 0.5,
                              kernel_heading_deg: float = 45.0,
                              floor: float = 0.0) -> np.ndarray:
    """Slow, obvious :func:`pose_traffic_weights` (tests compare the two)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    w = np.zeros(len(states))
    for m in range(len(states)):
        x, y = states.xy[m]
        for px, py, pt in poses:
            d = math.hypot(px - x, py - y)
            if d > TRUNCATE * kernel_m:
                continue
            kh = heading_kernel(np.array([pt]), states.n_theta, kernel_heading_deg)[0]
            w[m] += math.exp(-0.5 * (d / kernel_m) ** 2) * kh[states.heading_index[m]]
    return _finish(w, floor)


def log_traffic_weights(states: StateSpace, log_path: Path | str, *, map_transform=None,
                        **options) -> np.ndarray:
    """State weights from the poses of a recorded log, CARMEN or ROS bag (``map_transform``: a
    :class:`lmplace.maps.carmen.MapTransform` from the log's frame to the map's)."""
    from lmplace.maps.logs import read_log

    log = read_log(log_path)
    if map_transform is not None:
        log = log.transformed(map_transform)
    return pose_traffic_weights(states, log.poses, **options)


def raster_traffic_weights(states: StateSpace, yaml_path: Path | str, *,
                           floor: float = 0.0) -> np.ndarray:
    """State weights from a ROS map_server raster (module docstring, raster case)."""
    from lmplace.maps.ros import read_image, read_ros_map

    path = Path(yaml_path)
    raster = read_ros_map(path).raster  # validates the YAML and the image, gives the placement
    doc = yaml.safe_load(path.read_text())
    image = Path(str(doc["image"])).expanduser()
    rgb, _ = read_image(image if image.is_absolute() else path.parent / image)
    shade = rgb.mean(axis=2)[::-1]  # image row 0 is the top
    busy = shade if bool(doc.get("negate", 0)) else 1.0 - shade
    values = raster.sample(busy, states.xy, outside=0.0)
    return _finish(values, floor)


def traffic_weights(source: Path | str, *, map_transform=None, kernel_m: float = 0.5,
                    kernel_heading_deg: float = 45.0, floor: float = 0.0):
    """A ``weights(states)`` callable for :func:`lmplace.placement.place` from a log or raster.

    ``source`` ending in ``.yaml``/``.yml`` is a raster; anything else a recorded log (a CARMEN
    ``.log``/``.log.gz``, a ROS 1 ``.bag`` or a ROS 2 bag folder).
    """
    path = Path(source)
    if not path.exists():
        raise InputError("file not found", source=path, field="--traffic")
    _check_kernels(kernel_m, kernel_heading_deg)
    if path.suffix.lower() in (".yaml", ".yml"):
        if map_transform is not None:
            raise InputError("--map-transform applies to logs; a raster is in the map frame",
                             source=path, field="--map-transform")
        return lambda states: raster_traffic_weights(states, path, floor=floor)
    return lambda states: log_traffic_weights(
        states, path, map_transform=map_transform, kernel_m=kernel_m,
        kernel_heading_deg=kernel_heading_deg, floor=floor)


def environment_traffic(env):
    """The ``weights(states)`` of a study environment's ``traffic`` (``None`` without one).

    A log environment's own log (``traffic = "log"``) is read over the environment's ``scans``;
    its map is built from the log, so no transform applies.
    """
    source = getattr(env, "traffic", None)
    if source is None:
        return None
    from lmplace.maps.carmen import MapTransform

    transform = getattr(env, "traffic_transform", None)
    transform = MapTransform.parse(transform) if transform else None
    if source == getattr(env, "log", None) and getattr(env, "scans", None) is not None:
        from lmplace.maps.logs import read_log

        start, stop = env.scans
        poses = read_log(source).poses[start:stop]
        if transform is not None:
            poses = transform.apply(poses)
        return lambda states: pose_traffic_weights(states, poses)
    return traffic_weights(source, map_transform=transform)
