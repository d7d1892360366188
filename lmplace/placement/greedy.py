"""Greedy incremental placement (the paper's Algorithm 1) and its *min u* variant.

References
----------
Meyer-Delius et al., ICRA 2011, section V, Algorithm 1, and section VI-B for the stopping rule:
stop when the normalized gradient of the objective drops below ``epsilon``. With ``N``
candidates, adding one landmark adds ``1/N`` of them, so the gradient of a pick is
``gain * N``; ``epsilon = 1`` means 1 % more landmarks must buy at least 1 percentage point.
"""

from __future__ import annotations

import time

import numpy as np

from lmplace.errors import InputError
from lmplace.interfaces import Objective, Placer, objective_value
from lmplace.types import Placement


def _check_count(value, name: str, *, minimum: int = 0, optional: bool = True) -> int | None:
    """``value`` as an int ``>= minimum`` (``None`` passes when ``optional``); a float equal
    to a whole number is accepted, as placer options read from TOML may be."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise InputError(f"expected a whole number >= {minimum}, got {value!r}", field=name)
    return int(value)


class GreedyPlacer(Placer):
    """Add, one at a time, the candidate that maximizes the objective.

    Parameters
    ----------
    epsilon : float
        Stop when ``gain * N < epsilon`` (the pick failing the test is not kept).
    count : int, optional
        Place exactly this many (a budget); the gradient rule is not applied.
    max_count : int, optional
        Stop at this many even if the gradient rule would go on.
    extend_to : int, optional
        Keep picking past the stop point up to this many, for the objective curve (paper
        Fig. 2); ``Placement.stop_count`` still marks where the rule stopped.
    objective : Objective, optional
        Overrides the problem's objective (``min-u`` uses :class:`MinimumUniqueness`).
    """

    name = "greedy"
    #: Optional ``on_pick(pick_index, site_id, objective_value, gain, session)`` after each
    #: pick (checkpoints, progress); ``pick_index`` counts from 1 and ``session`` (read it
    #: only, e.g. its ``u_n``) holds the pick.
    on_pick = None

    def __init__(self, *, epsilon: float = 1.0, count: int | None = None,
                 max_count: int | None = None, extend_to: int | None = None,
                 objective: Objective | None = None):
        epsilon = float(epsilon)
        if not np.isfinite(epsilon) or epsilon < 0:
            raise InputError(f"expected a number >= 0, got {epsilon}", field="epsilon")
        self.epsilon = epsilon
        self.count = _check_count(count, "count")
        self.max_count = _check_count(max_count, "max_count")
        self.extend_to = _check_count(extend_to, "extend_to")
        self.objective = objective

    def place(self, problem, rng: np.random.Generator | None = None, *,
              initial_picks=()) -> Placement:
        """Run Algorithm 1 on ``problem``.

        Parameters
        ----------
        initial_picks : sequence of (site_id, objective_value)
            Picks an interrupted run of the same problem and options already made (a
            checkpoint, :mod:`lmplace.placement.checkpoint`). They are replayed through the
            same stopping rule instead of searched, so the result is the uninterrupted one.
        """
        replay = [(int(site), float(value)) for site, value in initial_picks]
        objective = self.objective or problem.objective
        n = problem.n_candidates
        if self.count is not None and self.count > n:
            from lmplace.placement.problem import count_error

            raise count_error(self.count, problem)
        start = time.perf_counter()
        session = problem.engine.session(problem.existing_ids)
        trace = [objective_value(objective, session.u_n, problem.weights,
                                 engine=problem.engine, landmark_ids=session.landmark_ids)]
        picks: list[int] = []
        stop_count = None  # picks the result keeps; later picks only extend the curve
        while len(picks) < n:
            if stop_count is None:
                if self.count is not None and len(picks) >= self.count:
                    stop_count = self.count
                elif self.count is None and self.max_count is not None \
                        and len(picks) >= self.max_count:
                    stop_count = len(picks)
            if stop_count is not None and (self.extend_to is None
                                           or len(picks) >= self.extend_to):
                break
            if len(picks) < len(replay):
                site, value = replay[len(picks)]
            else:
                # objectives that score all candidates at once themselves (robust ones)
                chooser = getattr(objective, "best_candidate", None)
                site, value = (chooser(session, problem.weights) if chooser is not None
                               else session.best_candidate(objective, problem.weights))
            if site is None or site < 0:
                break
            if stop_count is None and self.count is None \
                    and (value - trace[-1]) * n < self.epsilon:
                stop_count = len(picks)  # Algorithm 1 line 9: this pick is not kept
                if self.extend_to is None or len(picks) >= self.extend_to:
                    break
            session.add(int(site))
            picks.append(int(site))
            trace.append(float(value))
            if self.on_pick is not None:
                self.on_pick(len(picks), int(site), float(value), trace[-1] - trace[-2],
                             session)
        if stop_count is None:
            stop_count = len(picks)  # every candidate was placed
        trace_arr = np.asarray(trace, dtype=np.float64)
        return Placement(
            landmark_ids=tuple(picks), existing_ids=tuple(problem.existing_ids),
            objective_trace=trace_arr, gains=np.diff(trace_arr), stop_count=stop_count,
            n_candidates=n, placer=self.name,
            info={"objective": objective.name, "epsilon": self.epsilon, "count": self.count,
                  "max_count": self.max_count, "extend_to": self.extend_to,
                  "seconds": time.perf_counter() - start},
        )


class MinUniquenessPlacer(GreedyPlacer):
    """Greedy on the minimum normalized uniqueness (the paper's *min u* baseline)."""

    name = "min-u"

    def __init__(self, **options):
        from lmplace.uniqueness.objectives import MinimumUniqueness

        options.pop("objective", None)
        super().__init__(objective=MinimumUniqueness(), **options)
