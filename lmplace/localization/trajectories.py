"""Random collision-free robot trajectories with simulated odometry and scans (paper VI-A).

A trajectory has ``T`` measurement steps. It starts at a uniform free pose with at least
``clearance_m`` to the nearest obstacle; between steps the robot turns by a random angle
(uniform in ``±max_turn_deg``) and drives straight for a length uniform in ``step_range_m``
(default 0.5 to 1 m), facing its direction of travel. A step whose straight segment would pass
closer than ``clearance_m`` to an obstacle (or through non-free space) is redrawn -- after
``retries // 2`` failed draws with any turn -- and a robot that is boxed in starts over.

The odometry reading of each step is the true increment perturbed with the motion model's noise
(:func:`lmplace.localization.motion.perturb_odometry`, the same alphas the filter uses by
default), and the scan is ``sensor.simulate(map, landmark_ids, pose, rng)``: range noise and
landmark false negatives/positives come from the sensor's settings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lmplace.errors import InputError, LmplaceError
from lmplace.interfaces import MapModel, SensorModel
from lmplace.localization.mcl import sample_free_poses
from lmplace.localization.motion import DEFAULT_ALPHAS, perturb_odometry, relative_pose
from lmplace.types import Scan


@dataclass(frozen=True)
class Trajectory:
    """One simulated run.

    Attributes
    ----------
    poses : ndarray, shape (T, 3)
        True pose at each measurement step.
    odometry : ndarray, shape (T, 3)
        Noisy odometry increment from step ``t-1`` to ``t`` (robot frame of ``t-1``);
        ``odometry[0]`` is zero (no motion before the first scan).
    true_odometry : ndarray, shape (T, 3)
        The exact increments.
    scans : tuple of Scan
        The simulated scan at each step.
    """

    poses: np.ndarray
    odometry: np.ndarray
    true_odometry: np.ndarray
    scans: tuple[Scan, ...]

    def __len__(self) -> int:
        return len(self.poses)


def segment_is_clear(map: MapModel, a: np.ndarray, b: np.ndarray, clearance_m: float,
                     spacing_m: float = 0.05) -> bool:
    """Do all points of segment ``a``-``b`` lie in free space at least ``clearance_m`` from
    obstacles (checked every ``spacing_m``)?"""
    length = float(np.hypot(*(np.asarray(b[:2]) - np.asarray(a[:2]))))
    n = max(2, int(math.ceil(length / spacing_m)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = (1 - t) * np.asarray(a[:2], dtype=float) + t * np.asarray(b[:2], dtype=float)
    if not np.all(map.is_free(pts)):
        return False
    return bool(np.all(map.obstacle_distance(pts) >= clearance_m))


def _start_pose(map: MapModel, rng: np.random.Generator, clearance_m: float) -> np.ndarray:
    for _ in range(200):
        cand = sample_free_poses(map, 256, rng)
        ok = np.asarray(map.obstacle_distance(cand[:, :2]) >= clearance_m)
        if ok.any():
            return cand[np.flatnonzero(ok)[0]]
    raise InputError(f"no free position with clearance {clearance_m} m found",
                     field="clearance_m")


def random_path(map: MapModel, n_steps: int, rng: np.random.Generator, *,
                step_range_m: tuple[float, float] = (0.5, 1.0), max_turn_deg: float = 60.0,
                clearance_m: float = 0.3, retries: int = 40, restarts: int = 100) -> np.ndarray:
    """True poses ``(n_steps, 3)`` of a collision-free random path (module docstring)."""
    if n_steps < 1:
        raise InputError(f"expected an integer >= 1, got {n_steps}", field="steps")
    lo, hi = step_range_m
    if not (0 < lo <= hi):
        raise InputError(f"expected 0 < min <= max, got {step_range_m}", field="step_range_m")
    max_turn = math.radians(max_turn_deg)
    for _ in range(restarts):
        poses = [_start_pose(map, rng, clearance_m)]
        while len(poses) < n_steps:
            cur = poses[-1]
            for attempt in range(retries):
                span = max_turn if attempt < retries // 2 else math.pi
                heading = cur[2] + rng.uniform(-span, span)
                length = rng.uniform(lo, hi)
                nxt = np.array([cur[0] + length * math.cos(heading),
                                cur[1] + length * math.sin(heading),
                                (heading + math.pi) % (2 * math.pi) - math.pi])
                if segment_is_clear(map, cur, nxt, clearance_m):
                    poses.append(nxt)
                    break
            else:
                break  # boxed in: start over
        if len(poses) == n_steps:
            return np.asarray(poses)
    raise LmplaceError(f"could not find a collision-free path of {n_steps} steps "
                       f"(clearance {clearance_m} m) after {restarts} restarts")


def random_trajectory(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int],
                      n_steps: int, rng: np.random.Generator, *, alphas=DEFAULT_ALPHAS,
                      **path_options) -> Trajectory:
    """A random path with noisy odometry and simulated scans (module docstring).

    Parameters
    ----------
    map, sensor : MapModel, SensorModel
    landmark_ids : sequence of int
        Installed landmarks (site ids) the simulated scans see.
    n_steps : int
        Measurement steps ``T``.
    rng : numpy.random.Generator
    alphas : 4 floats
        Odometry noise of the simulated readings.
    **path_options
        ``step_range_m``, ``max_turn_deg``, ``clearance_m``, ``retries``, ``restarts`` of
        :func:`random_path`.
    """
    poses = random_path(map, n_steps, rng, **path_options)
    ids = np.asarray(list(landmark_ids), dtype=np.int64)
    true_odo = np.zeros_like(poses)
    true_odo[1:] = relative_pose(poses[:-1], poses[1:])
    odo = np.zeros_like(poses)
    for t in range(1, n_steps):
        odo[t] = perturb_odometry(true_odo[t], rng, alphas)
    scans = tuple(sensor.simulate(map, ids, poses[t], rng) for t in range(n_steps))
    return Trajectory(poses=poses, odometry=odo, true_odometry=true_odo, scans=scans)


def random_trajectories(map: MapModel, sensor: SensorModel, landmark_ids: Sequence[int],
                        n_trajectories: int, n_steps: int,
                        seed: int | np.random.SeedSequence | None = 0,
                        **options) -> list[Trajectory]:
    """``n_trajectories`` independent trajectories; trajectory ``i`` uses the ``i``-th child of
    ``SeedSequence(seed)``, so it does not depend on how many others are drawn."""
    if n_trajectories < 1:
        raise InputError(f"expected an integer >= 1, got {n_trajectories}",
                         field="trajectories")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    children = ss.spawn(n_trajectories)
    return [random_trajectory(map, sensor, landmark_ids, n_steps, np.random.default_rng(c),
                              **options) for c in children]
