"""Validation of the fast greedy step: bound-pruned ``best_candidate`` equals the argmax of
the full ``candidate_values``, the bounds are upper bounds (``ub0 >= ub1 >= exact`` and
``ub2 >= exact``), and sessions stay equal to a fresh evaluation across endpoint-index layer
merges."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, odd_room, room, symmetric_room

from lmplace.uniqueness import FastEngine, build_problem, fast
from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness.fast import MERGE_LAYERS
from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness
from lmplace.uniqueness.result import argmax_lowest_id, argmax_min_ties


def pillared_hall() -> np.ndarray:
    """12 x 16 cells with pillars and a wall stub: enough candidates for > MERGE_LAYERS picks."""
    c = room(12, 16)
    c[4:6, 5] = 1
    c[7, 9:12] = 1
    c[3, 11] = 1
    return c


MAPS = {"symmetric": symmetric_room, "odd": odd_room, "hall": pillared_hall}


@pytest.mark.parametrize("threshold", [1e-9, 1e-2])
@pytest.mark.parametrize("normalization", ["self", "bound"])
@pytest.mark.parametrize("name", list(MAPS))
def test_pruned_best_candidate_equals_full_argmax(small_sensor, name, normalization, threshold,
                                                  monkeypatch):
    # a high threshold leaves most entries out of the important index: ub2 is loose
    monkeypatch.setattr(fast, "IMPORTANT_THRESHOLD", threshold)
    p = build_problem(grid_map(MAPS[name]()), small_sensor, normalization=normalization)
    session = FastEngine(p).session()
    weights = np.random.default_rng(2).random(len(p.states))
    weights[::7] = 0.0
    steps = min(MERGE_LAYERS + 4, len(p.candidates) - 1)
    for _ in range(steps):
        for objective in (AverageUniqueness(), MinimumUniqueness()):
            for w in (None, weights):
                values = session.candidate_values(objective, w)
                if objective.reduction == "min":  # the min-u tie rule over every candidate
                    keys = session.candidate_min_keys(w)
                    np.testing.assert_array_equal(keys[:, 0], values)
                    expected = argmax_min_ties(keys, p.candidates.ids)
                else:
                    expected = argmax_lowest_id(values, p.candidates.ids)
                site, value = session.best_candidate(objective, w)
                assert site == expected[0]
                assert value == pytest.approx(expected[1], rel=1e-12, abs=1e-15)
                assert session.last_evaluated <= np.sum(~np.isnan(values))
        session.add(session.best_candidate(AverageUniqueness())[0])


def _kernel_args(session, idx, weights):
    """``(mode_min, args)`` for the candidate kernels on candidates ``idx``: unit and given
    weights, mean and min; ``args`` up to the bound mode."""
    e = session.engine
    cells = session._cand_cells[idx]
    dyn = session._state.dyn()
    for w in (np.ones(e.n_states), weights):
        for mode_min in (False, True):
            order = session._order_rows(w) if mode_min else np.zeros(0, np.int64)
            yield mode_min, (cells, e.arrays, e.params, e.grid, dyn, w, mode_min, order)


@pytest.mark.parametrize("threshold", [1e-9, 1e-2])
@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_bounds_are_upper_bounds(small_sensor, normalization, threshold, monkeypatch):
    monkeypatch.setattr(fast, "IMPORTANT_THRESHOLD", threshold)
    p = build_problem(grid_map(pillared_hall()), small_sensor, normalization=normalization)
    engine = FastEngine(p)
    assert engine.exact_self
    session = engine.session()
    rng = np.random.default_rng(5)
    weights = rng.random(len(p.states))
    for _ in range(MERGE_LAYERS + 2):
        idx = session._remaining()
        for _, args in _kernel_args(session, idx, weights):
            slots = session._slots()
            exact = K.candidate_values(*args, K.B_FULL, K.NO_LIVE, K.NO_STORE, *slots)
            ub1 = K.candidate_values(*args, K.B_NONE, K.NO_LIVE, K.NO_STORE, *slots)
            ub2 = K.candidate_values(*args, K.B_IMPORTANT, K.NO_LIVE, K.NO_STORE, *slots)
            ub0 = K.candidate_bounds(*args, engine.exact_self, K.NO_CACHE)[0]
            tol = 1e-12 * np.maximum(1.0, np.abs(exact))
            assert np.all(ub1 >= exact - tol)
            assert np.all(ub2 >= exact - tol)
            assert np.all(ub1 >= ub2 - tol)
            assert np.all(ub0 >= ub1 - tol)
        session.add(int(rng.choice(p.candidates.ids[idx])))


def test_session_equals_fresh_evaluate_across_merges(small_sensor):
    p = build_problem(grid_map(pillared_hall()), small_sensor)
    engine = FastEngine(p)
    rng = np.random.default_rng(11)
    picks = [int(i) for i in rng.choice(p.candidates.ids, size=2 * MERGE_LAYERS + 3,
                                        replace=False)]
    session = engine.session(picks[:3])
    for k in range(3, len(picks)):
        session.add(picks[k])
        fresh = engine.evaluate(picks[:k + 1])
        np.testing.assert_allclose(session.log_un, fresh.log_un, rtol=0, atol=1e-10)
        values = session.candidate_values(AverageUniqueness())
        for i in np.flatnonzero(~np.isnan(values))[::9]:
            ref = engine.evaluate(picks[:k + 1] + [int(p.candidates.ids[i])]).average
            assert values[i] == pytest.approx(ref, rel=1e-10, abs=1e-12)


def _greedy_run(session, objective, weights, steps, counts=None, **switches):
    """``steps`` greedy picks on ``session`` with the class switches of FastSession set
    (``counts`` gets each step's candidates left and candidates evaluated exactly)."""
    saved = {k: getattr(fast.FastSession, k) for k in switches}
    try:
        for k, v in switches.items():
            setattr(fast.FastSession, k, v)
        out = []
        for _ in range(steps):
            site, value = session.best_candidate(objective, weights)
            if counts is not None:
                counts.append((len(session._remaining()), session.last_evaluated))
            out.append((site, value))
            session.add(site)
        return out
    finally:
        for k, v in saved.items():
            setattr(fast.FastSession, k, v)


@pytest.mark.parametrize("name", [*MAPS, "synthetic symmetric", "synthetic office",
                                  "synthetic irregular"])
def test_live_bounds_change_no_pick_and_no_value(small_sensor, name):
    # the greedy with the live-pair bounds, with bounds over every pair, with ub0 only
    # (every candidate ub0 does not rule out evaluated exactly) and without the stored
    # per-row bounds: the same picks, the same values bit for bit (the values are exact
    # evaluations in every case)
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.maps.synthetic import make_environment

    grid = (grid_map(MAPS[name]()) if name in MAPS
            else OccupancyGridMap(make_environment(name.split()[1]), 0.5))
    p = build_problem(grid, small_sensor)
    engine = FastEngine(p)
    weights = np.random.default_rng(3).random(len(p.states))
    weights[::5] = 0.0
    # past a merge of the index layers on the tiny maps; a few picks on the larger ones: 4
    # for the mean, 2 for min u (a min-u pick on them costs ~5 mean picks: on the symmetric
    # building its mirror ties leave every candidate to an exact evaluation, and the later
    # min-u picks take the same paths as the first two: bounds from stored rows, commits)
    pruned = 0
    for objective in (AverageUniqueness(), MinimumUniqueness()):
        steps = min(MERGE_LAYERS + 3 if name in MAPS else 4 if objective.reduction == "mean"
                    else 2, len(p.candidates) - 1)
        for w in (None, weights):
            counts: list[tuple[int, int]] = []
            runs = [_greedy_run(engine.session(), objective, w, steps, counts=counts, **sw)
                    for sw in ({"live_bounds": True}, {"live_bounds": False},
                               {"bound_modes": ()}, {"reuse_bounds": False})]
            assert runs[0] == runs[1] == runs[2] == runs[3]
            pruned += sum(evaluated < remaining for remaining, evaluated in counts)
    assert pruned > 0  # the bounds ruled candidates out: the runs took different paths


def _hall_session(sensor, normalization, seed):
    """``(problem, engine, session, rng, weights)`` on the pillared hall."""
    p = build_problem(grid_map(pillared_hall()), sensor, normalization=normalization)
    engine = FastEngine(p)
    rng = np.random.default_rng(seed)
    return p, engine, engine.session(), rng, rng.random(len(p.states))


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_live_bounds_are_upper_bounds_and_remove_rebuilds_them(small_sensor, normalization):
    p, engine, session, rng, weights = _hall_session(small_sensor, normalization, 8)

    def check():
        idx = session._remaining()
        live = session._live_pairs()
        for _, args in _kernel_args(session, idx, weights):
            exact = K.candidate_values(*args, K.B_FULL, K.NO_LIVE, K.NO_STORE,
                                       *session._slots())
            tol = 1e-12 * np.maximum(1.0, np.abs(exact))
            for mode in (K.B_NONE, K.B_IMPORTANT):
                bound = K.candidate_values(*args, mode, live, K.NO_STORE, *session._slots())
                assert np.all(bound >= exact - tol)

    for _ in range(MERGE_LAYERS + 2):
        check()
        session.add(int(rng.choice(p.candidates.ids[session._remaining()])))
    # the live pairs follow the commits, and remove() rebuilds them: always those of a fresh
    # session with the same landmarks
    for gone in session.landmark_ids[:3]:
        session._live_pairs()
        session.remove(gone)
        fresh = engine.session(session.landmark_ids)
        (pairs, n_live, dead), (fpairs, fn_live, fdead) = (session._live_pairs(),
                                                           fresh._live_pairs())
        np.testing.assert_array_equal(n_live, fn_live)
        row = engine.arrays.pair_row
        used = np.arange(engine.n_pairs) - engine.arrays.row_ptr[row] < n_live[row]
        np.testing.assert_array_equal(pairs[used], fpairs[used])
        np.testing.assert_allclose(dead, fdead, rtol=1e-9, atol=1e-300)
        check()
        session.add(session.best_candidate(AverageUniqueness())[0])
        check()


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_kept_bounds_stay_upper_bounds_across_commits(small_sensor, normalization):
    # the per-row values a greedy step keeps (docs/design.md, section 4, "Greedy step") bound
    # every candidate's exact value at every later step, also for candidates whose kept values
    # are many commits old, with weights, for the mean and the min, across index merges
    p, engine, session, rng, weights = _hall_session(small_sensor, normalization, 21)
    weights[::6] = 0.0
    checked_fresh = 0
    for step in range(MERGE_LAYERS + 4):
        if step % 3 == 0:  # a greedy step fills the store (its exact values and bounds)
            session.best_candidate(AverageUniqueness(), weights if step % 2 else None)
        kept = session._bound_store()
        idx = session._remaining()
        for mode_min, args in _kernel_args(session, idx, weights):
            exact = K.candidate_values(*args, K.B_FULL, K.NO_LIVE, K.NO_STORE,
                                       *session._slots())
            plain, _, _ = K.candidate_bounds(*args, True, K.NO_CACHE)
            bound, fresh, inside = K.candidate_bounds(*args, True, kept.cache(idx))
            tol = 1e-12 * np.maximum(1.0, np.abs(exact))
            assert np.all(bound >= exact - tol)
            assert np.all(bound <= plain + tol)  # never looser than ub0
            if not mode_min:
                assert np.all(bound <= inside + tol)  # the outside part is at most 0
                checked_fresh += int(np.sum(fresh[:, 1]))
        session.add(int(rng.choice(p.candidates.ids[idx])))
    assert checked_fresh > 0  # some candidates had a whole valid record


def _add_near_last(session, rng) -> None:
    """Commit a random one of the five candidates nearest the last landmark (within ``2
    d_max`` of the records its neighbours keep)."""
    engine = session.engine
    ids = session._cand_ids[session._remaining()]
    if session.landmark_ids:
        cols = engine.grid.cols_padded
        last = int(engine.cells(session.landmark_ids[-1]))
        cells = engine.cells(ids)
        d2 = (cells // cols - last // cols) ** 2 + (cells % cols - last % cols) ** 2
        ids = ids[np.argsort(d2, kind="stable")[:5]]
    session.add(int(rng.choice(ids)))


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_kept_records_stay_upper_bounds_after_nearby_commits(small_sensor, normalization):
    # a record survives a commit within 2 d_max of its candidate (docs/uniqueness.md, "A
    # record that survives nearby commits"): its rows of H until a commit hits them, its other
    # rows through their row sum with the candidate (S + D when recorded) where such a commit
    # changed them. The bound must stay above the exact value, and be tighter than dropping
    # the record (the rule before) for some candidates, else this checks nothing new
    p, engine, session, rng, weights = _hall_session(small_sensor, normalization, 13)
    near_checked = tighter = 0
    for step in range(MERGE_LAYERS + 4):
        # the records as the next step reads them: after the step that kept them and a commit
        session.best_candidate(AverageUniqueness(), weights if step % 2 else None)
        _add_near_last(session, rng)
        kept = session._bound_store()
        idx = session._remaining()
        near = (kept.rec_len[idx] >= 0) & (kept.near[idx] > kept.rec_step[idx])
        for mode_min, args in _kernel_args(session, idx, weights):
            exact = K.candidate_values(*args, K.B_FULL, K.NO_LIVE, K.NO_STORE,
                                       *session._slots())
            bound, fresh, _ = K.candidate_bounds(*args, True, kept.cache(idx))
            dropped = kept.cache(idx)._replace(rec_len=np.where(near, -1, kept.rec_len[idx]))
            before, _, _ = K.candidate_bounds(*args, True, dropped)
            tol = 1e-12 * np.maximum(1.0, np.abs(exact))
            assert np.all(bound >= exact - tol)
            assert np.all(bound <= before + tol)
            assert not np.any(fresh[near, 1])  # computed again it would be tighter
            if not mode_min:
                near_checked += int(near.sum())
                tighter += int(np.sum(near & (bound < before - tol)))
    assert near_checked > 0 and tighter > 0


def test_kept_bounds_are_forgotten_on_remove(small_sensor):
    p = build_problem(grid_map(pillared_hall()), small_sensor)
    session = FastEngine(p).session()
    for _ in range(3):
        session.add(session.best_candidate(AverageUniqueness())[0])
    assert session._bounds is not None
    session.remove(session.landmark_ids[0])
    assert session._bounds is None
    fresh = FastEngine(p).session(session.landmark_ids)
    assert session.best_candidate(AverageUniqueness()) == fresh.best_candidate(
        AverageUniqueness())


def test_bound_store_estimate_is_its_size_and_in_the_session_estimate(small_sensor):
    from lmplace.uniqueness._bound_store import BoundStore

    p = build_problem(grid_map(pillared_hall()), small_sensor)
    engine = FastEngine(p)
    session = engine.session()
    store = session._bound_store()
    slots = len(session._slots()[0])
    n_entries = len(engine.arrays.inv_row)
    expected = BoundStore.estimate_bytes(n_entries, len(p.candidates), engine.n_states, slots)
    assert store.nbytes == expected
    assert engine.memory_estimate_bytes(session=True) >= (
        engine.memory_estimate_bytes() + expected)
    with pytest.raises(ValueError):
        BoundStore(n_entries, len(p.candidates), engine.n_states, 0)


def _ordered_entries(ptr, pairs, rec_ptr, rec_pair, dlm) -> list[list[int]]:
    """Per cell off landmark cells, its entries' pairs in reading order (main, then the
    recent layers oldest first): the order effect (b) touches pairs in."""
    out = []
    for c in range(len(ptr) - 1):
        if dlm[c] > 0:
            cell = list(pairs[ptr[c]:ptr[c + 1]])
            for r in rec_ptr:
                cell += list(rec_pair[r[c]:r[c + 1]])
            out.append(cell)
    return out


@pytest.mark.parametrize("share", [1e9, 2.0])
def test_recent_layer_merges_keep_the_index_order_and_values(small_sensor, share,
                                                              monkeypatch):
    # merging the recent layers into one recent layer (RECENT_SHARE) instead of into the main
    # index every MERGE_LAYERS commits (share 0) reads the same entries in the same order:
    # the same candidate values bit for bit
    p = build_problem(grid_map(pillared_hall()), small_sensor)
    engine = FastEngine(p)
    rng = np.random.default_rng(3)
    picks = [int(i) for i in rng.choice(p.candidates.ids, size=3 * MERGE_LAYERS + 2,
                                        replace=False)]
    monkeypatch.setattr(fast, "RECENT_SHARE", 0.0)
    every = engine.session()
    monkeypatch.setattr(fast, "RECENT_SHARE", share)
    recent = engine.session()
    merged_into_recent = 0
    for site in picks:
        monkeypatch.setattr(fast, "RECENT_SHARE", 0.0)
        every.add(site)
        monkeypatch.setattr(fast, "RECENT_SHARE", share)
        layers, main = len(recent._state.rec_ptr), len(recent._state.ent_pair)
        recent.add(site)
        merged_into_recent += (layers == MERGE_LAYERS - 1
                               and len(recent._state.ent_pair) == main > 0)
        a, b = every._state, recent._state
        for names in (("ent_ptr", "ent_pair", "rec_ptr", "rec_pair"),
                      ("imp_ptr", "imp_pair", "irec_ptr", "irec_pair")):
            assert (_ordered_entries(*(getattr(a, n) for n in names), a.dlm)
                    == _ordered_entries(*(getattr(b, n) for n in names), b.dlm))
        np.testing.assert_array_equal(every.log_un, recent.log_un)
        np.testing.assert_array_equal(every.candidate_values(AverageUniqueness()),
                                      recent.candidate_values(AverageUniqueness()))
    assert merged_into_recent > 0
    # a layer appended in place leaves the entries before it (and any view of them) as
    # they were
    view = recent._state.rec_pair
    before = view.copy()
    recent.add(int(next(c for c in p.candidates.ids if c not in picks)))
    np.testing.assert_array_equal(view, before)
    np.testing.assert_array_equal(recent._state.rec_pair[:len(before)], before)


def test_small_kernel_calls_in_one_thread_change_no_pick_and_no_value(small_sensor,
                                                                      monkeypatch):
    # every candidate-kernel call of the step in one thread, or every one parallel: the same
    # picks and values bit for bit, and the thread count is restored after each call
    import numba

    p = build_problem(grid_map(pillared_hall()), small_sensor)
    engine = FastEngine(p)
    threads = numba.get_num_threads()
    runs = []
    for serial in (10**9, 0):
        monkeypatch.setattr(fast, "SERIAL_CANDIDATES", serial)
        runs.append(_greedy_run(engine.session(), AverageUniqueness(), None, MERGE_LAYERS + 2))
        assert numba.get_num_threads() == threads
    assert runs[0] == runs[1]
    with fast._one_thread(True):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == threads
