"""Abstract interfaces of the plugin kinds (docs/design.md, section 5).

Small surfaces on purpose: a third-party map, sensor, objective, placer, localizer or executor
implements one of these and registers a factory for it (:mod:`lmplace.hookspecs`).
:mod:`lmplace.testing` has contract tests for each.

Conventions: map frame as in ROS (x right, y up), metres and radians; arrays are numpy with the
shapes given. "Working" means the coarse representation placement runs on (cells of
``working_resolution_m``, docs/design.md, section 3); otherwise the map's own full fidelity.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from lmplace.errors import InputError
from lmplace.types import (
    DistanceGrid,
    FreeSpace,
    Placement,
    Scan,
    ScanBatch,
    Sites,
    UniquenessResult,
)


def check_ray_arguments(origins, angles, max_range_m) -> tuple[np.ndarray, np.ndarray, float,
                                                               tuple[int, ...]]:
    """Validate :meth:`MapModel.raycast` arguments: ``(origins, angles, max_range_m, shape)``.

    ``origins`` ``(..., 2)`` and ``angles`` ``(...)`` broadcast against each other; ``shape`` is
    the broadcast shape of the results.
    """
    origins = np.asarray(origins, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    if origins.shape[-1:] != (2,):
        raise ValueError(f"origins must have shape (..., 2), got {origins.shape}")
    max_range_m = float(max_range_m)
    if not max_range_m > 0:
        raise ValueError(f"max_range_m must be > 0, got {max_range_m}")
    return origins, angles, max_range_m, np.broadcast_shapes(origins.shape[:-1], angles.shape)


class MapModel(ABC):
    """An environment: geometry queries in the map frame.

    A *site* is a place a landmark can be mounted (for grids: an occupied working cell). Site
    ids are stable for a given map and working resolution. A beam that hits an obstacle inside
    a landmark's site is a landmark beam.
    """

    #: Registered map kind, e.g. ``"occupancy-grid"``.
    kind: ClassVar[str] = ""
    #: Cell size of the working representation (placement, uniqueness), metres.
    working_resolution_m: float

    @property
    @abstractmethod
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the map, metres."""

    @abstractmethod
    def raycast(self, origins: np.ndarray, angles: np.ndarray, max_range_m: float, *,
                working: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays from ``origins`` ``(R, 2)`` along map-frame ``angles`` ``(R,)``.

        Returns ``ranges`` ``(R,)`` (``inf`` where nothing is hit within ``max_range_m``) and
        ``hit_ids`` ``(R,)``: the site id holding the hit (``-1`` for no hit). With
        ``working=True`` the working representation is traversed and the range is chosen so
        that the endpoint lies inside the hit working cell.
        """

    @abstractmethod
    def obstacle_distance(self, points: np.ndarray, *, working: bool = False) -> np.ndarray:
        """Distance ``(P,)`` from points ``(P, 2)`` to the nearest obstacle, metres."""

    @abstractmethod
    def landmark_distance(self, points: np.ndarray, landmark_ids: np.ndarray, *,
                          working: bool = False) -> np.ndarray:
        """Distance ``(P,)`` to the nearest landmark among ``landmark_ids`` (``inf`` if none)."""

    @abstractmethod
    def candidates(self) -> Sites:
        """Every site a landmark could be mounted at (before visibility and mask filters)."""

    @abstractmethod
    def free_space(self) -> FreeSpace:
        """Centres of the free working cells (where states are)."""

    @abstractmethod
    def is_free(self, points: np.ndarray) -> np.ndarray:
        """Bool ``(P,)``: can the robot be at these points (full fidelity)?"""

    def distance_grid(self, *, working: bool = False) -> DistanceGrid | None:
        """Obstacle distances as a raster for fast kernels, or None if the map has none."""
        return None

    def landmark_distance_grid(self, landmark_ids: np.ndarray, *,
                               working: bool = False) -> np.ndarray | None:
        """Distance to the nearest landmark per cell of :meth:`distance_grid`'s raster."""
        return None

    def site_cells(self, site_ids: np.ndarray) -> np.ndarray:
        """Flat cell ids of ``distance_grid(working=True)`` holding the given sites."""
        raise NotImplementedError


class GaussianField(NamedTuple):
    """Parameters of a Gaussian likelihood-field sensor (paper eq. 7-8), metres.

    What :meth:`SensorModel.gaussian_field` declares to engines that exploit the model's
    structure (the fast uniqueness engine): plain beams score ``log N(min(d, max_dist_m); 0,
    sigma_range_m)`` of the endpoint's obstacle distance, landmark beams the same with
    ``sigma_landmark_m`` and the landmark distance.
    """

    sigma_range_m: float
    sigma_landmark_m: float
    max_dist_m: float


def _check_weighting(z_hit, z_rand, temperature, combination, combinations) -> None:
    try:
        ok = 0.0 <= float(z_hit) and 0.0 <= float(z_rand) and float(z_hit) + float(z_rand) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"expected z_hit, z_rand >= 0 with z_hit + z_rand > 0, got {z_hit!r}, "
                         f"{z_rand!r}", field="z_hit")
    try:
        t_ok = float(temperature) > 0 and math.isfinite(float(temperature))
    except (TypeError, ValueError):
        t_ok = False
    if not t_ok:
        raise InputError(f"expected a finite number > 0, got {temperature!r}",
                         field="temperature")
    if combination not in combinations:
        raise InputError(f"expected one of {', '.join(combinations)}, got {combination!r}",
                         field="combination")


