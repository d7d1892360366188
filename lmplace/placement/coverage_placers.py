"""Placers for the integrator's rules: ``coverage`` (coverage first) and ``coverage-uniqueness``
(meet coverage and geometry, then raise uniqueness until the gradient rule stops).

``coverage`` runs the multi-cover greedy of :mod:`lmplace.placement.coverage` (every place sees
at least ``min_visible`` landmarks, with ``max_gdop`` a bounded position DOP) with its repair
rounds. Asked for more landmarks than full coverage needs (``count``, as in a study at equal
counts), it raises the rule by one landmark (``K + 1``, ``K + 2``, ...) and goes on: the
redundancy an installer adds ("better 4–5"), never uniqueness. Asked for fewer, it keeps the
first ``count`` picks.

``coverage-uniqueness`` does the same coverage stage, then continues with the paper's greedy
(Algorithm 1 on the problem's objective and engine, the coverage picks kept as installed) until
the normalized gradient drops below ``epsilon``, or up to ``count``.

The coverage rule may be judged with another sensor than the problem's (``coverage_sensor``):
a study places for uniqueness with the laser's fast engine (the reflector's landmark engine is
``O(M²)`` per evaluation) while the rule is the reflector scanner's (docs/reflectors.md).

Both end their coverage stage as ``lmplace place --objective coverage`` does with swaps
(``swap_rounds``, ``swap_shortlist``; :func:`~lmplace.placement.coverage_swap.swap_search`):
placed landmarks traded for candidates that keep the covered share and raise the average
uniqueness of the problem's sensor, when it is a likelihood field (the laser's; with the
reflector judging coverage that is ``place --sensor reflector --tie-sensor likelihood-field``).
The rule is raised, or the greedy on uniqueness continues, from the swapped layout.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Placer
from lmplace.types import Placement, Sites

__all__ = ["CoveragePlacer", "CoverageUniquenessPlacer", "coverage_stage", "swap_rounds_for"]


def swap_rounds_for(problem, swap_rounds: int | None) -> int:
    """Rounds of swaps a coverage placer runs on ``problem``: ``swap_rounds`` when given, else
    :data:`~lmplace.placement.coverage_swap.SWAP_ROUNDS` when the problem's sensor is a
    likelihood field (its uniqueness is what swaps raise) and 0 otherwise."""
    if swap_rounds is not None:
        return int(swap_rounds)
    from lmplace.placement.coverage_swap import SWAP_ROUNDS

    return SWAP_ROUNDS if _has_field(problem.uniqueness.sensor) else 0


def _has_field(sensor) -> bool:
    field = getattr(sensor, "gaussian_field", None)
    return field is not None and field() is not None


def coverage_stage(problem, *, min_visible: int = 3, max_gdop: float | None = None,
                   coverage_sensor: str | None = None,
                   coverage_sensor_options: dict | None = None,
                   count: int | None = None, tie_break: str | None = "uniqueness",
                   raise_rule: bool = False, swap_rounds: int = 0,
                   swap_shortlist: int | None = None
                   ) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Coverage picks for a :class:`~lmplace.placement.problem.PlacementProblem`.

    Candidates are the problem's; its existing landmarks count. Without ``count`` the greedy
    stops when every coverable place is covered (with repair rounds). With ``count``: at most
    that many; when ``raise_rule`` and full coverage took fewer, the rule is raised by one
    landmark at a time until ``count`` are placed or no candidate gains.

    Ties (``tie_break="uniqueness"``) and ``swap_rounds`` rounds of swaps
    (:func:`~lmplace.placement.coverage.place_coverage`) go by the uniqueness of the problem's
    sensor: when the coverage sensor is another one, the problem's sensor is
    ``place_coverage``'s ``tie_sensor`` (as ``place --tie-sensor``). Swaps need that sensor to
    be a likelihood field (else :class:`~lmplace.errors.InputError`, field ``swap_rounds``).

    Returns
    -------
    picks : tuple of int
        New site ids in order.
    info : dict
        ``coverage_picks`` (what full coverage took), ``min_visible_final``, ``stop``, and with
        swaps ``swaps``, ``swap_rounds``, ``swap_stop``, ``uniqueness_before_swaps``,
        ``uniqueness_after_swaps``.
    """
    from lmplace.placement.coverage import coverage_greedy, place_coverage
    from lmplace.registry import get_registry

    own = problem.uniqueness.sensor
    sensor = own if coverage_sensor is None else \
        get_registry().create("sensor", coverage_sensor, **(coverage_sensor_options or {}))
    if swap_rounds and not _has_field(own):
        raise InputError(f"swaps raise a likelihood-field sensor's uniqueness; the problem's "
                         f"sensor {getattr(own, 'label', type(own).__name__)!r} has none "
                         f"(place with a likelihood-field sensor, or swap_rounds = 0)",
                         field="swap_rounds")
    tie_sensor = None
    if coverage_sensor is not None and _has_field(own) and (
            tie_break == "uniqueness" or swap_rounds):
        tie_sensor = own
    existing = tuple(int(s) for s in problem.existing_ids)
    _, result, vis = place_coverage(
        problem.map, sensor, min_visible=min_visible, max_gdop=max_gdop,
        n_theta=int(problem.uniqueness.states.n_theta), existing_ids=existing,
        allowed_site_ids=problem.candidates.ids, max_count=count, tie_break=tie_break,
        weights=problem.weights, tie_sensor=tie_sensor, swap_rounds=int(swap_rounds),
        swap_shortlist=swap_shortlist)
    picks = list(result.landmark_ids)
    info: dict[str, Any] = {"coverage_picks": len(picks), "coverage_stop": result.stop_reason,
                            "coverage_share": float(result.share_trace[-1]),
                            "min_visible_final": int(min_visible),
                            "tie_break": str(result.info.get("tie_break", ""))}
    swaps = result.info.get("swaps")
    if swaps is not None:
        info.update(swaps=len(swaps.swaps), swap_rounds=int(swaps.rounds),
                    swap_stop=swaps.stop_reason,
                    uniqueness_before_swaps=float(swaps.value_before),
                    uniqueness_after_swaps=float(swaps.value_after))
    k = int(min_visible)
    cand = np.intersect1d(problem.candidates.ids, vis.site_ids)
    while raise_rule and count is not None and len(picks) < count and k < len(cand):
        k += 1
        more = coverage_greedy(vis, min_visible=k, max_gdop=max_gdop, weights=problem.weights,
                               existing_ids=(*existing, *picks), candidate_ids=cand,
                               max_count=count - len(picks))
        picks += list(more.landmark_ids)
        info["min_visible_final"] = k
        if not more.landmark_ids and more.stop_reason == "no gain":
            break
    return tuple(picks[:count] if count is not None else picks), info


