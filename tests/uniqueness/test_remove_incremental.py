"""Incremental landmark removal (``FastEngine.uncommit``) against fresh sessions and the
rebuilt state: random add/remove sequences on tiny maps (hypothesis), both normalizations,
sigma_l > sigma_r on a yawed raster, and ambiguous cell offsets (the floating-point endpoint
path)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tiny_maps import grid_map, odd_room, room

from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.uniqueness import FastEngine, build_problem
from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness.fast import MERGE_LAYERS
from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness

ATOL = 1e-10  # rounding: the incremental rel differ from a fresh session's by a few ulps


def _hall() -> np.ndarray:
    c = room(12, 16)
    c[4:6, 5] = 1
    c[7, 9:12] = 1
    return c


CONFIGS = {
    "hall": dict(cells=_hall, grid={}, n_theta=4,
                 sensor=dict(fov_deg=180, n_beams=13, max_range_m=4.0)),
    "yawed-wide-sigma-l": dict(
        cells=odd_room, grid=dict(origin=(-3.2, 1.7), yaw=0.37), n_theta=8,
        sensor=dict(fov_deg=270, n_beams=17, max_range_m=3.5, sigma_range_m=0.2,
                    sigma_landmark_m=0.4, max_dist_m=1.5)),
    # every offset marked ambiguous: endpoints by the floating-point formula, and the
    # removed cell's entries found by scanning the rows' pairs
    "ambiguous": dict(cells=_hall, grid={}, n_theta=4, ambiguous=True,
                      sensor=dict(fov_deg=180, n_beams=13, max_range_m=4.0)),
}


@functools.cache
def _engine(name: str, normalization: str) -> FastEngine:
    cfg = CONFIGS[name]
    problem = build_problem(grid_map(cfg["cells"](), **cfg["grid"]),
                            LikelihoodFieldSensor(**cfg["sensor"]), n_theta=cfg["n_theta"],
                            normalization=normalization)
    engine = FastEngine(problem)
    if cfg.get("ambiguous"):
        engine.arrays.delta[:] = K.AMBIGUOUS  # the offsets' cells are the formula's cells
    return engine


def _entries(ptr, pairs, rec_ptr, rec_pair, dlm) -> np.ndarray:
    """The (cell, pair) entries of an endpoint index off landmark cells, sorted."""
    out = []
    for p, q in [(ptr, pairs), *((r, rec_pair) for r in rec_ptr)]:
        cells = np.repeat(np.arange(len(p) - 1), np.diff(p))
        out.append(np.stack([cells, q[p[0]:p[-1]].astype(np.int64)], 1))
    e = np.concatenate(out)
    e = e[dlm[e[:, 0]] > 0]
    return e[np.lexsort((e[:, 1], e[:, 0]))]


def _check_index(state, rebuilt) -> None:
    ent = _entries(state.ent_ptr, state.ent_pair, state.rec_ptr, state.rec_pair, state.dlm)
    np.testing.assert_array_equal(ent, _entries(rebuilt.ent_ptr, rebuilt.ent_pair,
                                                rebuilt.rec_ptr, rebuilt.rec_pair,
                                                rebuilt.dlm))
    imp = _entries(state.imp_ptr, state.imp_pair, state.irec_ptr, state.irec_pair, state.dlm)
    # the important index is a sub-multiset of the endpoint index (what ub2 needs)
    keys = ent[:, 0] * (1 << 32) + ent[:, 1]
    ikeys = imp[:, 0] * (1 << 32) + imp[:, 1]
    u, n = np.unique(keys, return_counts=True)
    iu, i_n = np.unique(ikeys, return_counts=True)
    pos = np.searchsorted(u, iu)
    assert np.all(u[np.minimum(pos, len(u) - 1)] == iu) and np.all(n[pos] >= i_n)


def _check_equal(session, engine, current) -> None:
    fresh = engine.session(current)
    rebuilt = engine._rebuilt(list(current))
    assert session.landmark_ids == tuple(current)
    np.testing.assert_allclose(session.log_un, fresh.log_un, rtol=0, atol=ATOL)
    np.testing.assert_allclose(session.log_un, engine.evaluate(current).log_un, rtol=0,
                               atol=ATOL)
    state = session._state
    np.testing.assert_array_equal(state.is_lm, rebuilt.is_lm)
    np.testing.assert_array_equal(state.dlm, rebuilt.dlm)
    np.testing.assert_array_equal(state.pen_l, rebuilt.pen_l)
    np.testing.assert_allclose(state.rel, rebuilt.rel, rtol=1e-12, atol=ATOL)
    np.testing.assert_allclose(state.erel, np.exp(state.rel), rtol=1e-12, atol=0)
    np.testing.assert_allclose(state.C, rebuilt.C, rtol=1e-13)
    np.testing.assert_allclose(state.S, rebuilt.S, rtol=1e-10)
    _check_index(state, rebuilt)
    # the candidates' exact values (effect (b) reads the index) and the greedy picks
    for objective in (AverageUniqueness(), MinimumUniqueness()):
        np.testing.assert_allclose(session.candidate_values(objective),
                                   fresh.candidate_values(objective), rtol=1e-10, atol=1e-12)
        pick, value = session.best_candidate(objective)
        fresh_pick, fresh_value = fresh.best_candidate(objective)
        assert pick == fresh_pick and value == pytest.approx(fresh_value, rel=1e-10)


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
@pytest.mark.parametrize("normalization", ["self", "bound"])
@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_random_add_remove_sequences_equal_fresh_sessions(config, normalization, data):
    engine = _engine(config, normalization)
    ids = [int(i) for i in engine.problem.candidates.ids]
    n_start = data.draw(st.integers(0, 3), label="start")
    start = data.draw(st.lists(st.sampled_from(ids), min_size=n_start, max_size=n_start,
                               unique=True), label="start ids")
    session = engine.session(start)
    current = list(start)
    n_ops = data.draw(st.integers(1, MERGE_LAYERS + 4), label="ops")
    for _ in range(n_ops):
        free = [i for i in ids if i not in current]
        if current and (not free or data.draw(st.booleans(), label="remove")):
            gone = data.draw(st.sampled_from(current), label="remove id")
            session.remove(gone)
            current.remove(gone)
        else:
            site = data.draw(st.sampled_from(free), label="add id")
            session.add(site)
            current.append(site)
    _check_equal(session, engine, current)
    # the session goes on: greedy steps pick what a fresh session picks
    for _ in range(2):
        site = session.best_candidate(AverageUniqueness())[0]
        if site is None:
            break
        session.add(site)
        current.append(site)
        np.testing.assert_allclose(session.log_un, engine.session(current).log_un, rtol=0,
                                   atol=ATOL)
    if current:
        session.remove(current[0])
        _check_equal(session, engine, current[1:])


def test_removing_every_landmark_gives_the_landmark_free_state_exactly():
    engine = _engine("hall", "self")
    ids = [int(i) for i in engine.problem.candidates.ids[::3]]
    session = engine.session(ids)
    for s in ids[::-1]:
        session.remove(s)
    base = engine._base
    np.testing.assert_array_equal(session.log_un, base.log_un)
    np.testing.assert_array_equal(session._state.rel, base.rel)
    np.testing.assert_array_equal(session._state.dlm, base.dlm)
    assert len(session._state.ent_pair) == 0 and len(session._state.imp_pair) == 0
