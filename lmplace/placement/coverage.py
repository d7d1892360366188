"""Coverage-first placement: the integrator's rule "every place sees at least K landmarks".

:func:`coverage_greedy` is the greedy of set multi-cover (Chvátal's rule for covering with
demands): each place needs ``min_visible`` landmarks; the gain of a candidate is the weighted
demand it meets, ``Σ_x w_x [x needs more and sees the candidate]``; with ``max_gdop`` a place
that has its ``K`` but too poor a geometry gains 1 from a landmark that brings its position
DOP within the limit and the relative DOP drop otherwise. Ties (gains within ``1e-9``) go to
the best ``tie_break`` score (the uniqueness gain, when an engine is given) and then the lowest
site id. It stops when every *coverable* place is covered (one that meets the rule with every
candidate), when no candidate gains, or at ``count`` / ``max_count``. Candidates are scored
without the sensor's angular-separation test (two candidates hide each other only if both are
installed); :func:`place_coverage` then repairs: it continues the greedy with the placed
landmarks as the layout itself sees them, a few rounds.

:func:`coverage_report` says how well a layout meets the rule and why the worst places fail;
:func:`run_coverage_job` is ``lmplace place --objective coverage`` for one map
(docs/reflectors.md).

References
----------
V. Chvátal, "A greedy heuristic for the set-covering problem", Mathematics of Operations
Research 4(3), 1979.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lmplace._io import atomic_write
from lmplace.errors import InputError
from lmplace.uniqueness.coverage import (
    REASONS,
    LandmarkVisibility,
    gdop_from_sums,
    landmark_visibility,
)

__all__ = ["CoverageResult", "CoverageReport", "coverage_greedy", "coverage_report",
           "place_coverage", "run_coverage_job", "write_coverage_csv"]

_TIE = 1e-9
#: Rounds of :func:`_repair` after the greedy (each adds what the layout's own angular
#: separation test took away).
REPAIR_ROUNDS = 3


@dataclass(frozen=True)
class CoverageResult:
    """Picks of :func:`coverage_greedy`.

    Attributes
    ----------
    landmark_ids : tuple of int
        New picks in order.
    existing_ids : tuple of int
        Landmarks kept from before.
    share_trace : ndarray (n + 1,)
        Weighted share of covered places with the existing landmarks and the first ``k`` picks.
    coverable_share : float
        Weighted share of places that every candidate together would cover (the ceiling).
    stop_reason : str
        ``"covered"`` (every coverable place), ``"no gain"``, ``"count"`` or ``"max_count"``.
    """

    landmark_ids: tuple[int, ...]
    existing_ids: tuple[int, ...]
    share_trace: np.ndarray
    coverable_share: float
    stop_reason: str
    info: dict = field(default_factory=dict)

    @property
    def selected_ids(self) -> tuple[int, ...]:
        return (*self.existing_ids, *self.landmark_ids)


def coverage_greedy(vis: LandmarkVisibility, *, min_visible: int = 3,
                    max_gdop: float | None = None, weights=None, existing_ids=(),
                    candidate_ids=None, count: int | None = None, max_count: int | None = None,
                    tie_break: Callable[[np.ndarray, tuple[int, ...]], np.ndarray] | None = None,
                    tie_share: float = 0.0) -> CoverageResult:
    """Greedy multi-cover (module docstring).

    Parameters
    ----------
    vis : LandmarkVisibility
        Visibility of every site that may be used (candidates and existing landmarks).
    min_visible : int
        Landmarks each place must see.
    max_gdop : float, optional
        Largest position DOP a covered place may have.
    weights : ndarray (M,), optional
        Per-state weights (traffic); places weigh the sum of their states'.
    existing_ids : sequence of int
        Installed landmarks (columns of ``vis``), kept and counted.
    candidate_ids : array_like of int, optional
        Sites that may be picked (default: every column that is not an existing landmark).
    count, max_count : int, optional
        Place exactly ``count`` (going on past full coverage by the tie-break) or at most
        ``max_count``.
    tie_break : callable, optional
        ``tie_break(tied_site_ids, picks_so_far) -> scores``; the highest score wins a tie.
    tie_share : float
        Candidates whose gain is within this share of the best gain count as tied (0: equal
        gains only), so the tie-break may trade a little coverage per pick for uniqueness.
    """
    start = time.perf_counter()
    if isinstance(min_visible, bool) or int(min_visible) != min_visible or min_visible < 1:
        raise InputError(f"expected a whole number >= 1, got {min_visible!r}",
                         field="min_visible")
    k = int(min_visible)
    w = vis.place_weights(weights)
    total = float(w.sum())
    if not total > 0:
        raise InputError("every place has weight 0", field="weights")
    existing = tuple(int(s) for s in existing_ids)
    if candidate_ids is None:
        cand = np.setdiff1d(vis.site_ids, np.asarray(existing, dtype=np.int64))
    else:
        cand = np.setdiff1d(np.asarray(candidate_ids, dtype=np.int64),
                            np.asarray(existing, dtype=np.int64))
    cand_cols = vis.columns(cand)
    seen = vis.visible
    u = _units(vis)
    count_ = seen[:, vis.columns(existing)].sum(1).astype(np.int64) if existing else \
        np.zeros(len(w), np.int64)
    sums = vis.direction_sums(vis.columns(existing)) if existing else np.zeros((len(w), 3))

    def ok_of(cnt, sm):
        good = cnt >= k
        if max_gdop is not None:
            good &= gdop_from_sums(sm) <= max_gdop
        return good

    all_cols = np.concatenate([vis.columns(existing), cand_cols]).astype(np.int64)
    coverable = ok_of(seen[:, all_cols].sum(1), vis.direction_sums(all_cols))
    covered = ok_of(count_, sums)
    trace = [float(np.dot(w, covered) / total)]
    picks: list[int] = []
    free = np.ones(len(cand), bool)
    stop = "covered"
    while True:
        if count is not None and len(picks) >= count:
            stop = "count"
            break
        if max_count is not None and len(picks) >= max_count:
            stop = "max_count"
            break
        if not free.any():
            stop = "no gain"
            break
        need = ~covered & coverable
        if not need.any() and count is None:
            stop = "covered"
            break
        gains = _gains(seen, u, cand_cols, free, need, count_, sums, w, k, max_gdop)
        best = gains.max()
        if best <= _TIE:
            if count is None:
                stop = "covered" if not need.any() else "no gain"
                break
            best = 0.0
        tied = np.flatnonzero(free & (gains >= best - max(_TIE, tie_share * best)))
        pick = tied[0]
        if tie_break is not None and len(tied) > 1:
            scores = np.asarray(tie_break(cand[tied], (*existing, *picks)), dtype=np.float64)
            top = np.nanmax(scores) if np.isfinite(scores).any() else np.nan
            if np.isfinite(top):
                pick = tied[np.flatnonzero(scores >= top - 1e-12)[0]]
        col = cand_cols[pick]
        free[pick] = False
        picks.append(int(cand[pick]))
        rows = seen[:, col]
        count_ = count_ + rows
        sums = sums + rows[:, None] * np.column_stack([u[:, col, 0] ** 2,
                                                       u[:, col, 0] * u[:, col, 1],
                                                       u[:, col, 1] ** 2])
        covered = ok_of(count_, sums)
        trace.append(float(np.dot(w, covered) / total))
    return CoverageResult(tuple(picks), existing, np.asarray(trace),
                          float(np.dot(w, coverable) / total), stop,
                          {"seconds": time.perf_counter() - start, "min_visible": k,
                           "max_gdop": max_gdop, "n_candidates": len(cand),
                           "n_places": len(w)})


def _units(vis: LandmarkVisibility) -> np.ndarray:
    d = vis.landmark_xy[None, :, :] - vis.place_xy[:, None, :]
    n = np.hypot(d[..., 0], d[..., 1])
    return d / np.maximum(n, 1e-12)[..., None]


def _gains(seen, u, cand_cols, free, need, count_, sums, w, k, max_gdop) -> np.ndarray:
    """Weighted demand each free candidate meets (module docstring)."""
    gains = np.zeros(len(cand_cols))
    short = need & (count_ < k)
    sub = seen[:, cand_cols]
    gains += (w * short) @ sub
    if max_gdop is not None:
        geo = np.flatnonzero(need & (count_ >= k))
        if len(geo):
            s = sums[geo]
            g0 = gdop_from_sums(s)
            uu = u[geo][:, cand_cols]
            new = s[:, None, :] + np.stack([uu[..., 0] ** 2, uu[..., 0] * uu[..., 1],
                                            uu[..., 1] ** 2], -1)
            g1 = gdop_from_sums(new)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = np.where(np.isfinite(g0[:, None]), (g0[:, None] - g1) / g0[:, None],
                               np.where(np.isfinite(g1), 1.0, 0.0))
            part = np.where(g1 <= max_gdop, 1.0, np.clip(np.nan_to_num(rel), 0.0, 1.0))
            gains += (w[geo, None] * part * sub[geo]).sum(0)
    gains[~free] = -np.inf
    return gains


@dataclass(frozen=True)
class CoverageReport:
    """How a layout meets the coverage rule.

    Attributes
    ----------
    share : float
        Weighted share of places covered (``>= min_visible`` seen, GDOP within ``max_gdop``).
    n_places, n_covered : int
    counts : ndarray (P,)
        Landmarks seen per place.
    gdop : ndarray (P,)
    covered : ndarray (P,) bool
    reasons : ndarray (P, 6) int
        Per place, how many of the layout's landmarks have each reason of :data:`REASONS`.
    coverable : ndarray (P,) bool or None
        Places every candidate together would cover (when candidates were given).
    """

    share: float
    n_places: int
    n_covered: int
    counts: np.ndarray
    gdop: np.ndarray
    covered: np.ndarray
    reasons: np.ndarray
    place_xy: np.ndarray
    min_visible: int
    max_gdop: float | None
    coverable: np.ndarray | None = None

    def worst(self, n: int = 5) -> list[int]:
        """Indices of the ``n`` worst uncovered places: fewest landmarks, then worst GDOP."""
        bad = np.flatnonzero(~self.covered)
        g = np.where(np.isfinite(self.gdop[bad]), self.gdop[bad], 1e300)
        order = np.lexsort((-g, self.counts[bad]))
        return [int(i) for i in bad[order][:n]]

    def why(self, place: int) -> str:
        """One line: what a place sees and why it does not see the rest."""
        r = self.reasons[place]
        parts = [f"{r[c]} {REASONS[c]}" for c in range(1, len(REASONS)) if r[c]]
        g = self.gdop[place]
        x, y = self.place_xy[place]
        extra = "" if self.coverable is None or self.coverable[place] else \
            " (no layout of these candidates covers it)"
        return (f"({x:.2f}, {y:.2f}): sees {self.counts[place]} of {int(r.sum())}"
                + (f", GDOP {g:.2f}" if math.isfinite(g) else ", GDOP inf")
                + (f"; not seen: {', '.join(parts)}" if parts else "") + extra)

    def lines(self, n_worst: int = 5) -> list[str]:
        """The summary printed by ``place`` and ``check``."""
        rule = f">= {self.min_visible} landmarks" + (
            f" with GDOP <= {self.max_gdop:g}" if self.max_gdop is not None else "")
        out = [f"coverage: {100 * self.share:.2f} % of places see {rule} ({self.n_covered} of "
               f"{self.n_places} places)"]
        finite = self.gdop[np.isfinite(self.gdop)]
        if len(finite):
            out.append(f"GDOP: median {np.median(finite):.2f}, 95th percentile "
                       f"{np.percentile(finite, 95):.2f}; {int((~np.isfinite(self.gdop)).sum())}"
                       " places without a fix geometry (fewer than 2 directions)")
        worst = self.worst(n_worst)
        if worst:
            out.append(f"worst places ({len(worst)} of {int((~self.covered).sum())} uncovered):")
            out += ["  " + self.why(i) for i in worst]
        return out


def coverage_report(vis: LandmarkVisibility, landmark_ids, *, min_visible: int = 3,
                    max_gdop: float | None = None, weights=None,
                    coverable: np.ndarray | None = None) -> CoverageReport:
    """How the layout ``landmark_ids`` (columns of ``vis``) meets the rule."""
    cols = vis.columns(landmark_ids)
    reason = vis.reason[:, cols]
    counts = (reason == 0).sum(1)
    g = gdop_from_sums(vis.direction_sums(cols))
    covered = counts >= min_visible
    if max_gdop is not None:
        covered &= g <= max_gdop
    w = vis.place_weights(weights)
    reasons = np.stack([(reason == c).sum(1) for c in range(len(REASONS))], 1)
    return CoverageReport(float(np.dot(w, covered) / w.sum()), len(w), int(covered.sum()),
                          counts, g, covered, reasons, vis.place_xy, int(min_visible), max_gdop,
                          coverable)


def write_coverage_csv(report: CoverageReport, path: Path | str) -> None:
    """One row per place: position, landmarks seen, GDOP, covered, and the not-seen reasons."""
    with atomic_write(Path(path), "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["x", "y", "seen", "gdop", "covered",
                         *[r.replace(" ", "_") for r in REASONS[1:]]])
        for i in range(report.n_places):
            g = report.gdop[i]
            writer.writerow([f"{report.place_xy[i, 0]:.3f}", f"{report.place_xy[i, 1]:.3f}",
                             int(report.counts[i]), f"{g:.4f}" if math.isfinite(g) else "inf",
                             int(report.covered[i]), *[int(v) for v in report.reasons[i, 1:]]])


def place_coverage(map, sensor, *, min_visible: int = 3, max_gdop: float | None = None,
                   n_theta: int = 4, weights=None, existing_ids=(), allowed_site_ids=None,
                   allow_clutter: bool = False, count: int | None = None,
                   max_count: int | None = None, tie_break: str | None = "uniqueness",
                   engine: str = "fast", tie_share: float = 0.0, tie_sensor=None,
                   swap_rounds: int = 0, swap_progress=None, swap_shortlist: int | None = None,
                   swap_pairs: int = 0) -> tuple[Any, CoverageResult, LandmarkVisibility]:
    """Coverage-first placement on a loaded map: ``(problem, result, visibility)``.

    The problem is a :class:`~lmplace.uniqueness.problem.UniquenessProblem` (states, probe
    scans, candidates without clutter unless ``allow_clutter``). With ``tie_break =
    "uniqueness"`` ties go to the candidate that raises average uniqueness most, scored by a
    session of ``engine`` when the sensor's model is the likelihood field (the fast engine),
    otherwise by the lowest site id (what the report says as ``tie_break``).

    ``swap_rounds > 0`` then runs :func:`~lmplace.placement.coverage_swap.swap_search` on the
    layout for at most that many rounds: swaps that keep the covered share and raise the
    average uniqueness of the likelihood-field sensor (``tie_sensor``, or ``sensor`` itself),
    with ``swap_progress(done, total, n_swaps, value)`` after each landmark tried; the result's
    ``info["swaps"]`` is its :class:`~lmplace.placement.coverage_swap.SwapResult`.
    ``swap_shortlist`` is the candidates scored per removed landmark (default
    :data:`~lmplace.placement.coverage_swap.SHORTLIST`; half of them the nearest).
    ``swap_pairs`` is the search's ``pair_near``: when a round of single swaps makes none, pair
    moves with each landmark's ``swap_pairs`` nearest placed ones (0: none; CLI default
    :data:`~lmplace.placement.coverage_swap.PAIR_NEAR`).
    """
    import dataclasses

    from lmplace.placement.mounts import MountOptions, wall_site_mask
    from lmplace.types import Sites
    from lmplace.uniqueness import build_problem

    existing = tuple(int(s) for s in existing_ids)
    allowed = None
    if allowed_site_ids is not None:
        allowed = np.union1d(np.asarray(allowed_site_ids, dtype=np.int64),
                             np.asarray(existing, dtype=np.int64))
    problem = build_problem(map, sensor, n_theta=n_theta, allowed_site_ids=allowed)
    cand = problem.candidates
    if not allow_clutter:
        # a reflector is a small fixed target, not a laser stripe sized for the range: its
        # face needs the reflector's width plus the margin (docs/reflectors.md)
        face = None
        if getattr(sensor, "observes", "beams") == "landmarks":
            mo = MountOptions()
            face = mo.stripe_height_m + mo.wall_margin_m
        keep = wall_site_mask(problem, cand.ids, min_face_m=face)
        problem = dataclasses.replace(problem, candidates=Sites(cand.ids[keep],
                                                                cand.positions[keep]))
    if callable(weights):
        weights = weights(problem.states)
    used = np.union1d(problem.candidates.ids, np.asarray(existing, dtype=np.int64))
    vis = landmark_visibility(problem, used, resolve=False)
    scorer, how = None, "lowest site id"
    if not (math.isfinite(float(tie_share)) and 0.0 <= float(tie_share) < 1.0):
        raise InputError(f"expected a share in [0, 1), got {tie_share!r}", field="tie_share")
    from lmplace.placement.greedy import _check_count

    _check_count(swap_rounds, "swap_rounds", optional=False)
    _check_count(swap_shortlist, "swap_shortlist", minimum=1)
    _check_count(swap_pairs, "swap_pairs", optional=False)
    judge = sensor if tie_sensor is None else tie_sensor
    tie_problem = None
    if judge.gaussian_field() is not None and (tie_break == "uniqueness" or swap_rounds):
        # uniqueness for another sensor than the rule's (a reflector layout scored by the
        # laser's uniqueness): its own problem on the same map and headings
        tie_problem = problem if tie_sensor is None else build_problem(map, tie_sensor,
                                                                        n_theta=n_theta)
    elif swap_rounds:
        raise InputError(f"swaps raise a likelihood-field sensor's uniqueness; sensor "
                         f"{judge.label!r} has none (give tie_sensor, e.g. likelihood-field)",
                         field="tie_sensor")
    if tie_break == "uniqueness" and tie_problem is not None:
        scorer = _uniqueness_tie_break(tie_problem, engine, weights)  # the same states
        how = f"uniqueness ({engine}" + ("" if tie_sensor is None else
                                         f", {tie_sensor.label}") + ")" + (
            f", gains within {100 * tie_share:g} % tied" if tie_share else "")
    options = dict(min_visible=min_visible, max_gdop=max_gdop, weights=weights,
                   candidate_ids=problem.candidates.ids, tie_break=scorer,
                   tie_share=float(tie_share))
    result = coverage_greedy(vis, existing_ids=existing, count=count, max_count=max_count,
                             **options)
    if count is None:
        result = _repair(problem, vis, result, max_count, options)
    result.info["tie_break"] = how
    if swap_rounds:
        eng = scorer.engine if scorer is not None else None
        result = _swap(problem, tie_problem, vis, result, options, int(swap_rounds), engine,
                       eng, swap_progress, swap_shortlist, int(swap_pairs))
    return problem, result, vis


def _swap(problem, tie_problem, vis: LandmarkVisibility, result: CoverageResult, options,
          rounds: int, engine: str, eng, progress,
          shortlist: int | None = None, pairs: int = 0) -> CoverageResult:
    """:func:`~lmplace.placement.coverage_swap.swap_search` on the finished layout."""
    import dataclasses

    from lmplace.placement.coverage_swap import SHORTLIST, LayoutCoverage, swap_search
    from lmplace.uniqueness import make_engine
    from lmplace.uniqueness.objectives import AverageUniqueness

    chosen = result.selected_ids
    if not result.landmark_ids:
        return result
    sensor = problem.sensor
    sep = math.radians(float(getattr(sensor, "min_separation_deg", 0.0))) \
        if hasattr(sensor, "landmark_visibility") else 0.0
    weights = options["weights"]
    cov = LayoutCoverage(vis, vis.columns(chosen), min_visible=options["min_visible"],
                         max_gdop=options["max_gdop"], place_weights=vis.place_weights(weights),
                         min_separation_rad=sep)
    if eng is None:
        eng = make_engine(engine, tie_problem)
    session = eng.session(chosen)
    cand = np.intersect1d(np.asarray(problem.candidates.ids, dtype=np.int64),
                          np.asarray(tie_problem.candidates.ids, dtype=np.int64))
    done = swap_search(cov, session, AverageUniqueness(), result.landmark_ids,
                       candidate_ids=cand, fixed_ids=result.existing_ids, weights=weights,
                       max_rounds=rounds, progress=progress, pair_near=pairs,
                       **shortlist_options(SHORTLIST if shortlist is None else int(shortlist)))
    trace = np.asarray(result.share_trace, dtype=np.float64).copy()
    trace[-1] = done.share_after
    return dataclasses.replace(result, landmark_ids=done.landmark_ids, share_trace=trace,
                               info={**result.info, "swaps": done})


def shortlist_options(size: int) -> dict:
    """``swap_search``'s ``shortlist`` and ``near`` for a shortlist of ``size``: half of it
    (rounded down) the nearest to the removed landmark, as the default 24 / 12."""
    return {"shortlist": int(size), "near": int(size) // 2}


def _repair(problem, vis: LandmarkVisibility, result: CoverageResult, max_count, options,
            rounds: int = REPAIR_ROUNDS) -> CoverageResult:
    """Continue the greedy where the layout's own angular-separation test uncovers places:
    the placed landmarks count as the installed layout sees them (two within the separation
    hide each other), the candidates as before; at most ``rounds`` times."""
    picks = list(result.landmark_ids)
    trace = list(result.share_trace)
    stop = result.stop_reason
    for _ in range(rounds):
        chosen = (*result.existing_ids, *picks)
        if not chosen:
            break
        lay = landmark_visibility(problem, chosen)
        merged = LandmarkVisibility(vis.site_ids, vis.landmark_xy, vis.place_xy,
                                    vis.reason.copy(), vis.state_place, vis.per_state)
        merged.reason[:, vis.columns(chosen)] = lay.reason[:, lay.columns(chosen)]
        left = None if max_count is None else max_count - len(picks)
        if left is not None and left <= 0:
            break
        more = coverage_greedy(merged, existing_ids=chosen, max_count=left, **options)
        trace[-1] = float(more.share_trace[0])  # the share as the layout sees it
        if not more.landmark_ids:
            break
        picks += list(more.landmark_ids)
        trace += list(more.share_trace[1:])
        stop = more.stop_reason
    final = (*result.existing_ids, *picks)
    if final:  # the last value as the installed layout sees it
        lay = landmark_visibility(problem, final)
        cov = _coverable(lay, final, (), options["min_visible"], options["max_gdop"])
        w = lay.place_weights(options["weights"])
        trace[-1] = float(np.dot(w, cov) / w.sum())
    return CoverageResult(tuple(picks), result.existing_ids, np.asarray(trace),
                          result.coverable_share, stop,
                          {**result.info, "repair_picks": len(picks) - len(result.landmark_ids)})


def _uniqueness_tie_break(problem, engine: str, weights):
    """Scores tied candidates by average uniqueness after adding them: one engine session,
    brought up to the current picks, evaluates the tied candidates only (``values_of`` when
    the session has it), each value cached for the picks it was computed with."""
    from lmplace.uniqueness import make_engine
    from lmplace.uniqueness.objectives import AverageUniqueness

    eng = make_engine(engine, problem)
    state: dict[str, Any] = {"session": None, "ids": (), "cache": {}, "evaluated": 0}
    avg = AverageUniqueness()
    cand_ids = np.asarray(problem.candidates.ids, dtype=np.int64)

    def score(tied: np.ndarray, picks: tuple[int, ...]) -> np.ndarray:
        picks = tuple(int(s) for s in picks)
        session = state["session"]
        if session is None or picks[:len(state["ids"])] != state["ids"]:
            session = eng.session(picks)
        else:
            for s in picks[len(state["ids"]):]:
                session.add(int(s))
        if picks != state["ids"]:
            state["cache"] = {}
        state["session"], state["ids"] = session, picks
        cache = state["cache"]
        todo = np.array([int(s) for s in tied if int(s) not in cache], dtype=np.int64)
        if len(todo):
            values_of = getattr(session, "values_of", None)
            if values_of is not None:
                vals = np.asarray(values_of(todo, avg, weights), dtype=np.float64)
            else:  # an engine without it scores every candidate
                every = np.asarray(session.candidate_values(avg, weights), dtype=np.float64)
                pos = np.minimum(np.searchsorted(cand_ids, todo), len(every) - 1)
                vals = np.where(cand_ids[pos] == todo, every[pos], np.nan)
            cache.update(zip(todo.tolist(), vals.tolist(), strict=True))
            state["evaluated"] += len(todo)
        return np.array([cache[int(s)] for s in tied], dtype=np.float64)

    score.state = state
    score.engine = eng
    return score


def run_coverage_job(map_path, out, *, sensor: str = "reflector",
                     sensor_options: dict | None = None, map_kind: str | None = None,
                     resolution_m: float = 0.5, n_theta: int = 4, min_visible: int = 3,
                     max_gdop: float | None = None, traffic: str | None = None,
                     map_transform: str | None = None, traffic_kernel_m: float = 0.5,
                     existing: str | None = None, mask_forbidden: str | None = None,
                     mask_mountable: str | None = None, allow_clutter: bool = False,
                     count: int | None = None, max_count: int | None = None,
                     engine: str = "fast", mounting: dict | None = None,
                     placer: str = "coverage-greedy", tie_share: float = 0.0,
                     tie_sensor: str | None = None, swap_rounds: int = 0,
                     swap_progress=None, swap_shortlist: int | None = None,
                     swap_pairs: int = 0) -> tuple[CoverageResult, CoverageReport]:
    """``lmplace place MAP --objective coverage``: place, then write ``landmarks.yaml``/``.csv``
    (reflector points and normals as mounts), ``coverage.csv`` and ``coverage.png``."""
    from lmplace.maps import load_map
    from lmplace.placement.landmarks import read_landmarks
    from lmplace.placement.masks import allowed_sites, read_mask
    from lmplace.registry import get_registry

    out = Path(out)
    map_ = load_map(map_path, kind=map_kind, working_resolution_m=resolution_m)
    sensor_obj = get_registry().create("sensor", sensor, **(sensor_options or {}))
    allowed = None
    if mask_forbidden or mask_mountable:
        allowed = allowed_sites(map_, forbidden=read_mask(mask_forbidden, map_)
                                if mask_forbidden else None,
                                mountable=read_mask(mask_mountable, map_)
                                if mask_mountable else None)
    existing_ids = tuple(int(i) for i in read_landmarks(existing, map_)) if existing else ()
    weights = None
    if traffic is not None:
        from lmplace.maps.carmen import MapTransform
        from lmplace.placement.traffic import traffic_weights

        weights = traffic_weights(traffic, kernel_m=traffic_kernel_m, map_transform=(
            MapTransform.parse(map_transform) if map_transform else None))
    start = time.perf_counter()
    problem, result, vis = place_coverage(
        map_, sensor_obj, min_visible=min_visible, max_gdop=max_gdop, n_theta=n_theta,
        weights=weights, existing_ids=existing_ids, allowed_site_ids=allowed,
        allow_clutter=allow_clutter, count=count, max_count=max_count, engine=engine,
        tie_share=tie_share, tie_sensor=None if tie_sensor is None else
        get_registry().create("sensor", tie_sensor), swap_rounds=swap_rounds,
        swap_progress=swap_progress, swap_shortlist=swap_shortlist, swap_pairs=swap_pairs)
    seconds = time.perf_counter() - start
    state_w = weights(problem.states) if callable(weights) else weights
    coverable = _coverable(vis, problem.candidates.ids, existing_ids, min_visible, max_gdop)
    # the layout as installed: with the angular-separation test among its own landmarks
    layout_vis = landmark_visibility(problem, result.selected_ids) if result.selected_ids \
        else vis
    report = coverage_report(layout_vis, result.selected_ids, min_visible=min_visible,
                             max_gdop=max_gdop, weights=state_w, coverable=coverable)
    write_coverage_layout(problem, result, vis, out, map_path=map_path,
                          resolution_m=resolution_m, placer=placer, report=report,
                          mounting=mounting, traffic=traffic, seconds=seconds)
    return result, report


def _coverable(vis, cand_ids, existing_ids, k, max_gdop) -> np.ndarray:
    cols = vis.columns(np.union1d(np.asarray(cand_ids, dtype=np.int64),
                                  np.asarray(existing_ids, dtype=np.int64)))
    ok = vis.visible[:, cols].sum(1) >= k
    if max_gdop is not None:
        ok &= gdop_from_sums(vis.direction_sums(cols)) <= max_gdop
    return ok


def reflector_mounts(problem, vis: LandmarkVisibility, site_ids: Sequence[int],
                     mounting: dict | None = None):
    """Mount points of landmarks: the reflector's point and normal for a landmark sensor, the
    wall analysis of :func:`lmplace.placement.mounts.mount_points` otherwise."""
    from lmplace.placement.mounts import MountOptions, MountPoint, mount_points

    options = MountOptions(**(mounting or {}))
    sensor = problem.sensor
    if not hasattr(sensor, "reflectors"):
        return mount_points(problem, site_ids, options, strict=False)
    refl = sensor.reflectors(problem.map, site_ids)
    cols = vis.columns(site_ids)
    out = []
    for i, s in enumerate(site_ids):
        seen = vis.visible[:, cols[i]]
        d = np.hypot(*(vis.place_xy[seen] - refl.xy[i]).T) if seen.any() else np.zeros(0)
        out.append(MountPoint(int(s), float(refl.xy[i, 0]), float(refl.xy[i, 1]),
                              float(refl.normals[i, 0]), float(refl.normals[i, 1]),
                              # a reflector as wide as it is high (a layout file needs a width)
                              options.height_m, options.stripe_height_m,
                              options.stripe_height_m, int(seen.sum()),
                              float(d.min()) if len(d) else math.nan,
                              float(d.max()) if len(d) else math.nan, 0))
    return out


def write_coverage_layout(problem, result: CoverageResult, vis: LandmarkVisibility, out, *,
                          map_path, resolution_m: float, placer: str, report: CoverageReport,
                          mounting: dict | None = None, traffic: str | None = None,
                          seconds: float = math.nan) -> None:
    """``landmarks.yaml``/``.csv``, ``coverage.csv``, ``coverage_trace.csv``, ``coverage.png``."""
    from lmplace.placement.landmarks import layout_records, write_landmarks

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ids = result.selected_ids
    mounts = reflector_mounts(problem, vis, ids, mounting)
    pos = _site_xy(problem, ids)  # the site's centre, as every layout; the face is the mount
    gains = np.diff(result.share_trace)
    records = layout_records(result.landmark_ids, pos, existing_ids=result.existing_ids,
                             gains=gains, mounts=mounts)
    write_landmarks(records, out, meta={
        "map": str(map_path), "working_resolution_m": resolution_m, "placer": placer,
        "objective": "coverage", "sensor": problem.sensor.label,
        "min_visible": report.min_visible,
        **({"max_gdop": report.max_gdop} if report.max_gdop is not None else {}),
        **({"traffic": str(traffic)} if traffic is not None else {}),
        "objective_before": float(result.share_trace[0]),
        "objective_after": float(result.share_trace[-1]),
        "coverable_share": result.coverable_share, "stop": result.stop_reason,
        "tie_break": result.info.get("tie_break", ""), "seconds": round(seconds, 3),
        **_swap_meta(result.info.get("swaps"))})
    write_coverage_csv(report, out / "coverage.csv")
    with atomic_write(out / "coverage_trace.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["landmarks", "site_id", "share"])
        writer.writerow([len(result.existing_ids), "", f"{result.share_trace[0]:.6f}"])
        for k, s in enumerate(result.landmark_ids):
            writer.writerow([len(result.existing_ids) + k + 1, s,
                             f"{result.share_trace[k + 1]:.6f}"])
    swaps = result.info.get("swaps")
    if swaps is not None:
        with atomic_write(out / "swaps.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["swap", "removed_site_id", "added_site_id", "uniqueness_avg"])
            writer.writerow([0, "", "", f"{swaps.value_before:.6f}"])
            for k, (r, c, v) in enumerate(swaps.swaps, 1):
                writer.writerow([k, r, c, f"{v:.6f}"])
    face = np.array([[m.x_m, m.y_m] if m is not None else pos[k] for k, m in
                     enumerate(mounts)]).reshape(-1, 2) if mounts is not None else pos
    coverage_figure(problem, report, face, mounts, out / "coverage.png")


def _swap_meta(swaps) -> dict:
    """The ``landmarks.yaml`` keys of a swap search (none without one)."""
    if swaps is None:
        return {}
    return {"swaps": len(swaps.swaps), "swap_rounds": swaps.rounds,
            "swap_stop": swaps.stop_reason,
            "swap_pair_moves": len(swaps.info.get("pair_moves", ())),
            "uniqueness_before_swaps": round(swaps.value_before, 6),
            "uniqueness_after_swaps": round(swaps.value_after, 6)}


def _site_xy(problem, ids) -> np.ndarray:
    sites = problem.map.candidates()
    lookup = dict(zip(np.asarray(sites.ids).tolist(), np.asarray(sites.positions), strict=True))
    return np.array([lookup[int(i)] for i in ids]).reshape(-1, 2)


def coverage_figure(problem, report: CoverageReport, landmark_xy, mounts, path) -> None:
    """The map, every place coloured by the landmarks it sees (red: fewer than the rule), the
    landmarks and their normals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lmplace._io import save_figure

    fig, ax = plt.subplots(figsize=(7, 6))
    m = problem.map
    grid = getattr(m, "grid", None)
    if grid is not None:
        b = grid.raster.bounds()
        ax.imshow(np.where(grid.occupied, 0.0, np.where(grid.free, 1.0, 0.7)), cmap="gray",
                  origin="lower", extent=(b[0], b[2], b[1], b[3]), vmin=0, vmax=1)
    k = report.min_visible
    sc = ax.scatter(report.place_xy[:, 0], report.place_xy[:, 1],
                    c=np.minimum(report.counts, 2 * k), cmap="viridis", s=6, vmin=0, vmax=2 * k)
    bad = ~report.covered
    ax.scatter(report.place_xy[bad, 0], report.place_xy[bad, 1], s=10, facecolors="none",
               edgecolors="red", linewidths=0.6, label="not covered")
    xy = np.asarray(landmark_xy).reshape(-1, 2)
    ax.scatter(xy[:, 0], xy[:, 1], marker="^", c="orange", s=18, edgecolors="k",
               linewidths=0.4, label="landmarks")
    if mounts is not None and all(mm is not None for mm in mounts) and len(mounts):
        n = np.array([[mm.normal_x, mm.normal_y] for mm in mounts])
        ax.quiver(xy[:, 0], xy[:, 1], n[:, 0], n[:, 1], color="orange", scale=40, width=0.003)
    fig.colorbar(sc, ax=ax, label=f"landmarks seen (capped at {2 * k})")
    ax.set_title(f"coverage {100 * report.share:.1f} % (>= {k} seen), {len(xy)} landmarks")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    save_figure(fig, Path(path), dpi=120)
    plt.close(fig)