def _result(problem, picks: tuple[int, ...], name: str, info: dict, start: float,
            stop_count: int | None = None) -> Placement:
    trace = problem.trace(picks)
    return Placement(landmark_ids=tuple(picks), existing_ids=tuple(problem.existing_ids),
                     objective_trace=trace, gains=np.diff(trace),
                     stop_count=len(picks) if stop_count is None else stop_count,
                     n_candidates=problem.n_candidates, placer=name,
                     info={**info, "seconds": time.perf_counter() - start})


def _check_rule(min_visible, max_gdop) -> None:
    if isinstance(min_visible, bool) or int(min_visible) != min_visible or min_visible < 1:
        raise InputError(f"expected a whole number >= 1, got {min_visible!r}",
                         field="min_visible")
    if max_gdop is not None and not float(max_gdop) > 0:
        raise InputError(f"expected a number > 0, got {max_gdop!r}", field="max_gdop")


class CoveragePlacer(Placer):
    """Coverage first (module docstring).

    Parameters
    ----------
    min_visible : int
        Landmarks every place must see.
    max_gdop : float, optional
        Largest position DOP of a covered place.
    count : int, optional
        Place exactly this many when the candidates allow (the rule is raised past full
        coverage, or the first ``count`` picks are kept).
    coverage_sensor : str, optional
        Sensor plugin that judges the rule (default: the problem's sensor).
    coverage_sensor_options : dict, optional
        Its options.
    tie_break : str
        ``"uniqueness"`` (ties by the uniqueness gain of the problem's sensor, or of the
        coverage sensor, whichever is a likelihood field) or ``"site"`` (lowest site id).
    swap_rounds : int, optional
        Most rounds of swaps after the coverage greedy (0: none). Default
        :data:`~lmplace.placement.coverage_swap.SWAP_ROUNDS` when the problem's sensor is a
        likelihood field, 0 otherwise (:func:`swap_rounds_for`).
    swap_shortlist : int, optional
        Candidates scored per removed landmark (``place --swap-shortlist``; default
        :data:`~lmplace.placement.coverage_swap.SHORTLIST`).
    """

    name = "coverage"
    deterministic = True

    def __init__(self, *, min_visible: int = 3, max_gdop: float | None = None,
                 count: int | None = None, coverage_sensor: str | None = None,
                 coverage_sensor_options: dict | None = None, tie_break: str = "uniqueness",
                 swap_rounds: int | None = None, swap_shortlist: int | None = None):
        from lmplace.placement.greedy import _check_count

        _check_rule(min_visible, max_gdop)
        for key, value, low in (("swap_rounds", swap_rounds, 0),
                                ("swap_shortlist", swap_shortlist, 1)):
            if value is not None and (isinstance(value, bool) or not isinstance(
                    value, int | np.integer) or value < low):
                raise InputError(f"expected a whole number >= {low}, got {value!r}", field=key)
        if swap_shortlist is not None and swap_rounds == 0:
            raise InputError("swap_shortlist sizes the swaps: not with swap_rounds = 0",
                             field="swap_shortlist")
        self.swap_rounds = None if swap_rounds is None else int(swap_rounds)
        self.swap_shortlist = None if swap_shortlist is None else int(swap_shortlist)
        if tie_break not in ("uniqueness", "site"):
            raise InputError(f"expected 'uniqueness' or 'site', got {tie_break!r}",
                             field="tie_break")
        self.min_visible, self.max_gdop = int(min_visible), max_gdop
        self.count = _check_count(count, "count")
        self.coverage_sensor = coverage_sensor
        self.coverage_sensor_options = dict(coverage_sensor_options or {})
        self.tie_break = tie_break

    def _coverage(self, problem, count, raise_rule):
        return coverage_stage(problem, min_visible=self.min_visible, max_gdop=self.max_gdop,
                              coverage_sensor=self.coverage_sensor,
                              coverage_sensor_options=self.coverage_sensor_options,
                              count=count, raise_rule=raise_rule,
                              tie_break="uniqueness" if self.tie_break == "uniqueness"
                              else None,
                              swap_rounds=swap_rounds_for(problem, self.swap_rounds),
                              swap_shortlist=self.swap_shortlist)

    def place(self, problem, rng: np.random.Generator | None = None) -> Placement:
        start = time.perf_counter()
        picks, info = self._coverage(problem, self.count, True)
        return _result(problem, picks, self.name, info, start)


