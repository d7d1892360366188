"""Swaps after coverage: trade placed landmarks for candidates that keep the coverage rule and
raise a uniqueness average (docs/reflectors.md, "Swaps after coverage").

The coverage greedy (:mod:`lmplace.placement.coverage`) pins its landmarks to the walls that
close every place's view; a laser's uniqueness wants others. :func:`swap_search` is a local
search on the finished layout: for each placed landmark ``r`` in a fixed order it takes ``r``
away, scores a shortlist of candidates ``c`` by the uniqueness average of the layout with
``c`` instead of ``r`` (one incremental engine session: ``remove``, ``values_of``, ``add``),
and makes the best swap whose gain exceeds ``epsilon`` and whose layout still meets the
coverage *target*; otherwise ``r`` goes back. A round is one pass over the layout; the search
stops after a round without a swap or after ``max_rounds``.

The coverage target is the weighted share of covered places the layout had before the search
(unweighted: the same number of places seeing ``>= K`` landmarks; single places may change
hands). Coverage is judged on the installed layout itself, as the report does: the sensor's
angular-separation test among the placed landmarks (:class:`LayoutCoverage`, equal to
:func:`~lmplace.uniqueness.coverage.landmark_visibility` with ``resolve=True``) and the GDOP
limit.

Shortlist (what keeps a round affordable; the accept test is exact): a candidate can only
cover places it sees, so when removing ``r`` uncovers more than the target's slack, only the
candidates seeing enough of the places one landmark short can restore it; of those (or of
every candidate when ``r`` is slack) at most ``shortlist`` are scored exactly: the
``near`` nearest to ``r`` (where ``r``'s own uniqueness contribution was) and the best by
their gain when added to the layout at the start of the round.

Pair moves (``pair_near > 0``): single swaps stop at a local optimum where every landmark is
either pinned by the rule (no candidate alone restores the places it closes) or already
placed well. When a round makes no single swap, the round goes on with pair moves: each
placed landmark ``r1`` in order with each of its ``pair_near`` nearest placed ones ``r2``
(distance, then id; each unordered pair once a round) comes out of the session; the
candidates ``c1`` of a shortlist are scored by the average with ``c1`` added (any ``c1``: it
may uncover places), and in that order the first ``pair_tries`` of them from which some
candidate can restore the target (a landmark adds at most one to a place's count, so only
places one short count) are examined: with ``c1`` added, the shortlist of the restoring
candidates ``c2`` is scored and the best whose layout meets the target and raises the average
by more than ``epsilon`` is that ``c1``'s move. The best move over the examined ``c1`` is made
(``r1 -> c1`` and ``r2 -> c2``: the first may uncover places, the second covers them again;
only the pair is judged), otherwise ``r1`` and ``r2`` go back. After a round with a pair move
the next round starts with single swaps again. Values come from the same session (``add``,
``remove``, ``values_of``): they equal a fresh engine's evaluation of the layout.

References
----------
S. Lin, B. W. Kernighan, "An effective heuristic algorithm for the traveling-salesman
problem", Operations Research 21(2), 1973 (interchange local search).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lmplace.uniqueness.coverage import LandmarkVisibility, gdop_from_sums

__all__ = ["LayoutCoverage", "SwapResult", "swap_search", "SWAP_ROUNDS", "SWAP_EPSILON",
           "PAIR_NEAR", "PAIR_TRIES", "PAIR_SHORTLIST"]

#: Default cap on rounds (passes over the layout) of :func:`swap_search`.
SWAP_ROUNDS = 2
#: A swap must raise the uniqueness average by more than this.
SWAP_EPSILON = 1e-5
#: Candidates scored exactly per removed landmark (all of them when fewer are feasible).
SHORTLIST = 24
#: Of the shortlist, the candidates nearest to the removed landmark.
NEAR = 12
#: Pair moves: partners of a placed landmark (its nearest placed ones) the CLI tries.
PAIR_NEAR = 4
#: Pair moves: first additions examined per pair (by the average after adding them).
PAIR_TRIES = 3
#: Pair moves: candidates scored exactly per addition (half of them the nearest).
PAIR_SHORTLIST = 12
_TOL = 1e-9
_TIE = 1e-12


class LayoutCoverage:
    """Coverage of a layout as installed: per place, the landmarks it sees after the
    angular-separation test among the layout's own landmarks, and whether it meets the rule.

    Parameters
    ----------
    vis : LandmarkVisibility
        Visibility of every column without the separation test (``resolve=False``).
    columns : sequence of int
        The layout's columns of ``vis``.
    min_visible : int
    max_gdop : float, optional
    place_weights : ndarray (P,)
    min_separation_rad : float
        The sensor's resolving power (0: no test, e.g. the laser's landmark beams).
    """

    def __init__(self, vis: LandmarkVisibility, columns: Sequence[int], *, min_visible: int,
                 max_gdop: float | None, place_weights: np.ndarray,
                 min_separation_rad: float = 0.0):
        self.vis, self.k, self.max_gdop = vis, int(min_visible), max_gdop
        self.w = np.asarray(place_weights, dtype=np.float64)
        if len(self.w) != len(vis.place_xy):
            raise ValueError(f"expected {len(vis.place_xy)} place weights, got {len(self.w)}")
        self.sep = float(min_separation_rad)
        if not (math.isfinite(self.sep) and 0.0 <= self.sep < math.pi):
            raise ValueError(f"min_separation_rad must be in [0, pi), got {self.sep!r}")
        d = vis.landmark_xy[None, :, :] - vis.place_xy[:, None, :]
        n = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-12)
        self._ux, self._uy = d[..., 0] / n, d[..., 1] / n
        self._bearing = np.arctan2(d[..., 1], d[..., 0])
        self._seen = vis.visible
        self.columns = np.asarray(sorted(int(c) for c in columns), dtype=np.int64)
        rows = np.arange(len(self.w))
        self.covered, self.counts = self.evaluate(rows, self.columns)

    @property
    def covered_weight(self) -> float:
        return float(np.dot(self.w, self.covered))

    @property
    def share(self) -> float:
        return self.covered_weight / float(self.w.sum())

    def evaluate(self, rows: np.ndarray, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(covered, counts)`` of places ``rows`` with the layout ``columns``."""
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(columns, dtype=np.int64)
        seen = self._seen[np.ix_(rows, cols)]
        if self.sep > 0 and len(cols) > 1:
            seen = seen & ~self._unresolved(rows, cols, seen)
        counts = seen.sum(1)
        ok = counts >= self.k
        if self.max_gdop is not None and len(cols):
            ux, uy = self._ux[np.ix_(rows, cols)], self._uy[np.ix_(rows, cols)]
            sums = np.stack([np.sum(seen * ux * ux, 1), np.sum(seen * ux * uy, 1),
                             np.sum(seen * uy * uy, 1)], 1)
            ok &= gdop_from_sums(sums) <= self.max_gdop
        elif self.max_gdop is not None:
            ok &= False
        return ok, counts

    def _unresolved(self, rows, cols, seen) -> np.ndarray:
        """Seen landmarks closer than the separation in bearing to another seen one (circular,
        as the sensor's test)."""
        b = np.where(seen, self._bearing[np.ix_(rows, cols)], np.inf)
        order = np.argsort(b, axis=1, kind="stable")
        bs = np.take_along_axis(b, order, 1)
        n = seen.sum(1)
        c = len(cols)
        j = np.arange(c)[None, :]
        valid = j < n[:, None]
        nxt = np.where(j + 1 < n[:, None], np.roll(bs, -1, axis=1),
                       bs[:, :1] + 2 * np.pi)
        with np.errstate(invalid="ignore"):  # inf - inf past the seen ones
            gap = np.where(valid, nxt - bs, np.inf)
        close = gap < self.sep
        last = np.take_along_axis(close, np.maximum(n - 1, 0)[:, None], 1)
        prev = np.where(j == 0, last, np.roll(close, 1, axis=1))
        bad_sorted = valid & (close | prev) & (n[:, None] > 1)
        bad = np.zeros_like(bad_sorted)
        np.put_along_axis(bad, order, bad_sorted, 1)
        return bad

    def without(self, col: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, covered, counts, columns)`` of the places seeing column ``col`` (the only
        ones it changes) with the layout less ``col``."""
        cols = self.columns[self.columns != col]
        rows = np.flatnonzero(self._seen[:, col])
        cov, cnt = self.evaluate(rows, cols)
        return rows, cov, cnt, cols

    def swapped(self, out_col: int, in_col: int) -> tuple[float, np.ndarray, np.ndarray,
                                                          np.ndarray]:
        """``(covered_weight, rows, covered, counts)`` of the layout with ``in_col`` instead of
        ``out_col`` (``rows``: the places either one is seen from)."""
        cols = np.sort(np.append(self.columns[self.columns != out_col], in_col))
        rows = np.flatnonzero(self._seen[:, out_col] | self._seen[:, in_col])
        cov, cnt = self.evaluate(rows, cols)
        weight = self.covered_weight - float(np.dot(self.w[rows], self.covered[rows])) + \
            float(np.dot(self.w[rows], cov))
        return weight, rows, cov, cnt

    def apply(self, out_col: int, in_col: int, rows, covered, counts) -> None:
        """Make the swap of :meth:`swapped`."""
        self.apply_many((out_col,), (in_col,), rows, covered, counts)

    def replaced(self, out_cols: Sequence[int], in_cols: Sequence[int]
                 ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`swapped` for several at once: ``(covered_weight, rows, covered, counts)`` of
        the layout with ``in_cols`` instead of ``out_cols`` (``rows``: the places any of them
        is seen from)."""
        out_cols = np.asarray(out_cols, dtype=np.int64)
        in_cols = np.asarray(in_cols, dtype=np.int64)
        cols = np.sort(np.append(self.columns[~np.isin(self.columns, out_cols)], in_cols))
        rows = np.flatnonzero(self._seen[:, np.append(out_cols, in_cols)].any(1))
        cov, cnt = self.evaluate(rows, cols)
        weight = self.covered_weight - float(np.dot(self.w[rows], self.covered[rows])) + \
            float(np.dot(self.w[rows], cov))
        return weight, rows, cov, cnt

    def apply_many(self, out_cols: Sequence[int], in_cols: Sequence[int], rows, covered,
                   counts) -> None:
        """Make the change of :meth:`replaced`."""
        keep = self.columns[~np.isin(self.columns, np.asarray(out_cols, dtype=np.int64))]
        self.columns = np.sort(np.append(keep, np.asarray(in_cols, dtype=np.int64)))
        self.covered = self.covered.copy()
        self.counts = self.counts.copy()
        self.covered[rows], self.counts[rows] = covered, counts


