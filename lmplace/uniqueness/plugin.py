"""Built-in plugin: the ``reference``, ``fast`` and ``streaming`` engines and the ``avg``,
``min``, ``robust-avg``, ``worst-one`` and ``coverage`` objectives.

Engines are a plugin kind like any other (docs/design.md, section 5): a third-party engine
registers ``(problem, **options) -> Engine`` under ``lmplace_register_engines``.
"""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


def _reference(problem, **options):
    """Factory of the ``reference`` engine (eq. 5 over all pairs)."""
    from lmplace.uniqueness.reference import ReferenceEngine

    return ReferenceEngine(problem, **options)


def _fast(problem, **options):
    """Factory of the ``fast`` engine (screened pairs, incremental sessions)."""
    from lmplace.uniqueness.fast import FastEngine

    return FastEngine(problem, **options)


def _streaming(problem, **options):
    """Factory of the ``streaming`` engine (the fast engine's sums, pairs not stored)."""
    from lmplace.uniqueness.streaming import StreamingEngine

    return StreamingEngine(problem, **options)


def _landmark(problem, **options):
    """Factory of the ``landmark`` engine (eq. 5 with a landmark-only sensor's detections)."""
    from lmplace.uniqueness.landmark import LandmarkEngine

    return LandmarkEngine(problem, **options)


def _landmark_fast(problem, **options):
    """Factory of the ``landmark-fast`` engine (eq. 5 over the associable pairs only)."""
    from lmplace.uniqueness.landmark_fast import LandmarkFastEngine

    return LandmarkFastEngine(problem, **options)


#: No incremental sessions (uniqueness maps only; the contract check reads it).
_streaming.sessions = False
#: The problems the landmark engines take: a landmark-only sensor's (contract checks read it).
_landmark.observes = "landmarks"
_landmark_fast.observes = "landmarks"


@hookimpl
def lmplace_register_engines(register):
    register("reference", _reference, options="lmplace.uniqueness.reference:ReferenceEngine",
             summary="eq. 5 literally: every pair of states, every candidate re-evaluated")
    register("fast", _fast, options="lmplace.uniqueness.fast:FastEngine",
             summary="screened pairs (relative likelihood >= tau), incremental greedy sessions "
                     "with exact bounds (likelihood-field sensors)")
    register("streaming", _streaming, options="lmplace.uniqueness.streaming:StreamingEngine",
             summary="the fast engine's uniqueness map (same pairs, same values) block by "
                     "block without storing the pairs: fine grids in O(M) memory, "
                     "checkpointed; no placement sessions")
    register("landmark", _landmark, options="lmplace.uniqueness.landmark:LandmarkEngine",
             summary="eq. 5 literally for landmark-only sensors (reflector): each state's "
                     "ideal detections scored from every state; small maps")
    register("landmark-fast", _landmark_fast,
             options="lmplace.uniqueness.landmark_fast:LandmarkFastEngine",
             summary="eq. 5 for landmark-only sensors over the pairs whose constellations "
                     "overlap within the association gate (the rest exactly by size); floors")


@hookimpl
def lmplace_register_objectives(register):
    # imported here, not at module level: loading the plugin must stay cheap (`lmplace -h`)
    from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness
    from lmplace.uniqueness.robust import RobustAverage, WorstOneUniqueness

    register("avg", AverageUniqueness,
             summary="mean normalized uniqueness over states (paper eq. 6), optional weights")
    register("min", MinimumUniqueness,
             summary="minimum normalized uniqueness over states (the paper's min u)")
    register("robust-avg", RobustAverage, options="lmplace.uniqueness.robust:RobustAverage",
             summary="expected mean U_n when each landmark is missing with probability "
                     "miss_rate (exact per-state enumeration)")
    register("worst-one", WorstOneUniqueness,
             options="lmplace.uniqueness.robust:WorstOneUniqueness",
             summary="mean U_n after losing the single most important landmark")
    register("coverage", _coverage, options="lmplace.uniqueness.coverage:CoverageObjective",
             summary="share of places seeing at least min_visible landmarks (optionally with "
                     "GDOP <= max_gdop); place --objective coverage uses its own greedy")


def _coverage(**options):
    """Factory of the ``coverage`` objective (the integrator's rule, docs/reflectors.md)."""
    from lmplace.uniqueness.coverage import CoverageObjective

    return CoverageObjective(**options)