class CoverageUniquenessPlacer(CoveragePlacer):
    """Coverage and geometry first, then the greedy on uniqueness with the gradient rule
    (module docstring). Options of :class:`CoveragePlacer`, and ``epsilon`` (the gradient
    rule's threshold) and ``max_count``. The greedy continues from the swapped layout."""

    name = "coverage-uniqueness"

    def __init__(self, *, epsilon: float = 1.0, min_visible: int = 3,
                 max_gdop: float | None = None, count: int | None = None,
                 max_count: int | None = None, coverage_sensor: str | None = None,
                 coverage_sensor_options: dict | None = None, tie_break: str = "uniqueness",
                 swap_rounds: int | None = None, swap_shortlist: int | None = None):
        from lmplace.placement.greedy import GreedyPlacer, _check_count

        super().__init__(min_visible=min_visible, max_gdop=max_gdop, count=count,
                         coverage_sensor=coverage_sensor,
                         coverage_sensor_options=coverage_sensor_options, tie_break=tie_break,
                         swap_rounds=swap_rounds, swap_shortlist=swap_shortlist)
        self.max_count = _check_count(max_count, "max_count")
        GreedyPlacer(epsilon=epsilon)  # validates
        self.epsilon = float(epsilon)

    def place(self, problem, rng: np.random.Generator | None = None) -> Placement:
        from lmplace.placement.greedy import GreedyPlacer

        start = time.perf_counter()
        limit = self.count if self.count is not None else self.max_count
        picks, info = self._coverage(problem, limit, False)
        left = None if limit is None else limit - len(picks)
        more: tuple[int, ...] = ()
        if left is None or left > 0:
            keep = ~np.isin(problem.candidates.ids, np.asarray(picks, dtype=np.int64))
            rest = dataclasses.replace(
                problem, existing_ids=(*problem.existing_ids, *picks),
                candidates=Sites(problem.candidates.ids[keep],
                                 problem.candidates.positions[keep]))
            greedy = GreedyPlacer(epsilon=self.epsilon,
                                  count=left if self.count is not None else None,
                                  max_count=left if self.count is None else None)
            placed = greedy.place(rest, rng)
            more = placed.landmark_ids[:placed.stop_count]
        info["uniqueness_picks"] = len(more)
        return _result(problem, (*picks, *more), self.name, info, start)
