"""The placement problem: what a placer chooses from and what it maximizes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, Objective, SensorModel, objective_value
from lmplace.types import Sites


@dataclass
class PlacementProblem:
    """Everything a :class:`~lmplace.interfaces.Placer` needs.

    Attributes
    ----------
    uniqueness : UniquenessProblem
        States, ideal scans and the visible sites (:func:`lmplace.uniqueness.build_problem`).
    engine : object
        A uniqueness engine over ``uniqueness`` (``evaluate``, ``session``).
    objective : Objective
        What greedy placers maximize (``avg`` by default).
    candidates : Sites
        Sites a placer may pick: visible, allowed by the masks, not already installed.
    existing_ids : tuple of int
        Installed landmarks that stay.
    weights : ndarray or None
        Per-state weights ``(M,)`` for the objective.
    """

    uniqueness: Any
    engine: Any
    objective: Objective
    candidates: Sites
    existing_ids: tuple[int, ...] = ()
    weights: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def map(self) -> MapModel:
        return self.uniqueness.map

    @property
    def n_candidates(self) -> int:
        return len(self.candidates)

    def positions(self, site_ids) -> np.ndarray:
        """Map-frame positions ``(L, 2)`` of sites."""
        sites = self.map.candidates()
        lookup = {int(s): i for i, s in enumerate(sites.ids)}
        return sites.positions[[lookup[int(s)] for s in site_ids]].reshape(-1, 2)

    def trace(self, site_ids) -> np.ndarray:
        """Objective with the existing landmarks plus the first ``k`` of ``site_ids``."""
        session = self.engine.session(self.existing_ids)

        def value() -> float:
            return objective_value(self.objective, session.u_n, self.weights,
                                   engine=self.engine, landmark_ids=session.landmark_ids)

        values = [value()]
        for site in site_ids:
            session.add(int(site))
            values.append(value())
        return np.asarray(values)


def _check_sessions(engine: str) -> None:
    """Refuse, before any work, an engine plugin whose factory declares ``sessions = False``
    (uniqueness maps only, e.g. ``streaming``): placement runs on incremental sessions."""
    from lmplace.errors import UnknownPluginError
    from lmplace.registry import get_registry

    try:
        factory = get_registry().get("engine", engine).factory
    except UnknownPluginError:
        return  # make_engine reports it
    if getattr(factory, "sessions", True) is False:
        raise InputError(f"the {engine} engine computes uniqueness maps only (lmplace "
                         "uniqueness); placement needs incremental sessions: use --engine "
                         "fast (with a coarser working resolution or fewer headings if it "
                         "runs out of memory)", field="engine")


def build_placement_problem(map: MapModel, sensor: SensorModel, *, objective: Objective,
                            engine: str = "fast", n_theta: int = 4,
                            normalization: str = "self", allowed_site_ids=None,
                            existing_ids=(), weights=None,
                            engine_options: dict | None = None, allow_clutter: bool = False,
                            min_wall_px: int | None = None,
                            candidates: str = "visible",
                            mount_options=None) -> PlacementProblem:
    """Build states, ideal scans and the engine, then restrict candidates.

    Existing landmarks are kept in the map (they shape every scan) but are not candidates.
    Unless ``allow_clutter``, sites that are clutter rather than wall (fewer than
    ``min_wall_px`` occupied native pixels, or no wall face an ideal beam hits on the native map;
    :func:`lmplace.placement.mounts.wall_site_mask`, with the stripe of ``mount_options``, a
    :class:`~lmplace.placement.mounts.MountOptions`) are not candidates either. ``weights`` is
    an array ``(M,)`` or a callable ``weights(states) -> (M,)`` (e.g. traffic weights, which need
    the state space).
    ``candidates`` picks the candidate set (:data:`lmplace.uniqueness.problem.CANDIDATE_SETS`).
    """
    import dataclasses

    from lmplace.placement.mounts import wall_site_mask
    from lmplace.uniqueness import build_problem, make_engine

    _check_sessions(engine)
    existing = tuple(int(s) for s in existing_ids)
    sites = map.candidates()
    known = set(sites.ids.tolist())
    for s in existing:
        if s not in known:
            raise InputError(f"existing landmark {s} is not a site of the map",
                             field="existing")
    allowed = None
    if allowed_site_ids is not None:
        allowed = np.union1d(np.asarray(allowed_site_ids, dtype=np.int64),
                             np.asarray(existing, dtype=np.int64))
    uniqueness = build_problem(map, sensor, n_theta=n_theta, normalization=normalization,
                               allowed_site_ids=allowed, candidates=candidates)
    if not allow_clutter:
        cand = uniqueness.candidates
        keep = wall_site_mask(uniqueness, cand.ids, min_wall_px=min_wall_px,
                              options=mount_options)
        keep |= np.isin(cand.ids, np.asarray(existing, dtype=np.int64))
        uniqueness = dataclasses.replace(
            uniqueness, candidates=Sites(cand.ids[keep], cand.positions[keep]),
            info={**uniqueness.info, "n_candidates": int(keep.sum()),
                  "n_clutter": int((~keep).sum())})
    eng = make_engine(engine, uniqueness, **(engine_options or {}))
    if callable(weights):
        weights = weights(uniqueness.states)
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (len(uniqueness.states),):
            raise InputError(f"expected {len(uniqueness.states)} state weights, got "
                             f"{weights.shape}", field="weights")
    pick = ~np.isin(uniqueness.candidates.ids, np.asarray(existing, dtype=np.int64))
    candidates = Sites(uniqueness.candidates.ids[pick], uniqueness.candidates.positions[pick])
    info = {}
    if allowed is not None:
        # for figures: the sites a mask keeps a landmark off
        info["masked_site_ids"] = sites.ids[~np.isin(sites.ids, allowed)]
    return PlacementProblem(uniqueness, eng, objective, candidates, existing, weights, info)


def count_error(count: int, problem) -> InputError:
    """The error for a ``count`` above the candidates of ``problem``, saying how many clutter
    sites were left out (and how to keep them) when that is why there are so few."""
    n = problem.n_candidates
    info = getattr(getattr(problem, "uniqueness", None), "info", None) or {}
    n_clutter = int(info.get("n_clutter", 0))
    why = (f"; {n_clutter} clutter sites (specks, or no straight wall face as long as the "
           "stripe plus margin) were left out: --allow-clutter keeps them" if n_clutter else "")
    return InputError(f"count {count} is larger than the number of candidates ({n}){why}",
                      field="count")