class ScanEvaluator(ABC):
    """A sensor's weighting function for one map and landmark set (as a Beluga sensor model).

    Built by :meth:`SensorModel.evaluator`; scores one scan from many poses. The per-beam
    mixture (``z_hit``, ``z_rand``, ``max_range_m``), the way beams are combined
    (``combination``) and the ``temperature`` are fixed at construction, so every caller (the
    filter, the uniqueness engines) scores exactly the same model.

    Subclasses implement :meth:`log_likelihood`; :meth:`__call__` divides it by the temperature.
    """

    #: Beam combinations the evaluator supports (first: the default).
    combinations: ClassVar[tuple[str, ...]] = ("product",)

    def __init__(self, *, z_hit: float = 1.0, z_rand: float = 0.0,
                 max_range_m: float = 10.0, temperature: float = 1.0,
                 combination: str = "product"):
        _check_weighting(z_hit, z_rand, temperature, combination, self.combinations)
        self.z_hit, self.z_rand = float(z_hit), float(z_rand)
        self.max_range_m = float(max_range_m)
        if not self.max_range_m > 0:
            raise InputError(f"expected > 0, got {max_range_m!r}", field="max_range_m")
        self.temperature = float(temperature)
        self.combination = combination

    @abstractmethod
    def log_likelihood(self, scan: Scan, poses: np.ndarray) -> np.ndarray:
        """``log p(scan | pose, m)`` ``(P,)`` for poses ``(P, 3)`` (before the temperature).

        Beams with a non-finite range (no return) are skipped.
        """

    def __call__(self, scan: Scan, poses: np.ndarray) -> np.ndarray:
        """Log-weights ``(P,)``: :meth:`log_likelihood` divided by the temperature."""
        ll = self.log_likelihood(scan, poses)
        return ll if self.temperature == 1.0 else ll / self.temperature


class SensorModel(ABC):
    """A laser with landmark detection, and its observation model.

    The model is :meth:`evaluator` (a :class:`ScanEvaluator` for a map and landmark set): the
    filter and the uniqueness engines score scans only through it. A sensor whose model is the
    Gaussian likelihood field of eq. 7-8 says so with :meth:`gaussian_field`, which lets the fast
    uniqueness engine use its structure; every other sensor works with the reference engine.
    """

    #: Registered sensor name (messages name it).
    name: ClassVar[str] = ""
    bearings_rad: np.ndarray
    max_range_m: float

    @abstractmethod
    def ideal_scans(self, map: MapModel, poses: np.ndarray,
                    landmark_ids: np.ndarray) -> ScanBatch:
        """Most likely scans z^{x*} at poses ``(S, 3)`` on the working representation."""

    @abstractmethod
    def evaluator(self, map: MapModel, landmark_ids: np.ndarray, *, working: bool = False,
                  z_hit: float = 1.0, z_rand: float = 0.0, max_range_m: float | None = None,
                  temperature: float = 1.0, combination: str = "product") -> ScanEvaluator:
        """The weighting function on ``map`` with landmarks ``landmark_ids``.

        ``working`` selects the map's working representation (uniqueness) or its full
        fidelity (localization); ``max_range_m`` defaults to the sensor's. An option the model
        cannot honour raises :class:`~lmplace.errors.InputError` naming it.
        """

    @abstractmethod
    def simulate(self, map: MapModel, landmark_ids: np.ndarray, pose: np.ndarray,
                 rng: np.random.Generator) -> Scan:
        """A noisy scan from a continuous pose ``(3,)`` (full fidelity)."""

    def log_likelihood(self, map: MapModel, landmark_ids: np.ndarray, scan: Scan,
                       poses: np.ndarray, *, working: bool = False) -> np.ndarray:
        """``log p(scan | pose, m)`` ``(P,)`` for poses ``(P, 3)`` of the plain model (one call;
        build an :meth:`evaluator` once to score many scans)."""
        return self.evaluator(map, landmark_ids, working=working).log_likelihood(scan, poses)

    def gaussian_field(self) -> GaussianField | None:
        """The Gaussian likelihood-field parameters when the model is eq. 7-8, else None."""
        return None

    @property
    def label(self) -> str:
        """How messages name the sensor."""
        return self.name or type(self).__name__


