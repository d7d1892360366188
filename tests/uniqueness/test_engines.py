"""Fast engine vs the literal reference (eq. 5), structure and symmetry properties."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_maps import grid_map, odd_room, room, symmetric_room

from lmplace.errors import InputError, ResourceError
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.uniqueness import (
    ENGINES,
    FastEngine,
    ReferenceEngine,
    build_problem,
    pruning_bound,
)

TOL = 1e-9  # rounding on top of the pruning bound


def _agree(fast, ref, problem, tau=1e-12):
    bound = pruning_bound(len(problem.states), tau) + TOL
    assert np.max(np.abs(fast.log_u - ref.log_u)) <= bound
    assert np.max(np.abs(fast.log_un - ref.log_un)) <= bound


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_fast_matches_reference(small_map, small_sensor, normalization):
    p = build_problem(small_map, small_sensor, normalization=normalization)
    fast, ref = FastEngine(p), ReferenceEngine(p)
    _agree(fast.evaluate(), ref.evaluate(), p)
    rng = np.random.default_rng(3)
    for size in (1, 3, 8):
        ids = rng.choice(p.candidates.ids, size=size, replace=False)
        _agree(fast.evaluate(ids), ref.evaluate(ids), p)
    assert fast.n_pairs < len(p.states) ** 2


def test_fast_matches_reference_wide_landmark_sigma_and_rotated_raster():
    """sigma_l > sigma_r (screening with the max) and a yawed, offset raster, 8 headings."""
    m = grid_map(odd_room(), origin=(-3.2, 1.7), yaw=0.37)
    s = LikelihoodFieldSensor(fov_deg=270, n_beams=17, max_range_m=3.5, sigma_range_m=0.2,
                              sigma_landmark_m=0.4, max_dist_m=1.5)
    for normalization in ("self", "bound"):
        p = build_problem(m, s, n_theta=8, normalization=normalization)
        fast, ref = FastEngine(p), ReferenceEngine(p)
        ids = p.candidates.ids[::4]
        _agree(fast.evaluate(ids), ref.evaluate(ids), p)
        _agree(fast.evaluate(), ref.evaluate(), p)


def test_ideal_endpoints_score_zero_distance(small_map, small_sensor):
    """At its own pose every ideal endpoint lies in its hit cell: d = 0, the best score."""
    p = build_problem(small_map, small_sensor)
    ref = ReferenceEngine(p)
    valid = np.isfinite(p.scans.ranges)
    best = valid.sum(axis=1) * small_sensor.const_range
    np.testing.assert_allclose(ref.self_loglik(), best, rtol=0, atol=1e-12)
    r = np.where(valid, p.scans.ranges, 0.0)
    ends = p.states.xy[:, None, :] + r[..., None] * np.stack(
        [np.cos(p.states.theta[:, None] + p.scans.bearings_rad),
         np.sin(p.states.theta[:, None] + p.scans.bearings_rad)], -1)
    raster = small_map.working.raster
    row, col, inside = raster.cell_of(ends[valid])
    assert inside.all()
    np.testing.assert_array_equal(row * raster.cols + col, p.scans.hit_ids[valid])
    # with landmarks too: landmark beams end in their landmark cell
    ids = p.candidates.ids[:4]
    np.testing.assert_allclose(
        ref.self_loglik(tuple(int(i) for i in ids)),
        (valid & ~np.isin(p.scans.hit_ids, ids)).sum(1) * small_sensor.const_range
        + (valid & np.isin(p.scans.hit_ids, ids)).sum(1) * small_sensor.const_landmark,
        atol=1e-12)


def test_uniqueness_in_unit_interval_and_self_pair(small_map, small_sensor):
    p = build_problem(small_map, small_sensor)
    res = FastEngine(p).evaluate()
    assert np.all(res.u_n > 0) and np.all(res.u_n <= 1 + 1e-12)
    assert res.minimum <= res.average <= 1
    assert res.u_n.min() >= 1.0 / len(p.states) - 1e-12  # posterior with a uniform prior


def _mirror_index(p, cols):
    """Index of the mirror state (col -> cols-1-col, theta -> pi - theta) of every state."""
    st = p.states
    row, col = np.divmod(st.cell_ids, cols)
    mirror_cell = row * cols + (cols - 1 - col)
    n = st.n_theta
    mirror_heading = (n // 2 - st.heading_index) % n
    key = {(int(c), int(h)): i for i, (c, h) in enumerate(zip(st.cell_ids, st.heading_index,
                                                                 strict=True))}
    return np.array([key[(int(c), int(h))] for c, h in zip(mirror_cell, mirror_heading,
                                                            strict=True)])


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_mirror_symmetric_states_have_equal_uniqueness(engine, small_sensor):
    cells = symmetric_room()
    assert np.array_equal(cells, cells[:, ::-1])
    m = grid_map(cells)
    p = build_problem(m, small_sensor)
    res = ENGINES[engine](p).evaluate()
    mirror = _mirror_index(p, cells.shape[1])
    assert not np.array_equal(mirror, np.arange(len(mirror)))
    np.testing.assert_allclose(res.log_un, res.log_un[mirror], rtol=0, atol=1e-9)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_symmetry_breaking_landmark_raises_average(engine, small_sensor):
    m = grid_map(room(6, 9))  # a plain rectangle: 180° rotation symmetric
    p = build_problem(m, small_sensor)
    eng = ENGINES[engine](p)
    before = eng.evaluate()
    site = int(p.candidates.ids[len(p.candidates) // 3])
    after = eng.evaluate([site])
    assert after.average > before.average + 1e-3
    assert after.landmark_ids == (site,)


def test_incremental_session_equals_fresh_evaluate(small_map, small_sensor):
    p = build_problem(small_map, small_sensor)
    eng = FastEngine(p)
    rng = np.random.default_rng(7)
    picks = [int(i) for i in rng.choice(p.candidates.ids, size=6, replace=False)]
    session = eng.session(picks[:1])
    for k in range(1, len(picks)):
        session.add(picks[k])
        fresh = eng.evaluate(picks[:k + 1])
        np.testing.assert_allclose(session.log_un, fresh.log_un, rtol=0, atol=1e-10)
    assert session.landmark_ids == tuple(picks)
    again = eng.session(picks)
    np.testing.assert_allclose(again.log_un, session.log_un, rtol=0, atol=1e-10)


@pytest.mark.parametrize("normalization", ["self", "bound"])
def test_candidate_values_fast_equal_reference(small_sensor, normalization):
    from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness

    m = grid_map(odd_room())
    p = build_problem(m, small_sensor, normalization=normalization)
    fs, rs = FastEngine(p).session(), ReferenceEngine(p).session()
    weights = np.random.default_rng(1).random(len(p.states))
    weights[::5] = 0.0
    start = [int(p.candidates.ids[2]), int(p.candidates.ids[-3])]
    for s in start:
        fs.add(s)
        rs.add(s)
    for objective in (AverageUniqueness(), MinimumUniqueness()):
        for w in (None, weights):
            vf = fs.candidate_values(objective, w)
            vr = rs.candidate_values(objective, w)
            assert np.array_equal(np.isnan(vf), np.isnan(vr))
            assert np.isnan(vf[np.isin(p.candidates.ids, start)]).all()
            ok = ~np.isnan(vr)
            np.testing.assert_allclose(vf[ok], vr[ok], rtol=1e-8, atol=1e-10)
            site, value = fs.best_candidate(objective, w)
            site_r, value_r = rs.best_candidate(objective, w)
            assert site == site_r
            assert value == pytest.approx(value_r, rel=1e-8, abs=1e-10)


def _argmax_lowest(values, ids):
    best = np.nanmax(values)
    tied = np.flatnonzero(values >= best - 1e-12 * max(1, abs(best)))
    return int(ids[tied].min())


def test_best_candidate_is_argmax_with_ties_to_lowest_id(small_sensor):
    from lmplace.uniqueness.objectives import AverageUniqueness, MinimumUniqueness

    p = build_problem(grid_map(symmetric_room()), small_sensor)
    session = FastEngine(p).session()
    for _ in range(3):
        for objective in (AverageUniqueness(), MinimumUniqueness()):
            values = session.candidate_values(objective)
            site, value = session.best_candidate(objective)
            if objective.reduction == "min":  # min u breaks ties of the minimum (result.py)
                from lmplace.uniqueness.result import argmax_min_ties

                assert site == argmax_min_ties(session.candidate_min_keys(), p.candidates.ids)[0]
            else:
                assert site == _argmax_lowest(values, p.candidates.ids)
            assert value == pytest.approx(np.nanmax(values), rel=1e-12, abs=1e-14)
        # the symmetric room has mirror candidates with equal values: ties do occur
        session.add(session.best_candidate(AverageUniqueness())[0])
    values = session.candidate_values(MinimumUniqueness())
    assert np.sum(values >= np.nanmax(values) - 1e-12) > 1


def test_bad_landmarks_and_candidates(small_sensor):
    p = build_problem(grid_map(odd_room()), small_sensor)
    eng = FastEngine(p)
    free_cell = int(p.states.cell_ids[0])
    with pytest.raises(InputError, match="not sites"):
        eng.evaluate([free_cell])
    with pytest.raises(InputError, match="not sites"):
        ReferenceEngine(p).evaluate([free_cell])
    session = eng.session()
    with pytest.raises(InputError, match="not a candidate"):
        session.add(free_cell)
    site = int(p.candidates.ids[0])
    session.add(site)
    with pytest.raises(InputError, match="already"):
        session.add(site)


def test_allowed_sites_restrict_candidates(small_sensor):
    m = grid_map(odd_room())
    full = build_problem(m, small_sensor)
    allowed = full.candidates.ids[::2]
    p = build_problem(m, small_sensor, allowed_site_ids=allowed)
    np.testing.assert_array_equal(p.candidates.ids, allowed)
    # candidates are exactly the sites some ideal beam hits
    hit = np.unique(full.scans.hit_ids[full.scans.hit_ids >= 0])
    np.testing.assert_array_equal(full.candidates.ids, hit)


def test_no_free_space_is_an_input_error(small_sensor):
    m = grid_map(odd_room())

    class Solid(type(m)):
        def free_space(self):
            from lmplace.types import FreeSpace

            return FreeSpace(np.zeros((0, 2)), np.zeros(0, dtype=np.int64))

    solid = Solid.__new__(Solid)
    solid.__dict__.update(m.__dict__)
    with pytest.raises(InputError, match="no free space"):
        build_problem(solid, small_sensor)


def test_state_space_too_large_is_a_resource_error(small_sensor):
    m = grid_map(room(40, 60))
    with pytest.raises(ResourceError, match=r"needs about .* (MB|kB).*coarser"):
        build_problem(m, small_sensor, memory_limit_mb=0.05)
    p = build_problem(m, small_sensor, memory_limit_mb=10)
    with pytest.raises(ResourceError, match="needs about"):
        FastEngine(p)


def test_bad_problem_options(small_sensor):
    m = grid_map(odd_room())
    with pytest.raises(InputError, match="normalization"):
        build_problem(m, small_sensor, normalization="max")
    with pytest.raises(InputError, match="n_theta"):
        build_problem(m, small_sensor, n_theta=0)
    p = build_problem(m, small_sensor)
    with pytest.raises(InputError, match="tau"):
        FastEngine(p, tau=0)
