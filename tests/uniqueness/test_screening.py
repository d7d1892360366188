"""Every screening scheme keeps exactly the pairs that pair-by-pair screening keeps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tiny_maps import grid_map, odd_room, room, symmetric_room

from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.synthetic import make_environment
from lmplace.uniqueness import ENGINES, build_problem
from lmplace.uniqueness import _kernels as K
from lmplace.uniqueness import _screening as S
from lmplace.uniqueness._screening import SweepScreening


def _same_pairs(a, b):
    assert np.array_equal(a.arrays.row_ptr, b.arrays.row_ptr)
    assert np.array_equal(a.arrays.tilde, b.arrays.tilde)  # x~ of every surviving pair
    assert np.array_equal(a._base.rel, b._base.rel)


@pytest.mark.parametrize("screening", ["sweep"])
@pytest.mark.parametrize("tau", [1e-12, 1e-3])
def test_screenings_equal_pairs(small_map, small_sensor, tau, screening):
    problem = build_problem(small_map, small_sensor)
    screened = ENGINES["fast"](problem, tau=tau, screening=screening)
    pairs = ENGINES["fast"](problem, tau=tau, screening="pairs")
    _same_pairs(screened, pairs)
    np.testing.assert_array_equal(screened.evaluate(()).log_un, pairs.evaluate(()).log_un)


def test_sweep_equals_pairs_with_states_that_see_nothing():
    # a hall wider than twice the range: the middle states' scans have no return, so every
    # state explains them and their rows keep all M pairs (the sweep once also kept the empty
    # slots of part-filled tiles there, more than M pairs per row)
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    sensor = LikelihoodFieldSensor(fov_deg=180, n_beams=7, max_range_m=1.5)
    problem = build_problem(grid_map(room(17, 19)), sensor)
    sweep = ENGINES["fast"](problem, screening="sweep")
    pairs = ENGINES["fast"](problem, screening="pairs")
    _same_pairs(sweep, pairs)
    m = len(problem.states)
    assert m % 64 and np.max(np.diff(sweep.arrays.row_ptr)) == m  # part-filled tiles, full rows
    np.testing.assert_array_equal(sweep.evaluate(()).log_un, pairs.evaluate(()).log_un)


@pytest.mark.parametrize("kind", ["symmetric", "office", "irregular", "office-tiled-2"])
def test_sweep_equals_pairs_on_synthetic_maps(small_sensor, kind):
    problem = build_problem(OccupancyGridMap(make_environment(kind), 0.5), small_sensor)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"),
                ENGINES["fast"](problem, screening="pairs"))


def test_sweep_equals_pairs_rotated_raster_and_eight_headings(small_sensor):
    # a yawed raster: every offset is ambiguous (the floating-point path); eight headings
    m = grid_map(odd_room(), origin=(1.3, -0.7), yaw=0.4)
    problem = build_problem(m, small_sensor, n_theta=8)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"),
                ENGINES["fast"](problem, screening="pairs"))


@pytest.mark.parametrize("dtype", [np.uint32, np.int16])
def test_sweep_with_wide_or_signed_offset_ids_equals_pairs(small_sensor, monkeypatch, dtype):
    # maps with 65535 or more distinct cell offsets (fine grids, long beams) use uint32 ids;
    # forced here, so the office at 1 m (856 states) takes the same path as a fine grid (and
    # signed ids, as before the ids were unsigned, give the same pairs too)
    problem = build_problem(OccupancyGridMap(make_environment("office"), 1.0), small_sensor)
    assert SweepScreening.id_dtype(40000) is np.uint16
    assert SweepScreening.id_dtype(70000) is np.uint32
    monkeypatch.setattr(SweepScreening, "id_dtype", staticmethod(lambda n: dtype))
    _same_pairs(ENGINES["fast"](problem, screening="sweep"),
                ENGINES["fast"](problem, screening="pairs"))


def test_sweep_in_several_calls_equals_one(small_sensor, monkeypatch):
    # the survivor masks of a few rows at a time (a large map) give the same pairs
    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    one = ENGINES["fast"](problem, screening="sweep")
    monkeypatch.setattr(SweepScreening, "rows_per_call", lambda self, m: 300)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"), one)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 80), st.floats(1e-15, 0.5))
def test_filter_threshold_keeps_every_exact_survivor(seed, n_beams, tau):
    # float32 sums of float32-rounded penalties stay above the filter threshold whenever the
    # float64 sum in the same order stays above log tau (sums near the threshold on purpose)
    rng = np.random.default_rng(seed)
    log_tau = np.log(tau)
    pen_max = 32.0
    pen = rng.random((500, n_beams)) * rng.random((500, 1)) * pen_max
    pen *= (-log_tau / pen.sum(axis=1))[:, None] * rng.uniform(0.98, 1.0, (500, 1))
    pen = np.minimum(pen, pen_max)
    exact = np.zeros(500)
    approx = np.zeros(500, np.float32)
    for k in range(n_beams):
        exact -= pen[:, k]
        approx -= pen[:, k].astype(np.float32)
    thr = S.filter_threshold(log_tau, pen_max, n_beams)
    assert np.all(approx[exact >= log_tau] >= thr)


def test_state_tiles_partition_the_states_by_heading():
    rng = np.random.default_rng(3)
    cols_p = 37
    cells = rng.choice(30 * cols_p, size=300, replace=False)
    heading = rng.integers(0, 3, size=300)
    tile_state, tile_head = S.state_tiles(heading, cells, 3, cols_p)
    members = tile_state[tile_state >= 0]
    assert sorted(members) == list(range(300))
    for t, j in zip(tile_state, tile_head, strict=True):
        assert np.all(heading[t[t >= 0]] == j)
    # at most one partly filled tile per heading
    assert np.sum((tile_state < 0).any(axis=1)) <= 3


def test_sweep_with_a_loose_filter_equals_pairs(small_sensor, monkeypatch):
    # a filter keeping far more than the exact screening: rows end short of the slots the
    # filter reserved and are moved together (close_gaps), in one call and in several
    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    pairs = ENGINES["fast"](problem, screening="pairs")
    monkeypatch.setattr(S, "filter_threshold", lambda log_tau, pen_max, n_beams:
                        np.float32(log_tau - 15.0))
    moved = []
    close_gaps = S.close_gaps

    def counted(*args):
        moved.append(1)
        return close_gaps(*args)

    monkeypatch.setattr(S, "close_gaps", counted)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"), pairs)
    monkeypatch.setattr(SweepScreening, "rows_per_call", lambda self, m: 300)
    _same_pairs(ENGINES["fast"](problem, screening="sweep"), pairs)
    assert len(moved) > 1


def _reference_beam_order(heading, base, delta, validk, nvalid, pen_s, n_sample):
    """Per row and heading: a stable sort of the beams by minus the mean penalty over the
    sampled states of the heading (ambiguous offsets last), one sum per beam in sample order."""
    m, n_theta, k_beams = delta.shape
    n_cells = m // n_theta
    step = max(1, n_cells // max(1, n_sample))
    order = np.zeros((m, n_theta, k_beams), np.int16)
    for j in range(n_theta):
        samples = np.array([t for t in range(j, n_cells * n_theta, step * n_theta)
                            if t < m and heading[t] == j], dtype=np.int64)
        for x in range(m):
            ks = validk[x, :nvalid[x]].astype(np.int64)
            d = delta[x, j, ks].astype(np.int64)
            score = np.full(len(ks), np.inf)
            ok = d != K.AMBIGUOUS
            if len(samples):
                sums = np.cumsum(pen_s[base[samples][None, :] + d[ok][:, None]], axis=1)[:, -1]
                score[ok] = -sums / len(samples)
            else:
                score[ok] = -0.0
            order[x, j, :len(ks)] = ks[np.argsort(score, kind="stable")]
    return order


@pytest.mark.parametrize("kind, n_theta", [("odd", 4), ("symmetric", 8), ("office", 4)])
def test_beam_order_equals_reference(small_sensor, monkeypatch, kind, n_theta):
    # the per-(heading, offset) table of mean penalties gives the very order of scoring every
    # beam of every row (ties, e.g. beams ending off the map for every sample, in beam order)
    m = (OccupancyGridMap(make_environment(kind), 0.5) if kind == "office"
         else grid_map(odd_room() if kind == "odd" else symmetric_room()))
    calls = []
    beam_order = K.beam_order

    def captured(*args):
        calls.append((args, beam_order(*args)))
        return calls[-1][1]

    monkeypatch.setattr(K, "beam_order", captured)
    ENGINES["fast"](build_problem(m, small_sensor, n_theta=n_theta))
    (args, order), = calls
    np.testing.assert_array_equal(order, _reference_beam_order(*args[:7]))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 40), max_size=300), st.integers(0, 5))
def test_counting_sort_is_a_stable_sort(keys, extra):
    keys = np.array(keys, dtype=np.int64)
    n_keys = int(keys.max() + 1 + extra) if len(keys) else extra
    ptr, perm = K.counting_sort(keys, n_keys)
    np.testing.assert_array_equal(perm, np.argsort(keys, kind="stable"))
    np.testing.assert_array_equal(np.diff(ptr), np.bincount(keys, minlength=n_keys))


def test_unknown_screening_is_refused(small_map, small_sensor):
    with pytest.raises(ValueError, match="screening"):
        ENGINES["fast"](build_problem(small_map, small_sensor), screening="blocks")


@pytest.mark.parametrize("kind", ["symmetric", "office"])
def test_screening_work_counts_what_the_filter_touched(small_sensor, kind, monkeypatch):
    """The work the engine reports (and the scale benchmark prints): the sweep visits every
    pair, adds at least one and at most ``K`` beams per pair slot, and passes on a superset of
    the kept pairs; several calls add up to one (same counts)."""
    problem = build_problem(OccupancyGridMap(make_environment(kind), 0.5), small_sensor)
    m, k = problem.scans.ranges.shape
    monkeypatch.setattr(SweepScreening, "tile_order", "scan")  # (not left to "auto")
    sweep = ENGINES["fast"](problem, screening="sweep")
    work = sweep.screening_work
    assert work["tile_order"] == "scan"
    # the tile bound skips whole (row, tile) blocks: their members are not visited
    n_tiles = -(-m // S.TILE) + problem.states.n_theta  # at most one part-filled per heading
    assert work["tile_blocks"] <= m * n_tiles
    assert 0 <= work["tile_blocks_pruned"] <= work["tile_blocks"]
    assert work["pairs_visited"] <= m * m - work["tile_blocks_pruned"]
    assert work["pairs_visited"] >= m * m - S.TILE * work["tile_blocks_pruned"]
    assert work["tile_blocks_pruned"] > 0 or kind == "symmetric"
    assert sweep.n_pairs <= work["filter_kept"] <= work["pairs_visited"]
    assert 1.0 <= work["beams_per_visited_pair"] <= k
    assert work["filter_terms"] % S.TILE == 0
    assert sweep.info["screening_filter_kept"] == work["filter_kept"]
    # live blocks: those with a member the filter passed (1..TILE each; the self pairs the
    # filter dropped are in filter_kept but in no block)
    live = work["tile_blocks_live"]
    assert 0 < live <= work["tile_blocks"] - work["tile_blocks_pruned"]
    assert work["filter_kept"] - m <= S.TILE * live and live <= work["filter_kept"]
    for stage in ("tiling", "filter", "exact"):
        assert work[f"{stage}_cpu_s"] >= 0.0 and work[f"{stage}_wall_s"] >= 0.0
    pairs = ENGINES["fast"](problem, screening="pairs")
    assert pairs.screening_work == {"pairs_visited": m * m, "filter_kept": pairs.n_pairs}
    monkeypatch.setattr(SweepScreening, "rows_for", classmethod(lambda cls, m, t: 37))
    split = ENGINES["fast"](problem, screening="sweep").screening_work
    # (which blocks the bound is tried on depends on the calls, what the filter keeps not)
    for key in ("tile_blocks", "filter_kept", "tile_blocks_live"):
        assert split[key] == work[key]
    monkeypatch.setattr(SweepScreening, "tile_bound", False)  # every block swept
    unbounded = ENGINES["fast"](problem, screening="sweep").screening_work
    assert unbounded["pairs_visited"] == m * m and unbounded["tile_blocks_pruned"] == 0
    assert unbounded["bound_terms"] == 0
    assert unbounded["filter_terms"] >= work["filter_terms"]


def test_scan_tiles_partition_the_states_by_heading():
    rng = np.random.default_rng(5)
    m, k = 700, 9
    heading = rng.integers(0, 4, size=m)
    heading[heading == 2] = 1  # a heading without states gets no tile
    ranges = rng.uniform(0.2, 6.0, (m, k))
    ok = rng.random((m, k)) > 0.2
    tile_state, tile_head = S.scan_tiles(heading, ranges, ok, 4)
    members = tile_state[tile_state >= 0]
    assert sorted(members) == list(range(m))
    assert 2 not in tile_head and list(tile_head) == sorted(tile_head)
    for t, j in zip(tile_state, tile_head, strict=True):
        filled = t[t >= 0]
        assert len(filled) and np.all(heading[filled] == j)
        assert np.all(np.diff(filled) > 0) and np.all(t[len(filled):] == -1)
    assert np.sum((tile_state < 0).any(axis=1)) <= 3
    again = S.scan_tiles(heading, ranges, ok, 4)  # deterministic
    assert np.array_equal(again[0], tile_state) and np.array_equal(again[1], tile_head)
    # the k-d split gathers look-alike scans: per tile, the spread of the beam ranges is
    # smaller than over a heading's states (no return counted as beyond every range)
    feat = np.where(ok, ranges, 13.0)
    spread = [np.ptp(feat[t[t >= 0]], axis=0).mean() for t in tile_state]
    assert np.mean(spread) < np.ptp(feat[heading == 0], axis=0).mean()


def test_tile_bound_gives_the_masks_of_the_full_filter(small_sensor):
    # the bound only skips blocks where no member can pass: the same survivor bits, and on
    # an office (look-alike rooms) it skips some of them
    from lmplace.uniqueness import fast as F

    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor,
                            n_theta=2)
    engine = ENGINES["fast"](problem)
    field, grid = F._model(problem, 1e-12, "sweep")
    ras = F.build_raster(problem, grid, field, engine.sigma_screen)
    off = F.beam_offsets(ras, tuple(np.ascontiguousarray(a) for a in problem.directions), 16)
    sweep = SweepScreening(ras.heading, ras.base, off.delta, off.order, off.nvalid, ras.pen_s,
                           2, ras.geo.cols_padded, np.log(1e-12), off.offsets, ras.ranges,
                           ras.ok)
    m = len(ras.heading)
    args = (0, m, sweep.ids, sweep.count, sweep.tile_state, sweep.tile_head, sweep.base,
            sweep.pen32, sweep.offsets, sweep.thr, 4)
    full, beams_full, pruned_full, _ = S.filter_masks(*args, False)
    bounded, beams, pruned, bound_terms = S.filter_masks(*args, True, 0.0)  # always tried
    assert np.array_equal(full, bounded)
    assert pruned_full.sum() == 0 and pruned.sum() > 0 and bound_terms.sum() > 0
    assert beams.sum() < beams_full.sum()
    # tried on the probe rows only where it rules out too few: fewer minima, same bits
    probed, _, pruned_probed, terms_probed = S.filter_masks(*args, True, 1.0)
    assert np.array_equal(full, probed)
    assert m > S.BOUND_PERIOD and terms_probed.sum() < bound_terms.sum()
    assert 0 < pruned_probed.sum() < pruned.sum()


@pytest.mark.parametrize("tile_order, tile_bound", [("scan", True), ("scan", False),
                                                    ("map", True), ("auto", True)])
def test_every_tiling_equals_pairs(small_sensor, monkeypatch, tile_order, tile_bound):
    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    pairs = ENGINES["fast"](problem, screening="pairs")
    monkeypatch.setattr(SweepScreening, "tile_order", tile_order)
    monkeypatch.setattr(SweepScreening, "tile_bound", tile_bound)
    sweep = ENGINES["fast"](problem, screening="sweep")
    _same_pairs(sweep, pairs)
    used = sweep.screening_work["tile_order"]
    assert used == tile_order if tile_order != "auto" else used in ("scan", "map")
    if used == "map" or not tile_bound:  # the bound only with scan-space tiles
        assert sweep.screening_work["tile_blocks_pruned"] == 0


def test_auto_tiling_takes_the_cheaper_filter(small_sensor, monkeypatch):
    # the choice counts the sample rows' filter work: with tile-bound terms made free the
    # scan tiles (fewer vector terms on the office's look-alike rooms) win, made dear the
    # map tiles do; the pairs are the same either way
    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    chosen = {}
    for cost in (0, 10**9):
        monkeypatch.setattr(SweepScreening, "bound_term_cost", cost)
        engine = ENGINES["fast"](problem, screening="sweep")
        chosen[cost] = engine.screening_work["tile_order"]
        if cost == 0:
            first = engine
    assert chosen == {0: "scan", 10**9: "map"}
    _same_pairs(first, engine)


@pytest.mark.parametrize("n", [40, 128, 704, 61])
def test_tiling_sample_in_one_call_counts_as_one_call_per_block(small_sensor, n):
    # choose_tiles counts the sample blocks' filter work in one call (each tile's table
    # gathered once): the same terms as a call per block, for blocks shorter than a probe
    # window, of the default length and longer than a bound period, with and without the
    # bound, overlapping blocks included (61: not a multiple of the bound's row groups, one
    # call per block)
    from lmplace.uniqueness import fast as F

    problem = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor,
                            n_theta=2)
    field, grid = F._model(problem, 1e-12, "sweep")
    ras = F.build_raster(problem, grid, field, max(field.sigma_range_m, field.sigma_landmark_m))
    off = F.beam_offsets(ras, tuple(np.ascontiguousarray(a) for a in problem.directions), 16)
    sweep = SweepScreening(ras.heading, ras.base, off.delta, off.order, off.nvalid, ras.pen_s,
                           2, ras.geo.cols_padded, np.log(1e-12), off.offsets, ras.ranges,
                           ras.ok)
    m = len(ras.heading)
    n = min(m, n)
    starts = sorted({min(m - n, m // 4), min(m - n, (3 * m) // 4), 0})
    tilings = {"scan": S.scan_tiles(ras.heading, ras.ranges, ras.ok, 2),
               "map": S.state_tiles(ras.heading, ras.base, 2, ras.geo.cols_padded)}
    for name, tiles in tilings.items():
        for bound in (True, False):
            separate = 0
            for r0 in starts:
                _, beams, _, bound_terms = S.filter_masks(
                    r0, r0 + n, sweep.ids, sweep.count, tiles[0], tiles[1], sweep.base,
                    sweep.pen32, sweep.offsets, sweep.thr, 2, bound)
                separate += S.TILE * int(beams.sum()) + sweep.bound_term_cost * int(
                    bound_terms.sum())
            assert sweep.sample_cost(tiles, bound, starts, n) == separate, (name, bound)
            assert separate > 0


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rows=st.integers(5, 16), cols=st.integers(5, 18),
       n_theta=st.sampled_from([1, 2, 4, 8]), n_beams=st.integers(1, 15),
       max_range=st.floats(0.8, 6.0), tau=st.sampled_from([1e-12, 1e-6, 1e-2]))
def test_sweep_equals_pairs_on_random_maps(seed, rows, cols, n_theta, n_beams, max_range,
                                           tau):
    # random walls, pillars and unknown cells, any heading count and beam fan: the scan-space
    # tiles and their bound keep exactly the pairs of the pair-by-pair screening
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    rng = np.random.default_rng(seed)
    cells = room(rows, cols)
    inner = cells[1:-1, 1:-1]
    inner[rng.random(inner.shape) < rng.uniform(0.0, 0.25)] = 1
    inner[rng.random(inner.shape) < 0.05] = -1
    if not (cells == 0).any():
        cells[rows // 2, cols // 2] = 0
    sensor = LikelihoodFieldSensor(fov_deg=float(rng.choice([90, 180, 270])),
                                   n_beams=n_beams, max_range_m=max_range)
    problem = build_problem(grid_map(cells), sensor, n_theta=n_theta)
    _same_pairs(ENGINES["fast"](problem, tau=tau, screening="sweep"),
                ENGINES["fast"](problem, tau=tau, screening="pairs"))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(1, 70), n_theta=st.integers(1, 3),
       k_beams=st.integers(1, 12), keep_share=st.floats(0.0, 1.0),
       log_tau=st.sampled_from([-27.6, -8.0, -1.0]))
def test_exact_rows_keep_every_survivor_bit_for_bit(seed, m, n_theta, k_beams, keep_share,
                                                    log_tau):
    # the exact stage alone (emit_rows: pen_s read through views at base + lo, unsigned
    # offsets - lo) against the pair-by-pair sum written out in numpy: for the members a
    # random filter mask passes, every pair whose float64 sum in beam order stays >= log tau
    # is kept with the same value bit for bit, none else, plus the self pair; offsets of both
    # signs, ambiguous ones, beams left out by nvalid
    rng = np.random.default_rng(seed)
    lo_cells, hi_cells = -40, 40
    pen_s = rng.choice([0.0, 0.5, 2.0, 4.5, 8.0, 32.0], size=400) * rng.uniform(0.5, 1.0)
    base = rng.integers(-lo_cells, len(pen_s) - hi_cells, size=m)
    heading = rng.integers(0, n_theta, size=m)
    delta = rng.integers(lo_cells, hi_cells + 1, size=(m, n_theta, k_beams))
    delta[rng.random(delta.shape) < 0.1] = K._AMB
    order = np.argsort(rng.random((m, n_theta, k_beams)), axis=2)
    nvalid = rng.integers(0, k_beams + 1, size=m)
    tile_state, tile_head = S.state_tiles(heading, base, n_theta, 1)
    rows = m
    mask = np.zeros((len(tile_state), rows), np.uint64)
    for tile, members in enumerate(tile_state):
        for s, t in enumerate(members):
            for i in range(rows):
                if t >= 0 and rng.random() < keep_share:
                    mask[tile, i] |= np.uint64(1) << np.uint64(s)
    cap = S.row_capacity(0, mask, _state_slot(tile_state, m))
    slot = np.concatenate([[0], np.cumsum(cap)[:-1]]).astype(np.int64)
    out = (np.zeros(cap.sum(), np.int32), np.zeros(cap.sum()), np.zeros(cap.sum()),
           np.zeros(cap.sum(), np.int32))
    sweep_lo = int(K.distinct_offsets(delta)[0][0])
    counts = S.emit_rows(0, mask, slot, tile_state, tile_head, heading, base, delta, order,
                         nvalid, pen_s, log_tau, *out, sweep_lo)
    passed = {(i, int(t)) for tile, members in enumerate(tile_state)
              for s, t in enumerate(members)
              for i in range(rows) if int(mask[tile, i]) >> s & 1}
    for x in range(m):
        want = {}
        for t in range(m):
            offs = [delta[x, heading[t], order[x, heading[t], q]] for q in range(nvalid[x])]
            offs = [d for d in offs if d != K._AMB]
            a = 0.0
            for d in offs:
                a -= pen_s[base[t] + d]
                if t == x and a < log_tau:
                    break  # the self pair keeps its partial sum (as screen_block)
            if ((x, t) in passed and a >= log_tau) or t == x:
                want[t] = a
        got_t = out[0][slot[x]:slot[x] + counts[x]]
        got_v = out[1][slot[x]:slot[x] + counts[x]]
        assert list(got_t) == sorted(want)
        assert np.array_equal(got_v, np.array([want[t] for t in sorted(want)]))
        assert np.array_equal(out[2][slot[x]:slot[x] + counts[x]], np.exp(got_v))
        assert np.all(out[3][slot[x]:slot[x] + counts[x]] == x)


def _state_slot(tile_state, m):
    slot = np.empty(m, np.int64)
    filled = tile_state.ravel() >= 0
    slot[tile_state.ravel()[filled]] = np.flatnonzero(filled)
    return slot


def test_sweep_refuses_offsets_outside_the_raster():
    # emit_rows reads pen_s from base + (smallest offset): a state whose offsets would leave
    # the padded raster is refused (the engine's border makes this impossible)
    heading = np.zeros(2, np.int64)
    base = np.array([1, 5])
    delta = np.array([[[-3, 2]], [[1, 0]]], np.int64)
    order = np.tile(np.arange(2), (2, 1, 1))
    with pytest.raises(ValueError, match="padded raster"):
        SweepScreening(heading, base, delta, order, np.array([2, 2]), np.zeros(20), 1, 4,
                       -27.6)