class Engine(ABC):
    """A uniqueness engine: normalized uniqueness ``U_n`` of every state of one problem for
    landmark sets (docs/design.md, section 4; docs/plugins.md, "Engines").

    What sessions, placers and objectives use. An engine sums, per state ``x``, the
    likelihoods ``p(z^{x*} | x~, m)`` over the states ``x~`` of its *pairs*
    (:meth:`pair_states`: every state, or the ones a pruning engine keeps); nothing here
    assumes a laser or a likelihood field, so an engine for another sensor (e.g. landmarks
    only) implements the same surface.

    Attributes
    ----------
    problem : UniquenessProblem
        States, ideal scans, map, sensor, candidates and normalization
        (:class:`~lmplace.uniqueness.problem.UniquenessProblem`).
    """

    #: Registered engine name (``UniquenessResult.engine`` and messages name it).
    name: ClassVar[str] = ""
    problem: Any

    def evaluate_rows(self, landmark_ids: Iterable[int], rows: Iterable[int]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``(log_u, log_un)`` of the states ``rows`` only, with landmarks at ``landmark_ids``.

        An engine implements this or :meth:`evaluate` (each defaults to the other). The
        default takes the rows of a whole :meth:`evaluate`.
        """
        if type(self).evaluate is Engine.evaluate:
            raise NotImplementedError(f"{type(self).__name__} implements neither evaluate "
                                      "nor evaluate_rows")
        rows = np.asarray(list(rows), dtype=np.int64)
        result = self.evaluate(landmark_ids)
        return result.log_u[rows], result.log_un[rows]

    def evaluate(self, landmark_ids: Iterable[int] = ()) -> UniquenessResult:
        """The :class:`~lmplace.types.UniquenessResult` of every state with landmarks at
        ``landmark_ids``.

        The default evaluates every row through :meth:`evaluate_rows` (``info["pairs"]`` is
        ``M²``: every pair); an engine with a whole-map path of its own overrides it.
        """
        if type(self).evaluate_rows is Engine.evaluate_rows:
            raise NotImplementedError(f"{type(self).__name__} implements neither evaluate "
                                      "nor evaluate_rows")
        start = time.perf_counter()
        landmarks = self.problem.check_landmarks(landmark_ids)
        log_u, log_un = self.evaluate_rows(landmarks, range(self.n_states))
        return UniquenessResult(log_u, log_un, landmarks, self.name,
                                time.perf_counter() - start, self.problem.normalization,
                                {"pairs": self.n_states ** 2})

    @abstractmethod
    def session(self, landmark_ids: Iterable[int] = ()) -> Any:
        """An incremental :class:`~lmplace.uniqueness.result.Session` starting from
        ``landmark_ids`` (greedy placement adds and removes landmarks through it)."""

    @property
    @abstractmethod
    def bound_constant(self) -> float:
        """``B = min_x log p(z^{x*} | x, ∅)``: the paper's normalizer (``"bound"``)."""

    @property
    def n_states(self) -> int:
        """States ``M`` of the problem."""
        return len(self.problem.states)

    def pair_states(self, row: int) -> np.ndarray:
        """The states ``x~`` (ascending, ``row`` itself included) whose likelihood enters the
        uniqueness of state ``row``: every state, unless the engine prunes pairs."""
        return np.arange(self.n_states, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class ObjectiveContext:
    """What an objective without an incremental reduction sees besides ``U_n``.

    Engines pass it as ``context=`` to objectives whose ``reduction`` is None, once per
    candidate set they score (docs/design.md, section 5). With it an objective can look at the
    states, their weights, the map and sensor, and evaluate uniqueness for *other* landmark
    sets, e.g. the expected average when each landmark is missing with probability ``p``.

    Attributes
    ----------
    engine : Engine
        The uniqueness engine (``evaluate(landmark_ids) -> UniquenessResult``,
        :meth:`Engine.pair_states`, ...).
    landmark_ids : tuple of int
        The landmark set ``u_n`` belongs to (installed ones first, then picks, then the
        candidate being scored).
    weights : ndarray or None
        Per-state weights ``(M,)``.
    """

    engine: Engine
    landmark_ids: tuple[int, ...]
    weights: np.ndarray | None = None

    @property
    def problem(self) -> Any:
        """The :class:`~lmplace.uniqueness.problem.UniquenessProblem` (states, scans, map,
        sensor, candidates)."""
        return self.engine.problem

    @property
    def states(self) -> Any:
        """The :class:`~lmplace.types.StateSpace` (``poses`` ``(M, 3)``, cells, headings)."""
        return self.problem.states

    def u_n(self, landmark_ids: Iterable[int]) -> np.ndarray:
        """Normalized uniqueness ``(M,)`` with another landmark set."""
        return self.engine.evaluate(tuple(int(i) for i in landmark_ids)).u_n


class Objective(ABC):
    """Reduces per-state normalized uniqueness ``(M,)`` to one number to maximize.

    ``reduction`` tells incremental engines how to update the value when one landmark is added:
    ``"mean"`` (weighted mean) or ``"min"`` (minimum over states with positive weight), which
    the fast engine evaluates in compiled code with exact bounds; or None: the engine computes
    ``U_n`` for each candidate set and calls the objective with ``context=`` an
    :class:`ObjectiveContext` (slower, but any function of the states and landmarks works).
    """

    name: ClassVar[str] = ""
    reduction: ClassVar[str | None] = "mean"

    @abstractmethod
    def __call__(self, u_n: np.ndarray, weights: np.ndarray | None = None, *,
                 context: ObjectiveContext | None = None) -> float:
        """The objective value (``context`` is given to objectives whose reduction is None)."""


def objective_value(objective: Objective, u_n: np.ndarray, weights: np.ndarray | None = None,
                    *, engine: Engine | None = None, landmark_ids: Iterable[int] = ()) -> float:
    """``objective(u_n, weights)``, with an :class:`ObjectiveContext` when its ``reduction`` is
    None (what engines and placers call, so ``mean``/``min`` objectives need no context)."""
    if getattr(objective, "reduction", None) in ("mean", "min") or engine is None:
        return objective(u_n, weights)
    return objective(u_n, weights, context=ObjectiveContext(
        engine, tuple(int(i) for i in landmark_ids), weights))


class Placer(ABC):
    """Chooses landmark sites for a placement problem (see :mod:`lmplace.placement`)."""

    name: ClassVar[str] = ""

    @abstractmethod
    def place(self, problem: Any, rng: np.random.Generator) -> Placement:
        """Return the ordered picks and the objective trace."""


class Localizer(ABC):
    """A pose filter over a map with landmarks."""

    @abstractmethod
    def init_global(self, n_particles: int, rng: np.random.Generator) -> None:
        """Spread particles uniformly over free space."""

    @abstractmethod
    def init_tracking(self, pose: np.ndarray, std: np.ndarray, n_particles: int,
                      rng: np.random.Generator) -> None:
        """Gaussian particles around ``pose`` ``(3,)`` with std ``(3,)``."""

    @abstractmethod
    def step(self, odometry: np.ndarray | None, scan: Scan | None) -> None:
        """Predict with the odometry increment ``(dx, dy, dtheta)`` (robot frame of the previous
        odometry pose, i.e. ``prev⁻¹ ∘ cur``), then correct with ``scan`` (either may be None)."""

    @abstractmethod
    def estimate(self) -> np.ndarray:
        """Weighted mean pose ``(3,)`` (circular mean of the heading)."""

    @property
    @abstractmethod
    def particles(self) -> np.ndarray:
        """Particle poses ``(P, 3)``."""

    @property
    @abstractmethod
    def weights(self) -> np.ndarray:
        """Normalized particle weights ``(P,)``."""

    def diagnostics(self) -> dict[str, float]:
        """Numbers about the last step for the run's trace (e.g. ``n_eff``); may be empty."""
        return {}


class Executor(ABC):
    """Runs independent trials: ``fn(item)`` for each item, results as they finish."""

    @abstractmethod
    def map_unordered(self, fn: Callable[[Any], Any],
                      items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, fn(items[index]))`` in completion order."""

    def close(self) -> None:  # noqa: B027 - optional hook, most executors hold nothing
        """Release workers."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
