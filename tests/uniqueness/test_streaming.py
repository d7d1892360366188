"""The streaming engine equals the fast engine bit for bit (and the reference within the
pruning bound), whatever its blocks and thread count, and resumes from its checkpoint."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tiny_maps import grid_map, odd_room, room, symmetric_room

from lmplace.errors import InputError, ResourceError
from lmplace.maps.grid import OccupancyGridMap
from lmplace.maps.synthetic import make_environment
from lmplace.sensing.likelihood_field import LikelihoodFieldSensor
from lmplace.uniqueness import ENGINES, ReferenceEngine, build_problem, pruning_bound
from lmplace.uniqueness.streaming import RowCheckpoint, StreamingEngine


def _streaming(problem, *, first=5, **options):
    engine = StreamingEngine(problem, **options)
    engine.first_block_rows = first  # several blocks even on a tiny map
    return engine


def _same(a, b):
    np.testing.assert_array_equal(a.log_u, b.log_u)
    np.testing.assert_array_equal(a.log_un, b.log_un)


@pytest.mark.parametrize("normalization", ["self", "bound"])
@pytest.mark.parametrize("tau", [1e-12, 1e-3])
def test_streaming_equals_fast_bit_for_bit(small_map, small_sensor, normalization, tau):
    p = build_problem(small_map, small_sensor, normalization=normalization)
    fast = ENGINES["fast"](p, tau=tau)
    stream = _streaming(p, tau=tau, block_rows=37)
    _same(stream.evaluate(), fast.evaluate())
    assert stream.n_pairs == fast.n_pairs
    assert stream.info["blocks"] >= 3
    rng = np.random.default_rng(1)
    for size in (1, 4):
        ids = rng.choice(p.candidates.ids, size=size, replace=False)
        _same(stream.evaluate(ids), fast.evaluate(ids))
        assert stream.n_pairs == fast.n_pairs
    assert stream.bound_constant == fast.bound_constant


def test_streaming_equals_fast_yawed_raster_eight_headings_wide_landmark_sigma():
    # a yawed raster: every offset ambiguous (every row recomputed exactly); sigma_l > sigma_r:
    # the screening sigma is sigma_l and every row is recomputed too
    m = grid_map(odd_room(), origin=(1.3, -0.7), yaw=0.4)
    for sensor in (LikelihoodFieldSensor(fov_deg=180, n_beams=13, max_range_m=4.0),
                   LikelihoodFieldSensor(fov_deg=240, n_beams=9, max_range_m=3.0,
                                         sigma_landmark_m=0.4)):
        p = build_problem(m, sensor, n_theta=8, normalization="bound")
        fast, stream = ENGINES["fast"](p), _streaming(p, block_rows=41)
        ids = p.candidates.ids[::5]
        _same(stream.evaluate(ids), fast.evaluate(ids))
        _same(stream.evaluate(), fast.evaluate())
        assert stream.n_pairs == fast.n_pairs


def test_streaming_equals_fast_on_an_office(small_sensor):
    p = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    fast, stream = ENGINES["fast"](p), StreamingEngine(p)
    ids = p.candidates.ids[::40]
    _same(stream.evaluate(ids), fast.evaluate(ids))
    assert stream.n_pairs == fast.n_pairs
    for row in (0, len(p.states) // 2, len(p.states) - 1):
        np.testing.assert_array_equal(stream.pair_states(row), fast.pair_states(row))


def test_streaming_matches_reference(small_map, small_sensor):
    p = build_problem(small_map, small_sensor)
    stream, ref = _streaming(p), ReferenceEngine(p)
    bound = pruning_bound(len(p.states), 1e-12) + 1e-9
    for ids in ((), p.candidates.ids[:3]):
        a, b = stream.evaluate(ids), ref.evaluate(ids)
        assert np.max(np.abs(a.log_u - b.log_u)) <= bound
        assert np.max(np.abs(a.log_un - b.log_un)) <= bound


# (blocks of a few rows: every block starts the parallel kernels, which costs tens of ms on
# a busy machine)
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.integers(5, 9), st.integers(5, 11),
       st.sampled_from([2, 4, 8]), st.integers(8, 60), st.integers(0, 4))
def test_streaming_equals_fast_on_random_tiny_maps(seed, rows, cols, n_theta, block, n_lm):
    rng = np.random.default_rng(seed)
    cells = room(rows, cols)
    inner = cells[1:-1, 1:-1]
    inner[rng.random(inner.shape) < 0.15] = 1
    sensor = LikelihoodFieldSensor(fov_deg=270, n_beams=9, max_range_m=3.0)
    try:
        p = build_problem(grid_map(cells), sensor, n_theta=n_theta)
    except InputError:  # no free cell left
        return
    fast, stream = ENGINES["fast"](p), _streaming(p, first=int(rng.integers(1, 9)),
                                                 block_rows=block)
    ids = rng.choice(p.candidates.ids, size=min(n_lm, len(p.candidates)), replace=False)
    _same(stream.evaluate(ids), fast.evaluate(ids))
    assert stream.n_pairs == fast.n_pairs


def test_streaming_does_not_depend_on_the_thread_count(small_sensor):
    p = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    ids = p.candidates.ids[::30]
    many = StreamingEngine(p).evaluate(ids)
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = StreamingEngine(p).evaluate(ids)
    finally:
        numba.set_num_threads(previous)
    _same(one, many)


class _Interrupt(Exception):
    pass


def test_streaming_resumes_after_an_interruption(small_sensor, tmp_path):
    p = build_problem(grid_map(symmetric_room()), small_sensor)
    m = len(p.states)
    ids = p.candidates.ids[:2]
    whole = _streaming(p).evaluate(ids)
    path = tmp_path / "rows.npz"
    seen = []

    def stop_after_three(done, total):
        seen.append(done)
        if len(seen) == 3:
            raise _Interrupt

    engine = _streaming(p, checkpoint=str(path), progress=stop_after_three, block_rows=30)
    engine.checkpoint_seconds = 1e9  # written on the interruption only
    with pytest.raises(_Interrupt):
        engine.evaluate(ids)
    saved = RowCheckpoint(path).load(engine._key(tuple(ids)), m)
    assert saved is not None and 0 < saved["done"].sum() == seen[-1] < m
    resumed = _streaming(p, checkpoint=str(path))
    _same(resumed.evaluate(ids), whole)
    assert resumed.info["rows_resumed"] == seen[-1]
    assert resumed.info["rows_computed"] == m - seen[-1]
    assert resumed.n_pairs == ENGINES["fast"](p).n_pairs
    again = _streaming(p, checkpoint=str(path))  # finished: nothing left to screen
    _same(again.evaluate(ids), whole)
    assert again.info["blocks"] == 0 and again.info["rows_resumed"] == m
    # other landmarks are other inputs: the checkpoint is not used (and is replaced)
    other = _streaming(p, checkpoint=str(path))
    _same(other.evaluate(()), ENGINES["fast"](p).evaluate(()))
    assert other.info["rows_resumed"] == 0


def test_a_damaged_checkpoint_is_ignored(small_sensor, tmp_path):
    p = build_problem(grid_map(odd_room()), small_sensor)
    path = tmp_path / "rows.npz"
    path.write_bytes(b"PK\x03\x04 not a zip")
    engine = _streaming(p, checkpoint=str(path))
    _same(engine.evaluate(), ENGINES["fast"](p).evaluate())
    assert engine.info["rows_resumed"] == 0 and path.stat().st_size > 100


def test_streaming_has_no_session_and_checks_its_options(small_map, small_sensor):
    p = build_problem(small_map, small_sensor)
    with pytest.raises(InputError, match="uniqueness maps only.*--engine fast"):
        StreamingEngine(p).session()
    with pytest.raises(InputError, match="tau"):
        StreamingEngine(p, tau=2.0)
    with pytest.raises(InputError, match="block_rows"):
        StreamingEngine(p, block_rows=-1)


def test_fast_memory_refusal_names_the_streaming_engine(small_sensor):
    # the fast engine's pairs exceed the limit while the streaming engine's block fits
    p = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor)
    fast = ENGINES["fast"](p)
    budget = fast._dense_bytes + fast.n_pairs * 20  # half the pairs' bytes
    p_small = build_problem(OccupancyGridMap(make_environment("office"), 0.5), small_sensor,
                            memory_limit_mb=budget / 2**20)
    with pytest.raises(ResourceError, match="--engine streaming"):
        ENGINES["fast"](p_small)
    _same(StreamingEngine(p_small).evaluate(), fast.evaluate())
