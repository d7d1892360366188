"""The uniqueness problem: state space, ideal scans and candidate sites (docs/design.md, section 3).

References
----------
D. Meyer-Delius, M. Beinhofer, A. Kleiner, W. Burgard, "Using Artificial Landmarks to Reduce the
Ambiguity in the Environment of a Mobile Robot", ICRA 2011, sections IV-VI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import MapModel, SensorModel
from lmplace.resources import (  # noqa: F401 - re-exported: the memory budget lived here
    MEMORY_ENV,
    check_memory,
    default_memory_limit_bytes,
    format_bytes,
    resolve_memory_limit,
)
from lmplace.types import ScanBatch, Sites, StateSpace

__all__ = ["NORMALIZATIONS", "CANDIDATE_SETS", "UniquenessProblem", "build_problem",
           "default_memory_limit_bytes", "check_memory", "format_bytes"]

#: ``"self"``: U_n = p(z^x | x) · U (posterior of the true state); ``"bound"``: the paper's
#: U_n = U · min_x p(z^x | x, ∅).
NORMALIZATIONS = ("self", "bound")

#: Candidate sets: ``"visible"`` (default), the sites at least one ideal beam hits (a landmark
#: nothing sees cannot change any scan); ``"occupied"``, every site (occupied working cell), the
#: paper's set. The gradient rule multiplies each gain by ``N = len(candidates)``, so with
#: ``"occupied"`` the same ``epsilon`` stops later: on real maps the visible set is 15-18 %
#: smaller (docs/uniqueness.md, "Candidates").
CANDIDATE_SETS = ("visible", "occupied")


@dataclass(frozen=True, eq=False)
class UniquenessProblem:
    """States, ideal landmark-free scans and candidate sites of a map and sensor.

    Attributes
    ----------
    map : MapModel
    sensor : SensorModel
    states : StateSpace
        Free working cells × ``n_theta`` headings ``2πj/n_theta`` (cell by cell, headings
        fastest); ``M = len(states)``.
    scans : ScanBatch
        Ideal scans z^{x*} ``(M, K)`` without landmarks (``landmark`` all False); ``hit_ids``
        are site ids (``-1``: no return, beam skipped).
    candidates : Sites
        Sites hit by at least one ideal beam (``candidate_set = "visible"``) or every site
        (``"occupied"``), ∩ ``allowed_site_ids``, ascending ids; ``N``.
    normalization : str
        ``"self"`` or ``"bound"`` (see :data:`NORMALIZATIONS`).
    memory_limit_bytes : int
        What engines built on this problem may allocate.
    candidate_set : str
        ``"visible"`` or ``"occupied"`` (see :data:`CANDIDATE_SETS`).
    info : dict
        Timings and counts.
    """

    map: MapModel
    sensor: SensorModel
    states: StateSpace
    scans: ScanBatch
    candidates: Sites
    normalization: str = "self"
    memory_limit_bytes: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    candidate_set: str = "visible"

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_beams(self) -> int:
        return self.scans.ranges.shape[1]

    @cached_property
    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cos, sin)`` of ``theta_j + bearing_k``, each ``(n_theta, K)``.

        Every engine computes beam endpoints as ``xy + r * cos/sin[...]`` from these tables, so
        they agree bit for bit on which cell an endpoint falls in.
        """
        n = self.states.n_theta
        theta = heading_values(n)
        a = theta[:, None] + np.asarray(self.scans.bearings_rad)[None, :]
        return np.cos(a), np.sin(a)

    @cached_property
    def site_ids(self) -> np.ndarray:
        """All sites of the map (sorted), whether or not a beam hits them."""
        return np.sort(np.asarray(self.map.candidates().ids, dtype=np.int64))

    def check_landmarks(self, landmark_ids, *, field: str = "landmark_ids") -> tuple[int, ...]:
        """Validated landmark ids (sites of the map), unique, in the given order."""
        ids = np.asarray(list(landmark_ids) if not isinstance(landmark_ids, np.ndarray)
                         else landmark_ids).ravel()
        if ids.size and not np.issubdtype(ids.dtype, np.integer):
            if not np.all(np.equal(np.mod(ids.astype(float), 1), 0)):
                raise InputError(f"expected integer site ids, got {ids[:5].tolist()}",
                                 field=field)
        ids = ids.astype(np.int64)
        sites = self.site_ids
        pos = np.searchsorted(sites, ids)
        ok = (pos < len(sites)) & (sites[np.minimum(pos, len(sites) - 1)] == ids)
        if not ok.all():
            bad = ids[~ok][:5].tolist()
            raise InputError(f"{bad} are not sites of the map (occupied working cells)",
                             field=field)
        _, first = np.unique(ids, return_index=True)
        return tuple(int(i) for i in ids[np.sort(first)])