@dataclass(frozen=True)
class SwapResult:
    """What :func:`swap_search` did.

    Attributes
    ----------
    landmark_ids : tuple of int
        The layout after the swaps, in the input's order (a swapped-in candidate takes its
        removed landmark's place).
    swaps : tuple of (int, int, float)
        ``(removed, added, uniqueness average after)`` in order.
    value_before, value_after : float
        Uniqueness average before and after.
    share_before, share_after : float
        Weighted coverage share before and after (``share_after >= share_before``).
    rounds : int
        Rounds run.
    stop_reason : str
        ``"no swap"`` (a round without one) or ``"rounds"`` (the cap).
    """

    landmark_ids: tuple[int, ...]
    swaps: tuple[tuple[int, int, float], ...]
    value_before: float
    value_after: float
    share_before: float
    share_after: float
    rounds: int
    stop_reason: str
    info: dict = field(default_factory=dict)


def swap_search(coverage: LayoutCoverage, session, objective, landmark_ids: Sequence[int], *,
                candidate_ids, fixed_ids: Sequence[int] = (), weights=None,
                max_rounds: int = SWAP_ROUNDS, epsilon: float = SWAP_EPSILON,
                shortlist: int = SHORTLIST, near: int = NEAR,
                progress: Callable[[int, int], None] | None = None, pair_near: int = 0,
                pair_tries: int = PAIR_TRIES, pair_shortlist: int | None = PAIR_SHORTLIST
                ) -> SwapResult:
    """Swap local search (module docstring).

    Parameters
    ----------
    coverage : LayoutCoverage
        The rule on the layout ``landmark_ids`` (its columns are the layout's); changed in place.
    session : Session
        An incremental uniqueness session at ``landmark_ids`` (``add``, ``remove``,
        ``values_of``, ``u_n``; :class:`~lmplace.uniqueness.fast.FastSession`); changed in place.
    objective : Objective
        The uniqueness objective (``avg``).
    landmark_ids : sequence of int
        The layout (site ids; columns of ``coverage.vis``).
    candidate_ids : array_like of int
        Sites that may be swapped in (candidates of both the rule and the session).
    fixed_ids : sequence of int
        Landmarks never swapped out (installed ones).
    weights : ndarray (M,), optional
        State weights of the objective.
    max_rounds : int
        Most passes over the layout (0: none).
    epsilon : float
        Smallest gain of the average a swap must make.
    shortlist, near : int
        Candidates scored per removed landmark, of them the nearest to it (module docstring).
    progress : callable, optional
        ``progress(done, total, n_swaps, value)`` after each landmark of a round (landmarks
        tried of the round, swaps so far, the average now).
    pair_near : int
        Pair moves (module docstring): when a round of single swaps makes none, the same
        round tries each placed landmark with each of its ``pair_near`` nearest placed ones
        (0: no pair moves, the single-swap search alone).
    pair_tries : int
        Pair moves: first additions examined per pair.
    pair_shortlist : int, optional
        Pair moves: candidates scored per addition, half of them the nearest to the removed
        pair (None: ``shortlist`` and ``near``).
    """
    start = time.perf_counter()
    if isinstance(max_rounds, bool) or int(max_rounds) != max_rounds or max_rounds < 0:
        raise ValueError(f"max_rounds must be a whole number >= 0, got {max_rounds!r}")
    if not (math.isfinite(epsilon) and epsilon >= 0):
        raise ValueError(f"epsilon must be a number >= 0, got {epsilon!r}")
    if shortlist < 1 or not 0 <= near <= shortlist:
        raise ValueError(f"expected shortlist >= 1 and 0 <= near <= shortlist, got "
                         f"{shortlist}, {near}")
    for name, v, low in (("pair_near", pair_near, 0), ("pair_tries", pair_tries, 1),
                         ("pair_shortlist", 1 if pair_shortlist is None else pair_shortlist,
                          1)):
        if isinstance(v, bool) or int(v) != v or v < low:
            raise ValueError(f"{name} must be a whole number >= {low}, got {v!r}")
    vis = coverage.vis
    layout = [int(s) for s in landmark_ids]
    fixed = {int(s) for s in fixed_ids}
    cand = np.setdiff1d(np.asarray(candidate_ids, dtype=np.int64),
                        np.asarray(sorted(fixed), dtype=np.int64))
    cand = cand[np.isin(cand, vis.site_ids)]
    cand_cols = vis.columns(cand)
    seen = vis.visible
    k = coverage.k
    target = coverage.covered_weight - _TOL * max(1.0, float(coverage.w.sum()))
    share_before = coverage.share
    value = float(objective(session.u_n, weights))
    value_before = value
    swaps: list[tuple[int, int, float]] = []
    rounds, stop, scored = 0, "no swap", 0
    pair_moves: list[int] = []  # indices into swaps of the first swap of each pair move
    cpu0, first_pairs_cpu = time.process_time(), None
    while rounds < max_rounds:
        rounds += 1
        gain0 = _add_gains(session, objective, weights, cand) - value
        order = [s for s in layout if s not in fixed]
        changed = False
        for done, r in enumerate(order, 1):
            r_col = int(vis.columns([r])[0])
            rows, cov_rm, cnt_rm, _ = coverage.without(r_col)
            weight_rm = coverage.covered_weight - float(np.dot(coverage.w[rows],
                                                               coverage.covered[rows])) + \
                float(np.dot(coverage.w[rows], cov_rm))
            free = ~np.isin(cand, np.asarray(layout, dtype=np.int64))
            need = target - weight_rm
            if need > 0:
                # only places one short (or short of geometry) can a single landmark cover
                short = ~coverage.covered  # a new array
                short[rows] = ~cov_rm
                counts = coverage.counts.copy()
                counts[rows] = cnt_rm
                short &= counts >= k - 1
                reach = (coverage.w * short) @ seen[:, cand_cols]
                free &= reach >= need - _TOL
            pool = np.flatnonzero(free)
            if len(pool) == 0:
                _progress(progress, done, len(order), len(swaps), value)
                continue
            session.remove(r)
            accepted = None
            best = session.best_candidate(objective, weights) if need <= 0 else (None, -np.inf)
            scored += need <= 0
            if need <= 0 and (best[0] == r or not best[1] > value + epsilon):
                pool = pool[:0]  # no candidate beats putting r back
            elif best[0] is not None:
                hit = np.flatnonzero(cand[pool] == best[0])
                if len(hit):  # the session's best, if the rule allows it
                    accepted = _allowed(coverage, r_col, pool[hit], cand, cand_cols, target)
                    pool = np.delete(pool, hit)
            if accepted is None and len(pool):
                pick = _shortlist(pool, vis, cand_cols, r_col, gain0, shortlist, near)
                vals = np.asarray(session.values_of(cand[pick], objective, weights),
                                  dtype=float)
                scored += len(pick)
                ok = np.isfinite(vals) & (vals > value + epsilon)
                accepted = _allowed(coverage, r_col, pick[pick_order(vals, cand[pick], ok)],
                                    cand, cand_cols, target)
            if accepted is None:
                session.add(r)
                value = float(objective(session.u_n, weights))
            else:
                c, c_col, srows, scov, scnt = accepted
                session.add(c)
                coverage.apply(r_col, c_col, srows, scov, scnt)
                layout[layout.index(r)] = c
                value = float(objective(session.u_n, weights))
                swaps.append((r, c, value))
                changed = True
            _progress(progress, done, len(order), len(swaps), value)
        if not changed and pair_near:
            if first_pairs_cpu is None:  # the single swaps' local optimum (docs: CPU cost)
                first_pairs_cpu = time.process_time() - cpu0
            size, half = (shortlist, near) if pair_shortlist is None else \
                (int(pair_shortlist), int(pair_shortlist) // 2)
            pairs = _PairRound(coverage, session, objective, weights, cand, cand_cols, fixed,
                               target, epsilon, size, half, int(pair_tries), gain0)
            changed, value = pairs.run(layout, value, int(pair_near), swaps, pair_moves,
                                       progress)
            scored += pairs.scored
        if not changed:
            stop = "no swap"
            break
        stop = "rounds"
    if rounds == 0:
        stop = "rounds"
    return SwapResult(tuple(layout), tuple(swaps), value_before, value, share_before,
                      coverage.share, rounds, stop,
                      {"seconds": time.perf_counter() - start, "scored": scored,
                       "epsilon": epsilon, "max_rounds": int(max_rounds),
                       "pair_near": int(pair_near), "pair_moves": tuple(pair_moves),
                       "cpu_seconds": time.process_time() - cpu0,
                       "cpu_seconds_to_first_pairs": first_pairs_cpu})


class _PairRound:
    """One pass of pair moves over the layout (module docstring, "Pair moves")."""

    def __init__(self, coverage: LayoutCoverage, session, objective, weights, cand, cand_cols,
                 fixed, target, epsilon, shortlist, near, tries, gain0):
        self.cov, self.session, self.objective, self.weights = coverage, session, objective, \
            weights
        self.cand, self.cand_cols, self.fixed, self.target = cand, cand_cols, fixed, target
        self.epsilon, self.shortlist, self.near, self.tries = epsilon, shortlist, near, tries
        self.gain0, self.seen, self.scored = gain0, coverage.vis.visible, 0

    def run(self, layout: list[int], value: float, pair_near: int, swaps: list,
            pair_moves: list, progress) -> tuple[bool, float]:
        """Try each placed landmark in order with its ``pair_near`` nearest placed ones (each
        unordered pair once); make the first move that gains, then go on with the next
        landmark. ``(changed, value)``; ``layout``, ``swaps`` and ``pair_moves`` in place."""
        vis = self.cov.vis
        order = [s for s in layout if s not in self.fixed]
        tried: set[tuple[int, int]] = set()
        changed = False
        for done, r1 in enumerate(order, 1):
            movable = np.asarray([s for s in layout if s not in self.fixed and s != r1],
                                 dtype=np.int64)
            if r1 in layout and len(movable):
                d = np.hypot(*(vis.landmark_xy[vis.columns(movable)] -
                               vis.landmark_xy[int(vis.columns([r1])[0])]).T)
                for r2 in movable[np.lexsort((movable, d))][:pair_near].tolist():
                    key = (min(r1, r2), max(r1, r2))
                    if key in tried:
                        continue
                    tried.add(key)
                    move = self.move(layout, r1, r2, value)
                    if move is not None:
                        c1, c2, value = move
                        layout[layout.index(r1)] = c1
                        layout[layout.index(r2)] = c2
                        pair_moves.append(len(swaps))
                        swaps += [(r1, c1, value), (r2, c2, value)]
                        changed = True
                        break
            _progress(progress, done, len(order), len(swaps), value)
        return changed, value

    def move(self, layout: list[int], r1: int, r2: int, value: float):
        """The pair move for ``(r1, r2)``: ``(c1, c2, value after)`` made (session and
        coverage changed), or None (both unchanged up to the session's rounding)."""
        cov, session, cand, cand_cols = self.cov, self.session, self.cand, self.cand_cols
        vis = cov.vis
        out = tuple(int(c) for c in vis.columns([r1, r2]))
        pool = np.flatnonzero(~np.isin(cand, np.asarray(layout, dtype=np.int64)))
        if len(pool) < 2:
            return None
        session.remove(r1)
        session.remove(r2)
        pick = _shortlist(pool, vis, cand_cols, out, self.gain0, self.shortlist, self.near)
        vals = np.asarray(session.values_of(cand[pick], self.objective, self.weights),
                          dtype=float)
        self.scored += len(pick)
        best, examined = None, 0
        for i in pick[pick_order(vals, cand[pick], np.isfinite(vals))]:
            if examined >= self.tries:
                break
            pool2 = self._restoring(out, int(cand_cols[i]), pool[pool != i])
            if not len(pool2):
                continue
            examined += 1
            found = self._second(out, int(i), pool2, value)
            if found is not None and (best is None or found[0] > best[0] + _TIE):
                best = found
        if best is None:
            session.add(r1)
            session.add(r2)
            return None
        v, i, j, rows, cvd, cnt = best
        session.add(int(cand[i]))
        session.add(int(cand[j]))
        cov.apply_many(out, (int(cand_cols[i]), int(cand_cols[j])), rows, cvd, cnt)
        return int(cand[i]), int(cand[j]), float(self.objective(session.u_n, self.weights))

    def _restoring(self, out: tuple[int, ...], c1_col: int, pool2: np.ndarray) -> np.ndarray:
        """Of ``pool2``, the candidates that can bring the layout less ``out`` plus ``c1_col``
        back to the target: all when it meets it, else those seeing enough weight of places
        one landmark short (a landmark adds at most one to a place's count)."""
        cov = self.cov
        weight, rows, cvd, cnt = cov.replaced(out, (c1_col,))
        need = self.target - weight
        if need <= 0:
            return pool2
        short = ~cov.covered
        short[rows] = ~cvd
        counts = cov.counts.copy()
        counts[rows] = cnt
        short &= counts >= cov.k - 1
        reach = (cov.w * short) @ self.seen[:, self.cand_cols[pool2]]
        return pool2[reach >= need - _TOL]

    def _second(self, out, i: int, pool2: np.ndarray, value: float):
        """With candidate index ``i`` added: the best second addition of ``pool2`` (shortlist,
        by value) that raises ``value`` by more than epsilon and meets the target, as
        ``(value, i, j, rows, covered, counts)``, or None."""
        session, cand, cand_cols = self.session, self.cand, self.cand_cols
        session.add(int(cand[i]))
        pick = _shortlist(pool2, self.cov.vis, cand_cols, out, self.gain0, self.shortlist,
                          self.near)
        vals = np.asarray(session.values_of(cand[pick], self.objective, self.weights),
                          dtype=float)
        self.scored += len(pick)
        session.remove(int(cand[i]))
        ok = np.isfinite(vals) & (vals > value + self.epsilon)
        for at in pick_order(vals, cand[pick], ok):
            j = int(pick[at])
            weight, rows, cvd, cnt = self.cov.replaced(out, (int(cand_cols[i]),
                                                             int(cand_cols[j])))
            if weight >= self.target:
                return float(vals[at]), i, j, rows, cvd, cnt
        return None


def _allowed(coverage: LayoutCoverage, r_col: int, idx, cand, cand_cols, target):
    """The first of candidate indices ``idx`` whose swap for ``r_col`` meets the target:
    ``(site, column, rows, covered, counts)``, or None."""
    for i in idx:
        c_col = int(cand_cols[i])
        weight, rows, cov, cnt = coverage.swapped(r_col, c_col)
        if weight >= target:
            return int(cand[i]), c_col, rows, cov, cnt
    return None


def pick_order(vals: np.ndarray, ids: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Indices of the ``ok`` entries by value descending, equal values (within ``1e-12``) by
    the lowest id."""
    idx = np.flatnonzero(ok)
    if not len(idx):
        return idx
    v = vals[idx]
    # round onto a grid of the tie tolerance so near-equal values sort by id
    key = np.round(v / _TIE) if np.all(np.abs(v) < 1e3) else v
    return idx[np.lexsort((ids[idx], -key))]


def _add_gains(session, objective, weights, cand: np.ndarray) -> np.ndarray:
    """Objective after adding each candidate to the current layout (``-inf`` for placed
    ones): the shortlist's key."""
    vals = np.asarray(session.values_of(cand, objective, weights), dtype=float)
    return np.where(np.isfinite(vals), vals, -np.inf)


def _shortlist(pool: np.ndarray, vis: LandmarkVisibility, cand_cols: np.ndarray, r_col,
               gain0: np.ndarray, size: int, near: int) -> np.ndarray:
    """Up to ``size`` of ``pool``: the ``near`` nearest to column ``r_col`` (to the nearest of
    several columns), then the best by ``gain0`` (module docstring); sorted."""
    if len(pool) <= size:
        return pool
    xy = vis.landmark_xy[cand_cols[pool]]
    d = np.min([np.hypot(*(xy - vis.landmark_xy[int(c)]).T) for c in np.atleast_1d(r_col)],
               axis=0)
    by_d = pool[np.lexsort((pool, d))][:near]
    rest = pool[~np.isin(pool, by_d)]
    by_g = rest[np.lexsort((rest, -gain0[rest]))][:size - len(by_d)]
    return np.sort(np.concatenate([by_d, by_g]))


def _progress(progress, done: int, total: int, n_swaps: int, value: float) -> None:
    if progress is not None:
        progress(done, total, n_swaps, value)
