"""Robust objectives: uniqueness when landmarks go missing (docs/placement.md, "Objectives").

``robust-avg``
    The expected weighted average ``U_n`` when each landmark is missing independently with
    probability ``p`` (tape torn off, occluded by a cart)::

        R_p(L) = sum_{S ⊆ L} p^{|L \\ S|} (1 - p)^{|S|} avg U_n(S).

``worst-one``
    The weighted average ``U_n`` after losing the single most important landmark,
    ``min_{l ∈ L} avg U_n(L \\ {l})`` (``avg U_n(L)`` without landmarks).

Evaluation (docs/design.md, section 4, effects (a) and (b)). With a likelihood-field sensor the
row of state ``x`` -- ``log p(z^{x*} | x~, S)`` for the states ``x~`` of its pairs (every state
for the reference engine, the surviving pairs for the fast one) -- depends on the landmark set
``S`` only through (a) which of x's beams hit a landmark of ``S`` and (b) for those landmark
beams, the distance ``min(D_S(e), d_max)`` from each endpoint ``e`` to the nearest landmark of
``S``. Let ``H(x)`` be the landmarks of ``L`` that x's beams hit and ``B(x)`` those within
``d_max`` of an endpoint of a beam of ``x`` hitting ``H(x)``, from a pair that is not
*negligible*, and ``D(x) = H(x) ∪ B(x)``. Then for every ``S ⊆ L`` the rows of ``S`` and of
``S ∩ D(x)`` agree on every non-negligible pair, so by linearity of expectation::

    R_p(L) = sum_x w_x sum_{T ⊆ D(x)} p^{|D(x) \\ T|} (1 - p)^{|T|} U_n(x; T) / sum_x w_x

with ``2^{|D(x)|}`` terms per row instead of ``2^{|L|}`` (rows with ``H(x) = ∅`` do not depend
on the landmarks at all). ``U_n(x; T)`` is computed for the one row from its pairs
(:class:`RowEvaluator`, the same terms as the engines), memoized per ``(x, T)``, so greedy's
candidates share everything that does not involve them; ``worst-one`` uses the same rows.

A pair ``(x, x~)`` is negligible when, whatever the landmarks, its likelihood relative to the
self pair is below :data:`NEGLIGIBLE_PAIR` ``= δ``: when every ideal endpoint of ``x`` lies in its
hit cell (the self pair scores ``d = 0`` on every beam), its relative log-likelihood is at most
minus the obstacle penalties of its beams that hit no landmark of ``L``. Ignoring a landmark's
effect (b) on negligible pairs changes the row's sum (which is at least 1, the self pair) by at
most ``ε_x = δ · (negligible pairs of x)``, so ``|log U_n - log U_n^exact| <= log(1 + ε_x)`` per
row and the objective's relative error is at most ``max_x ε_x`` (:attr:`RobustAverage.last_bound`),
the same kind of bound as the fast engine's pair pruning (docs/uniqueness.md). Rows whose self
pair does not score 0 neglect nothing. ``negligible_pair=0`` makes the method exact.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
from scipy.special import logsumexp

from lmplace.errors import InputError, ResourceError
from lmplace.interfaces import Engine, Objective, ObjectiveContext
from lmplace.sensing._kernels import beam_constant, beam_penalty
from lmplace.uniqueness.objectives import _check_weights

__all__ = ["DISTANCE_SLACK_M", "MAX_DEPENDENCIES", "NEGLIGIBLE_PAIR", "RobustAverage",
           "RowEvaluator", "WorstOneUniqueness", "expected_average_bruteforce",
           "worst_one_bruteforce"]

#: Margin (metres) on ``d_max`` when deciding which landmarks can reach an endpoint: rounding
#: of an endpoint or a distance field can never drop a landmark that matters (a larger
#: ``D(x)`` only adds terms).
DISTANCE_SLACK_M = 1e-6
#: ``δ``: a pair whose likelihood relative to the self pair is below this for every landmark
#: set is negligible (module doc); 1e-12 is the fast engine's default pruning ``τ``.
NEGLIGIBLE_PAIR = 1e-12
#: Largest ``|D(x)|`` enumerated (``2^16`` landmark subsets of one row); more raises.
MAX_DEPENDENCIES = 16
#: Memoized row values kept (per evaluator and per objective); past this the memo starts
#: over (values are recomputed, never approximated), so a long greedy run stays in memory.
MAX_MEMO = 1_000_000


def _mean(u_n: np.ndarray, weights: np.ndarray | None) -> float:
    if weights is None:
        return float(np.mean(u_n))
    return float(np.dot(weights, u_n) / weights.sum())


class RowEvaluator:
    """``U_n`` of single states for landmark subsets, and which landmarks matter to each.

    Parameters
    ----------
    engine : Engine
        Gives the pairs (:meth:`~lmplace.interfaces.Engine.pair_states`: every state, or the
        fast engine's surviving pairs), the normalization and the landmark-free ``U_n``. Needs
        a likelihood-field sensor (``gaussian_field()``).
    negligible_pair : float
        ``δ`` of the module doc (0: neglect nothing, exact).

    Notes
    -----
    Per row: its pair states, the cells of its beams' endpoints seen from each of them and
    their obstacle terms (cached); per row and set of hit landmarks: the distance from the
    endpoints of the non-negligible pairs to every candidate site; per row and landmark subset:
    ``U_n``. The terms are those of :class:`~lmplace.uniqueness.reference.ReferenceEngine`
    (``log N(min(d, d_max); 0, σ)`` per beam), summed over the engine's pairs.
    """

    def __init__(self, engine: Engine, negligible_pair: float = NEGLIGIBLE_PAIR):
        problem = engine.problem
        field = problem.sensor.gaussian_field()  # eq. 7-8 declared, or None
        if field is None:
            raise InputError("robust objectives need a likelihood-field sensor (its beams "
                             "depend only on nearby landmarks)", field="objective")
        if not 0.0 <= float(negligible_pair) < 1.0:
            raise InputError(f"expected a number in [0, 1), got {negligible_pair!r}",
                             field="negligible_pair")
        self.engine = engine
        self.problem = problem
        self.field = field
        self.d_max_m = float(field.max_dist_m)
        # the model's constants from its one home (lmplace.sensing._kernels)
        self._c_r = beam_constant(field.sigma_range_m)
        self._c_l = beam_constant(field.sigma_landmark_m)
        self._log_delta = math.log(negligible_pair) if negligible_pair > 0 else -math.inf
        self.negligible_pair = float(negligible_pair)
        grid = problem.map.distance_grid(working=True)
        self._raster = grid.raster
        self._obst = np.asarray(grid.obstacle_m, dtype=np.float64).ravel()
        self._hits = np.asarray(problem.scans.hit_ids, dtype=np.int64)
        self._ranges = np.asarray(problem.scans.ranges, dtype=np.float64)
        self._ucos, self._usin = problem.directions
        self._pool = np.asarray(problem.candidates.ids, dtype=np.int64)
        self._pool_index = {int(s): i for i, s in enumerate(self._pool)}
        self._pool_fields: np.ndarray | None = None
        self._rows: dict[int, tuple] = {}
        self._fields: dict[int, np.ndarray] = {}
        self._hitting: dict[int, np.ndarray] = {}
        self._reach: dict[tuple[int, frozenset[int]], tuple[np.ndarray, np.ndarray, float]] = {}
        self._values: dict[tuple[int, frozenset[int]], float] = {}
        self._base: np.ndarray | None = None
        self.row_evaluations = 0

    # -- per-row data ---------------------------------------------------------------------
    def _row(self, x: int) -> tuple:
        """``(hits, cells, ll_obst, pen_obst, self_index, exact_self)`` of row ``x``: per
        valid beam its site, and per (pair, beam) the endpoint cell (-1 off the raster), the
        obstacle term and penalty."""
        if x not in self._rows:
            st = self.problem.states
            beams = np.flatnonzero(np.isfinite(self._ranges[x]))
            tilde = self.engine.pair_states(x)
            h = st.heading_index[tilde]
            r = self._ranges[x, beams]
            ex = st.xy[tilde, 0:1] + r[None, :] * self._ucos[h][:, beams]
            ey = st.xy[tilde, 1:2] + r[None, :] * self._usin[h][:, beams]
            rr, cc, inside = self._raster.cell_of(np.stack([ex, ey], -1))
            cells = np.where(inside, rr * self._raster.cols + cc, -1)
            pen = beam_penalty(np.where(inside, self._obst[np.maximum(cells, 0)], np.inf),
                               self.field.sigma_range_m, self.d_max_m)
            self_index = int(np.flatnonzero(tilde == x)[0])
            self._rows[x] = (self._hits[x, beams], cells, self._c_r - pen, pen, self_index,
                             bool(np.all(pen[self_index] == 0.0)))
        return self._rows[x]

    def _field(self, site: int) -> np.ndarray:
        """Distance (m) per raster cell to the landmark at ``site``, plus ``inf`` for cell -1."""
        if site not in self._fields:
            f = self.problem.map.landmark_distance_grid(np.asarray([site], np.int64),
                                                        working=True)
            self._fields[site] = np.append(np.asarray(f, dtype=np.float64).ravel(), np.inf)
        return self._fields[site]

    def rows_hitting(self, site: int) -> np.ndarray:
        """States whose ideal beams hit ``site``."""
        if site not in self._hitting:
            self._hitting[site] = np.flatnonzero((self._hits == site).any(axis=1))
        return self._hitting[site]

    def _reach_of(self, x: int, hit: frozenset[int]) -> tuple[np.ndarray, np.ndarray, float]:
        """``(cells, pool_distance, ε_x)``: endpoint cells of the landmark beams (those hitting
        ``hit``) of the non-negligible pairs, the distance from them to each candidate site,
        and the neglect bound ``δ · (negligible pairs)``."""
        key = (x, hit)
        if key not in self._reach:
            hits, cells, _, pen, self_index, exact_self = self._row(x)
            on = np.isin(hits, np.fromiter(hit, np.int64))
            keep = np.ones(len(cells), bool)
            if exact_self and self._log_delta > -math.inf:
                keep = -pen[:, ~on].sum(axis=1) >= self._log_delta
                keep[self_index] = True
            reached = np.unique(cells[keep][:, on])
            reached = reached[reached >= 0]
            if self._pool_fields is None:
                self._pool_fields = np.stack([self._field(int(s))[:-1] for s in self._pool]) \
                    if len(self._pool) else np.zeros((0, len(self._obst)))
            dist = self._pool_fields[:, reached].min(axis=1) if len(reached) else \
                np.full(len(self._pool), np.inf)
            self._reach[key] = (reached, dist, self.negligible_pair * int((~keep).sum()))
        return self._reach[key]

    def dependencies(self, landmark_ids) -> dict[int, tuple[frozenset[int], float]]:
        """``{x: (D(x), ε_x)}`` for every state whose beams hit a landmark (module doc)."""
        ids = [int(i) for i in landmark_ids]
        hit: dict[int, set[int]] = {}
        for h in ids:
            for x in self.rows_hitting(h):
                hit.setdefault(int(x), set()).add(h)
        limit = self.d_max_m + DISTANCE_SLACK_M
        out = {}
        for x, hs in hit.items():
            key = frozenset(hs)
            reached, dist, eps = self._reach_of(x, key)
            deps = set(key)
            for l in ids:
                if l in deps:
                    continue
                i = self._pool_index.get(l)
                d = dist[i] if i is not None else (
                    self._field(l)[reached].min() if len(reached) else np.inf)
                if d < limit:
                    deps.add(l)
            out[x] = (frozenset(deps), eps)
        return out

    # -- values ---------------------------------------------------------------------------
    def base_u_n(self) -> np.ndarray:
        """Landmark-free ``U_n`` ``(M,)`` from the engine."""
        if self._base is None:
            self._base = np.asarray(self.engine.evaluate(()).u_n, dtype=np.float64)
        return self._base

    def u_n(self, x: int, landmarks: frozenset[int]) -> float:
        """``U_n`` of state ``x`` with landmarks ``landmarks`` over the engine's pairs of ``x``
        (exact for this set; memoized)."""
        key = (x, landmarks)
        value = self._values.get(key)
        if value is not None:
            return value
        self.row_evaluations += 1
        hits, cells, ll_obst, _, self_index, _ = self._row(x)
        ll = ll_obst.copy()
        on = np.isin(hits, np.fromiter(landmarks, np.int64)) if landmarks else \
            np.zeros(len(hits), bool)
        if on.any():
            sub = cells[:, on]
            d = np.full(sub.shape, np.inf)
            for l in landmarks:
                np.minimum(d, self._field(l)[sub], out=d)
            ll[:, on] = self._c_l - beam_penalty(d, self.field.sigma_landmark_m, self.d_max_m)
        total = ll.sum(axis=1)
        lse = float(logsumexp(total))
        if self.problem.normalization == "self":
            value = math.exp(total[self_index] - lse)
        else:
            value = math.exp(self.engine.bound_constant - lse)
        if len(self._values) >= MAX_MEMO:
            self._values.clear()
        self._values[key] = value
        return value


class _EngineCache:
    """Per-engine helpers of an objective (it may score on several engines): a
    :class:`RowEvaluator` or a :class:`_SessionPool`."""

    def __init__(self, negligible_pair: float, kind=None):
        self.negligible_pair = negligible_pair
        self.kind = kind
        self._by_engine: dict[int, object] = {}

    def get(self, engine):
        ev = self._by_engine.get(id(engine))
        if ev is None or ev.engine is not engine:
            ev = (RowEvaluator(engine, self.negligible_pair) if self.kind is None
                  else self.kind(engine))
            self._by_engine[id(engine)] = ev
        return ev


def _need_context(name: str, context) -> None:
    if context is None:
        raise InputError(f"{name} needs the engine (an objective context): use it through a "
                         "placement problem or objective_value(engine=...)", field="objective")


class RobustAverage(Objective):
    """Expected weighted average ``U_n`` when each landmark is missing with probability ``p``.

    Per row, the sum over the subsets of the landmarks that can change it (module doc);
    ``p = 0`` is the plain average (eq. 6), taken from the engine.

    Parameters
    ----------
    miss_rate : float
        Probability ``p`` in ``[0, 1)`` that a landmark is missing, independently.
    negligible_pair : float
        ``δ`` (module doc); 0 is exact, the default bounds the relative error by
        ``δ`` times the pairs of a row (:attr:`last_bound`).
    samples : int, optional
        Instead of the exact sum, the seeded estimate ``(1/J) sum_j avg U_n(S_j)`` over ``J``
        survivor sets drawn once per landmark id (landmark ``l`` survives draw ``j`` when
        ``u_{l,j} >= p``, ``u_l`` from ``default_rng([seed, l])``): the same draws for every
        candidate set, so greedy compares candidates on common random numbers. Greedy then
        scores all candidates of a draw at once through that draw's incremental session
        (:meth:`best_candidate`). An estimate, not the expectation: its standard error is
        :meth:`standard_error`.
    seed : int
        Seed of the draws.

    Attributes
    ----------
    last_bound : float
        ``max_x ε_x`` of the last evaluation: its relative error is at most this.
    """

    name = "robust-avg"
    reduction = None

    def __init__(self, miss_rate: float = 0.1, negligible_pair: float = NEGLIGIBLE_PAIR,
                 samples: int | None = None, seed: int = 0):
        if samples is not None and (isinstance(samples, bool) or int(samples) != samples
                                    or samples < 1):
            raise InputError(f"expected a whole number >= 1, got {samples!r}", field="samples")
        self.samples = None if samples is None else int(samples)
        self.seed = int(seed)
        self._draws: dict[int, np.ndarray] = {}
        self._pools = _EngineCache(0.0, _SessionPool)
        self._sampled: dict[tuple[int, frozenset[int]], float] = {}
        try:
            p = float(miss_rate)
        except (TypeError, ValueError):
            raise InputError(f"expected a number in [0, 1), got {miss_rate!r}",
                             field="miss_rate") from None
        if not 0.0 <= p < 1.0:
            raise InputError(f"expected a probability in [0, 1), got {miss_rate!r}",
                             field="miss_rate")
        self.miss_rate = p
        self._cache = _EngineCache(negligible_pair)
        self._expected: dict[tuple[int, int, frozenset[int]], float] = {}
        self.last_bound = 0.0

    def row_expectations(self, context: ObjectiveContext) -> np.ndarray:
        """``E[U_n(x; S)]`` ``(M,)`` over the random survivors ``S`` of the landmarks."""
        ev = self._cache.get(context.engine)
        out = ev.base_u_n().copy()
        p, q = self.miss_rate, 1.0 - self.miss_rate
        bound = 0.0
        for x, (deps, eps) in ev.dependencies(context.landmark_ids).items():
            bound = max(bound, eps)
            key = (id(ev), x, deps)
            value = self._expected.get(key)
            if value is None:
                if len(deps) > MAX_DEPENDENCIES:
                    raise ResourceError(
                        f"{len(deps)} landmarks can change the uniqueness of state {x} (at "
                        f"most {MAX_DEPENDENCIES} are enumerated, 2^n subsets): place fewer "
                        "or use the avg objective")
                members = sorted(deps)
                value = 0.0
                for size in range(len(members) + 1):
                    prob = q ** size * p ** (len(members) - size)
                    for subset in combinations(members, size):
                        value += prob * ev.u_n(x, frozenset(subset))
                if len(self._expected) >= MAX_MEMO:
                    self._expected.clear()
                self._expected[key] = value
            out[x] = value
        self.last_bound = bound
        return out

    def __call__(self, u_n, weights=None, *, context: ObjectiveContext | None = None) -> float:
        u_n = np.asarray(u_n, dtype=np.float64)
        w = _check_weights(u_n, weights)
        if self.miss_rate == 0.0:
            return _mean(u_n, w)
        _need_context(self.name, context)
        if self.samples is not None:
            return float(np.mean(self._draw_values(context.engine, context.landmark_ids, w)))
        return _mean(self.row_expectations(context), w)

    # -- the sampled estimate -----------------------------------------------------------------
    def survives(self, site: int) -> np.ndarray:
        """Bool ``(J,)``: does the landmark at ``site`` survive each draw?"""
        if site not in self._draws:
            u = np.random.default_rng([self.seed, int(site)]).random(self.samples)
            self._draws[site] = u >= self.miss_rate
        return self._draws[site]

    def survivor_sets(self, landmark_ids) -> list[frozenset[int]]:
        """The ``J`` drawn survivor sets of ``landmark_ids``."""
        ids = [int(i) for i in landmark_ids]
        alive = np.array([self.survives(i) for i in ids]).reshape(len(ids), self.samples)
        return [frozenset(i for i, a in zip(ids, alive[:, j], strict=True) if a)
                for j in range(self.samples)]

    def _draw_values(self, engine, landmark_ids, w) -> np.ndarray:
        out = []
        for s in self.survivor_sets(landmark_ids):
            key = (id(engine), s)
            if key not in self._sampled:
                self._sampled[key] = _mean(engine.evaluate(tuple(sorted(s))).u_n, w)
            out.append(self._sampled[key])
        return np.asarray(out)

    def standard_error(self, engine, landmark_ids, weights=None) -> float:
        """Standard error of the sampled estimate for ``landmark_ids`` (0 when exact)."""
        if self.samples is None or self.samples < 2:
            return 0.0
        values = self._draw_values(engine, landmark_ids, weights)
        return float(np.std(values, ddof=1) / math.sqrt(len(values)))

    def best_candidate(self, session, weights=None) -> tuple[int | None, float]:
        """Greedy's step: ``(site_id, value)`` of the best candidate to add to ``session``.

        Exact (no ``samples``): :meth:`Session.best_candidate`, every candidate scored.
        Sampled: per distinct drawn survivor set ``S_j`` one incremental session scores
        ``avg U_n(S_j ∪ {c})`` for every candidate ``c`` at once
        (:meth:`Session.candidate_values`); the estimate of ``L ∪ {c}`` averages it over the
        draws where ``c`` survives and ``avg U_n(S_j)`` over the others: the same number
        :meth:`__call__` gives for ``L ∪ {c}``. Ties go to the lowest id.
        """
        from lmplace.uniqueness.objectives import AverageUniqueness
        from lmplace.uniqueness.result import argmax_lowest_id

        if self.samples is None or self.miss_rate == 0.0:
            return session.best_candidate(self, weights)
        ids = np.asarray(session.problem.candidates.ids, dtype=np.int64)
        order = session.landmark_ids
        sets = self.survivor_sets(order)
        pool = self._pools.get(session.engine)
        avg = AverageUniqueness()
        scored: dict[frozenset[int], tuple[np.ndarray, float]] = {}
        for s in dict.fromkeys(sets):
            sub = pool.get(s, order)
            scored[s] = (sub.candidate_values(avg, weights), avg(sub.u_n, weights))
        pool.keep(set(scored))
        alive = np.array([self.survives(int(c)) for c in ids])  # (N, J)
        total = np.zeros(len(ids))
        for j, s in enumerate(sets):
            with_c, without = scored[s]
            total += np.where(alive[:, j], with_c, without)
        values = total / self.samples
        values[np.isin(ids, np.asarray(order, dtype=np.int64))] = np.nan
        return argmax_lowest_id(values, ids)


class WorstOneUniqueness(Objective):
    """Weighted average ``U_n`` after losing the most important landmark.

    ``min_{l ∈ L} avg U_n(L \\ {l})`` over every landmark (installed ones too); without
    landmarks the plain average. Losing ``l`` changes only the rows with ``l ∈ D(x)``, which
    are re-evaluated one by one (:class:`RowEvaluator`, same neglect bound as ``robust-avg``).

    Parameters
    ----------
    negligible_pair : float
        ``δ`` of the module doc (0: exact).
    """

    name = "worst-one"
    reduction = None

    def __init__(self, negligible_pair: float = NEGLIGIBLE_PAIR):
        self._cache = _EngineCache(negligible_pair)
        self._pools = _EngineCache(0.0, _SessionPool)
        self.last_bound = 0.0

    def best_candidate(self, session, weights=None) -> tuple[int | None, float]:
        """Greedy's step, exact through incremental sessions: with ``L`` in ``session``,
        ``worst-one(L ∪ {c}) = min(avg U_n(L), min_l avg U_n((L \\ {l}) ∪ {c}))``; one session
        per ``L \\ {l}`` (kept from step to step: the pick is added to each) scores every
        candidate at once (:meth:`Session.candidate_values`). Ties -- with one landmark every
        candidate scores ``avg U_n(∅)`` -- go to the largest plain average ``avg U_n(L ∪ {c})``,
        then to the lowest id.
        """
        from lmplace.uniqueness.objectives import AverageUniqueness

        avg = AverageUniqueness()
        ids = np.asarray(session.problem.candidates.ids, dtype=np.int64)
        order = session.landmark_ids
        plain = session.candidate_values(avg, weights)
        values = np.full(len(ids), avg(session.u_n, weights))  # losing the candidate itself
        pool = self._pools.get(session.engine)
        wanted = set()
        for l in order:
            rest = frozenset(order) - {l}
            wanted.add(rest)
            values = np.minimum(values, pool.get(rest, order).candidate_values(avg, weights))
        pool.keep(wanted)
        values[np.isnan(plain)] = np.nan
        return _argmax_then(values, plain, ids)

    def losses(self, context: ObjectiveContext) -> dict[int, float]:
        """``avg U_n(L \\ {l})`` for every landmark ``l``."""
        ev = self._cache.get(context.engine)
        w = np.ones(ev.problem.n_states) if context.weights is None else context.weights
        deps = ev.dependencies(context.landmark_ids)
        u = ev.base_u_n().copy()
        for x, (d, _) in deps.items():
            u[x] = ev.u_n(x, d)
        total = float(np.dot(w, u))
        drop = {int(l): 0.0 for l in context.landmark_ids}
        for x, (d, _) in deps.items():
            for l in d:
                drop[l] += w[x] * (u[x] - ev.u_n(x, d - {l}))
        self.last_bound = max((eps for _, eps in deps.values()), default=0.0)
        return {l: (total - loss) / w.sum() for l, loss in drop.items()}

    def __call__(self, u_n, weights=None, *, context: ObjectiveContext | None = None) -> float:
        u_n = np.asarray(u_n, dtype=np.float64)
        w = _check_weights(u_n, weights)
        _need_context(self.name, context)
        if not context.landmark_ids:
            return _mean(u_n, w)
        return min(self.losses(context).values())


def expected_average_bruteforce(engine, landmark_ids, miss_rate: float,
                                weights: np.ndarray | None = None) -> float:
    """``R_p(L)`` by enumerating all ``2^|L|`` survivor sets with full engine evaluations
    (the check of :class:`RobustAverage`; tiny ``L`` only)."""
    ids = [int(i) for i in landmark_ids]
    total = 0.0
    for size in range(len(ids) + 1):
        prob = (1 - miss_rate) ** size * miss_rate ** (len(ids) - size)
        for subset in combinations(ids, size):
            total += prob * _mean(engine.evaluate(subset).u_n, weights)
    return total


def worst_one_bruteforce(engine, landmark_ids, weights: np.ndarray | None = None) -> float:
    """``min_l avg U_n(L \\ {l})`` with full engine evaluations (the check)."""
    ids = [int(i) for i in landmark_ids]
    if not ids:
        return _mean(engine.evaluate(()).u_n, weights)
    return min(_mean(engine.evaluate([j for j in ids if j != l]).u_n, weights) for l in ids)


class _SessionPool:
    """Incremental sessions of one engine for several landmark sets, reused from step to step:
    a set that grew by one landmark is the old session plus :meth:`Session.add`."""

    def __init__(self, engine):
        self.engine = engine
        self._sessions: dict[frozenset[int], object] = {}

    def get(self, landmarks: frozenset[int], order: tuple[int, ...]):
        """A session holding ``landmarks`` (added in the order of ``order``)."""
        session = self._sessions.get(landmarks)
        if session is None:
            for have, old in list(self._sessions.items()):
                if have < landmarks and len(landmarks - have) == 1:
                    del self._sessions[have]
                    old.add(next(iter(landmarks - have)))
                    session = old
                    break
        if session is None:
            session = self.engine.session([i for i in order if i in landmarks])
        self._sessions[landmarks] = session
        return session

    def keep(self, wanted: set[frozenset[int]]) -> None:
        """Drop the sessions of sets not in ``wanted`` and not one landmark short of one."""
        for have in list(self._sessions):
            if have not in wanted and not any(have < w and len(w - have) == 1
                                              for w in wanted):
                del self._sessions[have]


def _argmax_then(values: np.ndarray, second: np.ndarray, ids: np.ndarray
                 ) -> tuple[int | None, float]:
    """``(id, value)`` of the largest value; near-ties (:data:`TIE_TOL`) go to the largest
    ``second``, then (within :data:`TIE_TOL` again) the lowest id."""
    from lmplace.uniqueness.result import TIE_TOL

    ok = np.isfinite(values)
    if not ok.any():
        return None, float("nan")
    best = float(values[ok].max())
    tied = ok & (values >= best - TIE_TOL * max(1.0, abs(best)))
    top = float(second[tied].max())
    tied &= second >= top - TIE_TOL * max(1.0, abs(top))
    i = int(np.flatnonzero(tied)[np.argmin(ids[tied])])
    return int(ids[i]), float(values[i])