def heading_values(n_theta: int) -> np.ndarray:
    """Headings ``2πj/n_theta``, ``j = 0..n_theta-1`` (radians, map frame)."""
    return 2.0 * np.pi * np.arange(n_theta, dtype=np.float64) / n_theta


def build_problem(map: MapModel, sensor: SensorModel, *, n_theta: int = 4,
                  normalization: str = "self", allowed_site_ids=None,
                  memory_limit_mb: float | None = None,
                  candidates: str = "visible") -> UniquenessProblem:
    """States, ideal scans and candidates for ``map`` seen by ``sensor``.

    Parameters
    ----------
    map : MapModel
    sensor : SensorModel
    n_theta : int
        Headings per free cell (4: 90°, as in the paper).
    normalization : {"self", "bound"}
        How engines normalize uniqueness (:data:`NORMALIZATIONS`).
    allowed_site_ids : array_like of int, optional
        Candidates are restricted to these sites (a mountable mask minus a forbidden one).
    memory_limit_mb : float, optional
        Memory budget of this problem and its engines (default: ``$LMPLACE_MEMORY_LIMIT_MB`` or
        half the available RAM). Exceeding it raises :class:`lmplace.errors.ResourceError`.
    candidates : {"visible", "occupied"}
        Which sites are candidates (:data:`CANDIDATE_SETS`): those an ideal beam hits
        (default), or every occupied working cell, as in the paper.

    Raises
    ------
    InputError
        Bad ``n_theta`` / ``normalization`` / ``candidates``, or a map without free space.
    ResourceError
        The state space and its scans would not fit in memory.
    """
    import time

    start = time.perf_counter()
    if isinstance(n_theta, bool) or not isinstance(n_theta, (int, np.integer)) or n_theta < 1:
        raise InputError(f"expected a whole number >= 1, got {n_theta!r}", field="n_theta")
    n_theta = int(n_theta)
    if normalization not in NORMALIZATIONS:
        raise InputError(f"expected one of {', '.join(NORMALIZATIONS)}, got {normalization!r}",
                         field="normalization")
    if candidates not in CANDIDATE_SETS:
        raise InputError(f"expected one of {', '.join(CANDIDATE_SETS)}, got {candidates!r}",
                         field="candidates")
    limit = resolve_memory_limit(memory_limit_mb)
    free = map.free_space()
    n_cells = len(free)
    if n_cells == 0:
        raise InputError("the map has no free space at the working resolution, so there are "
                         "no states (check the map's free threshold or use a finer resolution)",
                         source=getattr(map, "source", None))
    k = len(sensor.bearings_rad)
    m = n_cells * n_theta
    # ranges, hits, flags (8 + 8 + 1) plus ray-cast temporaries (origins, angles, outputs).
    check_memory(m * k * (17 + 56), limit, f"the state space ({m:,} states x {k} beams)")
    theta = heading_values(n_theta)
    xy = np.repeat(np.asarray(free.positions, dtype=np.float64), n_theta, axis=0)
    states = StateSpace(
        xy=xy,
        theta=np.tile(theta, n_cells),
        cell_ids=np.repeat(np.asarray(free.cell_ids, dtype=np.int64), n_theta),
        heading_index=np.tile(np.arange(n_theta, dtype=np.int64), n_cells),
        n_theta=n_theta,
    )
    scans = sensor.ideal_scans(map, states.poses, np.zeros(0, dtype=np.int64))
    hit = np.unique(scans.hit_ids[scans.hit_ids >= 0])
    sites = map.candidates()
    keep = np.isin(sites.ids, hit) if candidates == "visible" else np.ones(len(sites.ids), bool)
    if allowed_site_ids is not None:
        keep &= np.isin(sites.ids, np.asarray(allowed_site_ids, dtype=np.int64).ravel())
    ids = np.asarray(sites.ids)[keep].astype(np.int64)
    pos = np.asarray(sites.positions)[keep]
    order = np.argsort(ids, kind="stable")
    chosen = Sites(ids[order], pos[order])
    info = {"n_cells": n_cells, "n_states": m, "n_beams": k, "n_candidates": len(chosen),
            "n_visible": int(np.isin(sites.ids, hit).sum()), "n_sites": len(sites),
            "candidate_set": candidates, "seconds": time.perf_counter() - start}
    return UniquenessProblem(map, sensor, states, scans, chosen, normalization, limit, info,
                             candidates)
