"""The reference session keeps a round's evaluations (lmplace.uniqueness.reference): its values
are those of fresh evaluations bit for bit, with or without the round kept, and a landmark
added or removed starts a new round."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, room

from lmplace.uniqueness import ReferenceEngine, build_problem, reference
from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness
from lmplace.uniqueness.result import min_tie_keys


def _fresh_u_n(engine, landmarks):
    """``{site: U_n}`` of a fresh :meth:`evaluate` with each unplaced candidate added."""
    return {int(s): engine.evaluate([*landmarks, int(s)]).u_n
            for s in engine.problem.candidates.ids if int(s) not in landmarks}


def _expected(ids, fresh, reduce, width=None):
    out = np.full((len(ids), width) if width else len(ids), np.nan)
    for i, site in enumerate(ids):
        if int(site) in fresh:
            out[i] = reduce(fresh[int(site)])
    return out


@pytest.mark.parametrize("keep_bytes", [reference.ROUND_CACHE_BYTES, 0])
def test_kept_round_values_are_fresh_evaluations(small_sensor, monkeypatch, keep_bytes):
    monkeypatch.setattr(reference, "ROUND_CACHE_BYTES", keep_bytes)
    cells = room(5, 7)  # small: every round is a full sweep of the reference, several times
    cells[2, 4] = 1
    p = build_problem(grid_map(cells), small_sensor)
    engine = ReferenceEngine(p)
    session = engine.session()
    assert session._keep_round == (keep_bytes > 0)
    weights = np.linspace(0.0, 1.0, len(p.states))
    ids = [int(i) for i in p.candidates.ids]
    # a round scored twice (the second from what is kept), then after an add, then after a
    # remove: each time the values of fresh evaluations with the landmarks of that moment
    for change in (None, ("add", ids[4]), ("add", ids[-2]), ("remove", ids[4])):
        if change is not None:
            getattr(session, change[0])(change[1])
        fresh = _fresh_u_n(engine, session.landmark_ids)
        for _ in range(2 if keep_bytes else 1):
            for objective, w in ((AverageUniqueness(), None), (MinimumUniqueness(), weights)):
                np.testing.assert_array_equal(
                    session.candidate_values(objective, w),
                    _expected(ids, fresh, lambda u, o=objective, w=w: o(u, w)))
            np.testing.assert_array_equal(
                session.candidate_min_keys(weights),
                _expected(ids, fresh, lambda u: min_tie_keys(u, weights), 3))
        assert len(session._round) == (len(fresh) if keep_bytes else 0)


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_rows_in_blocks_are_eq_5_row_by_row(small_sensor, monkeypatch, normalization):
    # evaluate_rows takes logsumexp over blocks of rows: the values of eq. 5 taken one row at
    # a time, bit for bit, whatever the block size (one row, a partial last block, all rows)
    from scipy.special import logsumexp

    p = build_problem(grid_map(room(5, 7)), small_sensor, normalization=normalization)
    ids = tuple(int(i) for i in p.candidates.ids[::4])
    engine = ReferenceEngine(p)
    ll = [engine.loglik_row(x, ids) for x in range(p.n_states)]
    lse = np.array([float(logsumexp(row)) for row in ll])
    own = np.array([row[x] for x, row in enumerate(ll)])
    expected_un = own - lse if normalization == "self" else engine.bound_constant - lse
    for values in (1, 7 * p.n_states, reference.ROW_BLOCK_VALUES):
        monkeypatch.setattr(reference, "ROW_BLOCK_VALUES", values)
        result = ReferenceEngine(p).evaluate(ids)
        np.testing.assert_array_equal(result.log_u, -lse)
        np.testing.assert_array_equal(result.log_un, expected_un)
