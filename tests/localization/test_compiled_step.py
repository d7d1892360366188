"""The compiled filter step against its plain numpy reference, bit for bit.

A study started before the step was compiled must give the same trial results after it, so
every compiled part -- motion model, normal draws, logsumexp, resampler uniforms, weights --
is compared with ``np.testing.assert_array_equal`` (not a tolerance) on random inputs.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from scipy.special import logsumexp as scipy_logsumexp

from lmplace.localization.mcl import (
    MonteCarloLocalizer,
    ReferenceMonteCarloLocalizer,
    logsumexp,
)
from lmplace.localization.motion import (
    sample_motion_model_odometry,
    sample_motion_model_odometry_numpy,
    standard_normal,
)
from lmplace.localization.resample import legacy_uniforms, reference_resample_indices
from lmplace.localization.trajectories import random_trajectories


@numba.njit
def _numba_trig(a):
    out = np.empty((3, a.shape[0]))
    for i in range(a.shape[0]):
        out[0, i] = math.cos(a[i])
        out[1, i] = math.sin(a[i])
        out[2, i] = (a[i] + math.pi) % (2.0 * math.pi) - math.pi
    return out


def test_numba_trig_and_modulo_equal_numpys_on_this_machine():
    # The compiled motion model relies on this: numba's cos/sin (the C library's) and float
    # modulo give numpy's values exactly, also far from [-pi, pi) and at multiples of pi/2.
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-1e3, 1e3, 200_000), rng.uniform(-7, 7, 200_000),
                        np.arange(-40, 41) * (np.pi / 2), [0.0, -0.0, np.pi, -np.pi, 1e-300]])
    got = _numba_trig(a)
    np.testing.assert_array_equal(got[0], np.cos(a))
    np.testing.assert_array_equal(got[1], np.sin(a))
    np.testing.assert_array_equal(got[2], (a + np.pi) % (2.0 * np.pi) - np.pi)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 12345])
def test_compiled_normals_equal_numpys_and_leave_the_same_state(seed):
    a_rng, b_rng = np.random.default_rng(seed), np.random.default_rng(seed)
    # 600,000 draws reach the ziggurat's wedge and tail branches many times
    np.testing.assert_array_equal(standard_normal(a_rng, (3, 200_000)),
                                  b_rng.standard_normal((3, 200_000)))
    assert a_rng.bit_generator.state == b_rng.bit_generator.state


@pytest.mark.parametrize("seed", range(8))
def test_compiled_motion_model_equals_the_numpy_reference(seed):
    g = np.random.default_rng(seed)
    n = int(g.integers(1, 3000))
    poses = g.uniform(-50, 50, (n, 3))
    # headings far outside [-pi, pi) and odometry turning by more than pi: wrapping
    poses[:, 2] = g.uniform(-4 * np.pi, 4 * np.pi, n)
    u = g.normal(size=3) * (1.0, 1.0, 4.0)
    if seed % 4 == 0:
        u[:2] = 0.0  # a turn in place (rot1 = 0)
    alphas = g.uniform(0, 1, 4)
    a_rng, b_rng = np.random.default_rng(seed + 100), np.random.default_rng(seed + 100)
    a = sample_motion_model_odometry(poses, u, a_rng, alphas)
    b = sample_motion_model_odometry_numpy(poses, u, b_rng, alphas)
    np.testing.assert_array_equal(a, b)
    assert np.all((-np.pi <= a[:, 2]) & (a[:, 2] < np.pi))
    assert a_rng.bit_generator.state == b_rng.bit_generator.state


def test_logsumexp_equals_scipys():
    g = np.random.default_rng(0)
    for case in range(400):
        a = g.normal(size=int(g.integers(1, 2000))) * g.choice([1.0, 30.0, 1000.0])
        kind = case % 6
        if kind == 1:
            a[g.random(len(a)) < 0.5] = -np.inf
        elif kind == 2:
            a[:] = -np.inf
        elif kind == 3:
            a = np.round(a)  # ties at the maximum
        elif kind == 4:
            a[g.integers(len(a))] = np.inf
        elif kind == 5:
            a[g.integers(len(a))] = np.nan
        with np.errstate(all="ignore"):
            expected = float(scipy_logsumexp(a))
        np.testing.assert_array_equal(logsumexp(a.copy()), expected)


def test_legacy_uniforms_equal_randomstate():
    seeds = [0, 1, 2**32 - 1, *np.random.default_rng(0).integers(0, 2**32, 500).tolist()]
    for seed in seeds:
        assert legacy_uniforms(seed) == np.random.RandomState(seed).random_sample()
    for seed, n in ((5, 1), (6, 311), (7, 312), (8, 313), (9, 2000)):  # twists of the state
        np.testing.assert_array_equal(legacy_uniforms(seed, n),
                                      np.random.RandomState(seed).random_sample(n))
    with pytest.raises(ValueError, match="seed"):
        legacy_uniforms(2**32)


@pytest.mark.parametrize("name", ["systematic", "stratified", "residual"])
def test_reference_resample_indices_equal_the_resamplers(name):
    from lmplace.localization.resample import resample_indices

    w = np.random.default_rng(4).random(3000)
    w /= w.sum()
    np.testing.assert_array_equal(resample_indices(name, w, np.random.default_rng(2)),
                                  reference_resample_indices(name, w, np.random.default_rng(2)))


@pytest.mark.parametrize("options", [
    {}, {"resampler": "stratified"}, {"resample_neff_ratio": 0.5},
    {"temperature": 3.0, "z_hit": 0.8, "z_rand": 0.2, "combination": "amcl"},
    {"kld": {"min_particles": 200, "max_particles": 1500, "pf_err": 0.05, "pf_z": 0.99}},
    {"random_particle_ratio": 0.05},
])
def test_compiled_step_equals_the_reference_step(unique_room, sensor, options):
    traj = random_trajectories(unique_room, sensor, (), 1, 6, seed=5)[0]
    runs = []
    for cls in (MonteCarloLocalizer, ReferenceMonteCarloLocalizer):
        filt = cls(unique_room, sensor, alphas=(0.05, 0.05, 0.05, 0.05), **options)
        filt.init_global(1500, np.random.default_rng(9))
        trace = []
        for t in range(len(traj)):
            filt.step(traj.odometry[t] if t else None, traj.scans[t])
            trace.append((filt.particles.copy(), filt.log_weights.copy(),
                          np.array(filt.weights), filt.estimate(), filt.last_n_eff))
        runs.append(trace)
    for fast, ref in zip(*runs, strict=True):
        for a, b in zip(fast, ref, strict=True):
            np.testing.assert_array_equal(a, b)


def test_weights_are_cached_read_only_and_follow_the_log_weights(unique_room, sensor):
    filt = MonteCarloLocalizer(unique_room, sensor)
    filt.init_global(100, np.random.default_rng(0))
    w = filt.weights
    assert w is filt.weights and not w.flags.writeable
    np.testing.assert_array_equal(w, np.exp(filt.log_weights))
    traj = random_trajectories(unique_room, sensor, (), 1, 2, seed=1)[0]
    filt.step(None, traj.scans[0])
    assert filt.weights is not w
    np.testing.assert_array_equal(filt.weights, np.exp(filt.log_weights))


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.9])
def test_compiled_local_poses_equal_the_numpy_reference(yaw):
    from lmplace.sensing._kernels import local_poses, local_poses_numpy
    from lmplace.types import Raster

    raster = Raster(-12.3, 4.56, yaw, 0.05, 400, 300)
    poses = np.random.default_rng(1).uniform(-30, 30, (5000, 3))
    np.testing.assert_array_equal(local_poses(raster, poses), local_poses_numpy(raster, poses))
    np.testing.assert_array_equal(local_poses(raster, poses[::2]),
                                  local_poses_numpy(raster, poses[::2]))


def test_thrun_parts_equal_the_motion_models_parts():
    from lmplace.localization._step import thrun_parts
    from lmplace.localization.motion import _increment_parts

    rng = np.random.default_rng(3)
    alphas = np.array([0.05, 0.1, 0.02, 0.3])
    incs = np.column_stack([rng.normal(0, 0.3, 4000), rng.normal(0, 0.3, 4000),
                            rng.uniform(-4, 4, 4000)])
    incs[:500, :2] *= 1e-7  # below MIN_TRANS_M: no first rotation
    incs[500:600, 2] = np.pi  # the wrap's edge
    for u in incs:
        assert thrun_parts(u, alphas) == _increment_parts(u, alphas)
    with pytest.raises(ValueError, match="finite"):
        thrun_parts(np.array([0.0, np.nan, 0.0]), alphas)


@pytest.mark.parametrize("parallel", [False, True])
def test_serial_and_parallel_scorers_give_the_same_bits(parallel, monkeypatch):
    from lmplace.sensing import _kernels as K
    from lmplace.types import Raster

    rng = np.random.default_rng(5)
    raster = Raster(-1.0, 2.0, 0.3, 0.1, 60, 45)
    table = K.term_tables(rng.uniform(0, 3, raster.shape), rng.uniform(0, 3, raster.shape),
                          sigma_range_m=0.2, sigma_landmark_m=0.4, max_dist_m=2.0)
    poses = np.column_stack([rng.uniform(-3, 7, 6000), rng.uniform(0, 8, 6000),
                             rng.uniform(-np.pi, np.pi, 6000)])
    beams = K.beam_batch(raster, table, rng.uniform(0.1, 6, 61),
                         np.linspace(-np.pi / 2, np.pi / 2, 61), rng.random(61) < 0.2)
    local = K.local_poses(raster, poses)
    serial, par = np.empty(6000), np.empty(6000)
    K._gather_sum_serial(local, beams, table, serial)
    K._gather_sum(local, beams, table, par)
    np.testing.assert_array_equal(serial, par)
    monkeypatch.setattr(K, "PARALLEL_MIN_POSES", 0 if parallel else 10**9)
    assert K.use_parallel(6000) == (parallel and numba.get_num_threads() > 1)
    np.testing.assert_array_equal(K.gather_sum(raster, table, poses, beams), serial)


@pytest.mark.parametrize("parallel", [False, True])
@pytest.mark.parametrize("options", [
    {}, {"motion_model": "nav2-differential"}, {"motion_model": "ros1-diff"},
    {"temperature": 2.0, "z_hit": 0.7, "z_rand": 0.3, "combination": "amcl", "max_beams": 20},
    {"kld": {"min_particles": 100, "max_particles": 900, "pf_err": 0.05, "pf_z": 0.99}},
])
def test_fused_step_equals_predict_then_correct(unique_room, sensor, options, parallel,
                                                monkeypatch):
    """The fused compiled step (lmplace.localization._step) against the unfused parts."""
    from lmplace.localization import _step
    from lmplace.sensing import _kernels as K

    monkeypatch.setattr(K, "PARALLEL_MIN_POSES", 0 if parallel else 10**9)
    monkeypatch.setattr(_step, "PARALLEL_MIN_PARTICLES", 0 if parallel else 10**9)
    traj = random_trajectories(unique_room, sensor, (), 1, 6, seed=7)[0]
    fused = MonteCarloLocalizer(unique_room, sensor, **options)
    plain = MonteCarloLocalizer(unique_room, sensor, **options)
    assert fused._fused_step()
    for filt in (fused, plain):
        filt.init_global(700, np.random.default_rng(3))
    for t in range(1, len(traj)):
        fused.step(traj.odometry[t], traj.scans[t])
        plain.predict(traj.odometry[t])
        plain.correct(traj.scans[t])
        for a, b in ((fused.particles, plain.particles), (fused.log_weights, plain.log_weights),
                     (fused.estimate(), plain.estimate())):
            np.testing.assert_array_equal(a, b)
        assert fused.last_beams == plain.last_beams and fused.n_resamples == plain.n_resamples
    assert fused.n_updates == plain.n_updates == len(traj) - 1


def test_the_fused_step_is_off_where_it_does_not_apply(unique_room, sensor):
    class Corrected(MonteCarloLocalizer):
        def correct(self, scan):
            self.corrections = getattr(self, "corrections", 0) + 1

    assert not ReferenceMonteCarloLocalizer(unique_room, sensor)._fused_step()
    assert not MonteCarloLocalizer(unique_room, sensor, motion_model="nav2-omni")._fused_step()
    filt = Corrected(unique_room, sensor)
    assert not filt._fused_step()
    filt.init_global(50, np.random.default_rng(0))
    traj = random_trajectories(unique_room, sensor, (), 1, 2, seed=1)[0]
    filt.step(traj.odometry[1], traj.scans[1])
    assert filt.corrections == 1


@pytest.mark.parametrize("seed", [0, 1, 7, 2**31 + 5])
def test_bulk_normals_equal_numpys_from_any_generator_state(seed):
    """Raw words in bulk (lmplace.localization._normals): numpy's values and state, also
    after draws that leave PCG64's buffered half word set (integers(2**32)), and for other
    bit generators (numba's port)."""
    from lmplace.localization._normals import bulk_standard_normal

    for make in (np.random.PCG64, np.random.MT19937, np.random.SFC64):
        a, b = np.random.Generator(make(seed)), np.random.Generator(make(seed))
        for g in (a, b):
            g.integers(2**32)
            g.random(int(seed % 5))
        for shape in ((3, 0), (3, 1), (1, 7), (3, 2001), (3, 120_000)):
            out = np.full(shape, np.nan)
            got = bulk_standard_normal(a, shape, out)
            assert got is out
            np.testing.assert_array_equal(got, b.standard_normal(shape))
            assert _same_state(a.bit_generator.state, b.bit_generator.state)
        assert a.integers(2**32) == b.integers(2**32)  # the buffered half word survived


def _same_state(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_state(a[k], b[k]) for k in a)
    return bool(np.array_equal(a, b))


def test_pairwise_sum_is_numpys_sum():
    from lmplace.localization._step import pairwise_sum

    g = np.random.default_rng(0)
    for n in [*range(0, 300), 383, 384, 385, 1000, 1024, 1031, 4097, 10_000, 65_537]:
        a = g.exponential(1.0, n) * g.choice([1e-200, 1.0, 1e30])
        assert pairwise_sum(a) == np.sum(a)


def test_coded_table_gives_the_values_bit_for_bit():
    from lmplace.localization._step import coded_table
    from lmplace.sensing._kernels import TermTable

    g = np.random.default_rng(1)
    few = np.concatenate([g.choice([-1.5, -0.0, 0.0, -3.25, np.nan], 5000), [np.inf]])
    for values, dtype in ((few, np.uint16), (g.normal(size=70_000), np.uint32)):
        table = TermTable(values, -9.0, -7.5, len(values) // 2, 2)
        coded = coded_table(table)
        assert coded.codes.dtype == dtype and coded_table(table) is coded  # kept per table
        np.testing.assert_array_equal(coded.lut[coded.codes].view(np.int64),
                                      np.r_[values, -9.0, -7.5].view(np.int64))


def test_compiled_correction_leaves_impossible_scans_to_the_python_path(unique_room, sensor):
    """Every particle impossible (a normalizer of -inf): the compiled correction declines
    and the filter keeps its prior weights as the Python path does."""
    from lmplace.localization._step import StepBuffers, weigh

    buffers = StepBuffers()
    prior = np.full(40, -math.log(40))
    assert weigh(prior, np.full(40, -np.inf), "product", 1.0, buffers) is None
    assert weigh(prior, np.r_[np.nan, np.zeros(39)], "product", 1.0, buffers) is None
    log_w, w, n_eff = weigh(prior, np.linspace(0, 3, 40), "amcl", 2.0, buffers)
    ref = MonteCarloLocalizer(unique_room, sensor, temperature=2.0, combination="amcl")
    ref.init_particles(np.zeros((40, 3)), np.random.default_rng(0))
    ref.resample_interval = 10**9  # the weights, not a resampling
    ref._weigh(np.log1p(np.linspace(0, 3, 40)))
    np.testing.assert_array_equal(log_w, ref.log_weights)
    np.testing.assert_array_equal(w, ref.weights)
    assert n_eff == ref.last_n_eff


@pytest.mark.parametrize("options", [
    {"resample_interval": 2}, {"resample_neff_ratio": 0.6, "temperature": 1.5},
    {"combination": "amcl-prob", "random_particle_ratio": 0.1},
])
def test_compiled_correction_equals_the_python_correction(unique_room, sensor, options):
    """The fused step's compiled correction and resampling (lmplace.localization._step.weigh,
    systematic_take) against predict then correct, over a run, bit for bit."""
    traj = random_trajectories(unique_room, sensor, (), 1, 7, seed=11)[0]
    fused = MonteCarloLocalizer(unique_room, sensor, **options)
    plain = MonteCarloLocalizer(unique_room, sensor, **options)
    for filt in (fused, plain):
        filt.init_global(900, np.random.default_rng(4))
    assert fused._fused_step() and fused._compiled_correction()
    for t in range(1, len(traj)):
        fused.step(traj.odometry[t], traj.scans[t])
        plain.predict(traj.odometry[t])
        plain.correct(traj.scans[t])
        for a, b in ((fused.particles, plain.particles), (fused.log_weights, plain.log_weights),
                     (fused.weights, plain.weights)):
            np.testing.assert_array_equal(a, b)
        assert fused.last_n_eff == plain.last_n_eff
        assert fused.n_resamples == plain.n_resamples
    assert plain.n_resamples > 0
    stratified = MonteCarloLocalizer(unique_room, sensor, resampler="stratified")
    assert not stratified._compiled_correction()


def _threaded_step_in_child(filt, odometry, scan):
    filt.step(odometry, scan)
    return filt.log_weights


@pytest.mark.skipif(numba.get_num_threads() < 2, reason="needs two numba threads")
def test_threaded_gather_works_in_a_forked_child(unique_room, sensor, monkeypatch):
    """The step's helper thread does not survive a fork: a child (dask's and
    multiprocessing's fork workers) makes its own instead of handing blocks to none."""
    import multiprocessing

    from lmplace.localization import _step
    from lmplace.sensing import _kernels as K

    monkeypatch.setattr(K, "PARALLEL_MIN_POSES", 0)
    monkeypatch.setattr(_step, "PARALLEL_MIN_PARTICLES", 0)
    traj = random_trajectories(unique_room, sensor, (), 1, 3, seed=2)[0]
    filt = MonteCarloLocalizer(unique_room, sensor)
    filt.init_global(600, np.random.default_rng(1))
    filt.step(traj.odometry[1], traj.scans[1])  # the parent's pool exists now
    twin = MonteCarloLocalizer(unique_room, sensor)
    twin.init_particles(filt.particles, np.random.default_rng(5))
    filt.init_particles(twin.particles, np.random.default_rng(5))
    with multiprocessing.get_context("fork").Pool(1) as pool:
        child = pool.apply_async(_threaded_step_in_child, (twin, traj.odometry[2],
                                                           traj.scans[2])).get(timeout=600)
    filt.step(traj.odometry[2], traj.scans[2])
    np.testing.assert_array_equal(child, filt.log_weights)


def _block_inputs(n, seed=11):
    """Arguments of ``_step._predict_score_blocks`` after the state arrays (a random map-free
    table and cloud), and a serial run's outputs."""
    from lmplace.localization import _step
    from lmplace.sensing import _kernels as K
    from lmplace.types import Raster

    rng = np.random.default_rng(seed)
    raster = Raster(-1.0, 2.0, 0.3, 0.1, 60, 45)
    table = K.term_tables(rng.uniform(0, 3, raster.shape), rng.uniform(0, 3, raster.shape),
                          sigma_range_m=0.2, sigma_landmark_m=0.4, max_dist_m=2.0)
    coded = _step.coded_table(table)
    beams = K.beam_batch(raster, table, rng.uniform(0.1, 6, 61),
                         np.linspace(-np.pi / 2, np.pi / 2, 61), rng.random(61) < 0.2)
    poses = np.column_stack([rng.uniform(-3, 7, n), rng.uniform(0, 8, n),
                             rng.uniform(-np.pi, np.pi, n)])
    noise = rng.standard_normal((3, n))
    c, s = math.cos(0.3), math.sin(0.3)
    head = (poses, noise, 0.1, 0.5, -0.2, 0.02, 0.03, 0.02, -1.0, 2.0, 0.3, c, s, True, 0.1,
            beams, coded.codes, coded.lut, table.rows, table.cols)

    prior = np.log(rng.dirichlet(np.ones(n)))

    def outputs():
        """new poses, raster-frame poses, sums, log-weights; then the kernel's last arguments"""
        out = np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n)
        return out, (*out[:3], prior, False, 2.0, out[3])

    serial, tail = outputs()
    _step._predict_score_range(0, n, *head, *tail)
    np.testing.assert_array_equal(serial[3], prior + serial[2] / 2.0)  # the Python correction
    return head, outputs, serial


def test_blocks_shared_with_the_helper_give_the_serial_bits():
    """Whatever blocks the helper finishes -- none, some, all -- and whether the caller takes
    over blocks the helper claimed and never finished (a helper that lost its core), every
    particle gets the serial bits, and the caller returns without the helper."""
    from lmplace.localization import _step

    n_blocks = 11
    n = (n_blocks - 1) * _step.BLOCK_PARTICLES + 17
    head, outputs, serial = _block_inputs(n)
    h = (np.empty((_step.BLOCK_PARTICLES, 3)), np.empty((_step.BLOCK_PARTICLES, 3)),
         np.empty(_step.BLOCK_PARTICLES), np.empty(_step.BLOCK_PARTICLES))
    for finished, claimed in ((0, 0), (4, 4), (11, 11), (6, 8), (0, 3)):
        out, tail = outputs()
        state = np.zeros(2, np.int64)
        status = np.zeros(n_blocks, np.int64)
        # the helper alone on the first blocks (its counter stops there), into its own arrays
        assert _step._predict_score_blocks(np.zeros(2, np.int64), status[:finished], True, *h,
                                           *head, *tail)
        assert (status[:finished] == _step._COPIED).all()
        state[0] = claimed  # blocks finished..claimed-1: claimed, never computed
        assert _step._predict_score_blocks(state, status, False, *h, *head, *tail)
        for a, b in zip(out, serial, strict=True):
            np.testing.assert_array_equal(a, b)
        assert (status[finished:claimed] == _step._TAKEN).all()
        assert (status[claimed:] == _step._OWN).all()


def test_a_helper_block_the_caller_took_over_is_not_copied():
    """The helper, finishing a block the caller took over, leaves the outputs alone."""
    from lmplace.localization import _step

    n = 3 * _step.BLOCK_PARTICLES
    head, outputs, serial = _block_inputs(n, seed=4)
    h = (np.empty((_step.BLOCK_PARTICLES, 3)), np.empty((_step.BLOCK_PARTICLES, 3)),
         np.empty(_step.BLOCK_PARTICLES), np.empty(_step.BLOCK_PARTICLES))
    out, tail = outputs()
    for a in out:
        a.fill(-7.0)
    status = np.full(3, _step._TAKEN, np.int64)
    assert _step._predict_score_blocks(np.zeros(2, np.int64), status, True, *h, *head, *tail)
    assert all((a == -7.0).all() for a in out) and (status == _step._TAKEN).all()
    np.testing.assert_array_equal(h[2], serial[2][-_step.BLOCK_PARTICLES:])
    np.testing.assert_array_equal(h[3], serial[3][-_step.BLOCK_PARTICLES:])


@pytest.mark.skipif(numba.get_num_threads() < 2, reason="needs two numba threads")
def test_steps_from_several_threads_share_the_helper(unique_room, sensor, monkeypatch):
    """Filters stepped from four Python threads at once (one helper between them) give the
    bits of the same filters stepped one after the other."""
    import threading

    from lmplace.localization import _step

    monkeypatch.setattr(_step, "PARALLEL_MIN_PARTICLES", 0)
    traj = random_trajectories(unique_room, sensor, (), 1, 5, seed=3)[0]

    def run(seed, out):
        filt = MonteCarloLocalizer(unique_room, sensor)
        filt.init_global(900, np.random.default_rng(seed))
        for t in range(1, len(traj)):
            filt.step(traj.odometry[t], traj.scans[t])
        out[seed] = (filt.particles.copy(), filt.log_weights.copy())

    alone: dict = {}
    for seed in range(4):
        run(seed, alone)
    together: dict = {}
    threads = [threading.Thread(target=run, args=(seed, together)) for seed in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for seed in range(4):
        for a, b in zip(together[seed], alone[seed], strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n", [1, 2, 7, 64, 301])
def test_two_pass_beam_sums_equal_the_one_pass_loop(n):
    """The vectorized beam cells then their values, two poses at a time
    (``_step._gather_cells``), give the one-pass loop's sums bit for bit, for odd counts,
    sub-ranges and endpoints on and off the raster (landmark and range beams)."""
    from lmplace.localization import _step

    head, _, _ = _block_inputs(n, seed=n)
    beams, codes, lut, rows, cols = head[15:20]
    rng = np.random.default_rng(n)
    local = np.column_stack([rng.uniform(-20, 80, n), rng.uniform(-20, 70, n),
                             rng.uniform(-4, 4, n)])
    one_pass = np.empty(n)
    _step._gather_coded_serial(local, beams, codes, lut, rows, cols, one_pass)
    assert (one_pass != 0).all()
    for lo, hi in ((0, n), (n // 3, n), (0, max(n - 1, 0))):
        two_pass = np.full(n, np.nan)
        _step._gather_cells(local, lo, hi, beams, codes, lut, rows, cols, two_pass)
        np.testing.assert_array_equal(two_pass[lo:hi], one_pass[lo:hi])
        assert np.isnan(two_pass[:lo]).all() and np.isnan(two_pass[hi:]).all()


def test_scan_beams_equal_beam_batch_of_the_finite_selected_beams():
    from lmplace.localization import _step
    from lmplace.sensing import _kernels as K
    from lmplace.types import Raster, Scan

    rng = np.random.default_rng(8)
    raster = Raster(-1.0, 2.0, 0.3, 0.05, 60, 45)
    table = K.term_tables(rng.uniform(0, 3, raster.shape), rng.uniform(0, 3, raster.shape),
                          sigma_range_m=0.2, sigma_landmark_m=0.4, max_dist_m=2.0)
    ranges = rng.uniform(0.1, 6, 90)
    ranges[[3, 17, 40]] = (np.nan, np.inf, -np.inf)
    scan = Scan(ranges, rng.random(90) < 0.3, np.linspace(-2.0, 2.0, 90))
    for idx in (np.arange(90), np.arange(0, 90, 3), np.array([3, 17]), np.arange(0)):
        got = _step.scan_beams(scan, idx, raster.resolution_m, table)
        keep = idx[np.isfinite(ranges[idx])]
        want = K.beam_batch(raster, table, ranges[keep], scan.bearings_rad[keep],
                            scan.landmark[keep])
        for a, b in zip(got, want, strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)


def test_seeded_systematic_take_equals_the_uniform_of_its_seed():
    from lmplace.localization import _step

    rng = np.random.default_rng(2)
    particles = rng.normal(size=(500, 3))
    w = rng.dirichlet(np.ones(500))
    buffers = _step.StepBuffers()
    for seed in (0, 1, 12345, 2**32 - 1):
        np.testing.assert_array_equal(
            _step.systematic_take_seeded(particles, w, seed, buffers),
            _step.systematic_take(particles, w, legacy_uniforms(seed), buffers))


def test_arrays_a_caller_kept_do_not_change_in_later_steps(unique_room, sensor):
    """The step keeps its moved particles and weights in buffers only when it resamples: the
    particles, log-weights and weights a caller took after a step stay as they were."""
    traj = random_trajectories(unique_room, sensor, (), 1, 6, seed=5)[0]
    for options in ({}, {"resample_interval": 2}, {"resample_neff_ratio": 0.5}):
        filt = MonteCarloLocalizer(unique_room, sensor, **options)
        filt.init_global(800, np.random.default_rng(6))
        kept = []
        for t in range(1, len(traj)):
            filt.step(traj.odometry[t], traj.scans[t])
            arrays = (filt.particles, filt.log_weights, filt.weights)
            kept.append((arrays, [a.copy() for a in arrays]))
        for arrays, copies in kept:
            for a, b in zip(arrays, copies, strict=True):
                np.testing.assert_array_equal(a, b)


def test_small_steps_offer_blocks_while_the_helper_gets_a_core(monkeypatch):
    """From SHARED_MIN_PARTICLES the helper is offered blocks while its share of recent
    blocks is high enough, else one step in _PROBE_EVERY (a timing choice only)."""
    from lmplace.localization import _step

    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    monkeypatch.setattr(_step, "_share", [0.9, 0])
    assert _step.use_threads(_step.SHARED_MIN_PARTICLES)
    assert not _step.use_threads(_step.SHARED_MIN_PARTICLES - 1)
    for _ in range(3):
        _step._record_share(np.zeros(10, np.int64))  # the helper took none
    assert _step._share[0] < _step._MIN_SHARE
    offered = [_step.use_threads(2000) for _ in range(3 * _step._PROBE_EVERY)]
    assert sum(offered) == 3 and offered[_step._PROBE_EVERY - 1]
    assert _step.use_threads(_step.PARALLEL_MIN_PARTICLES)  # always from there
    _step._record_share(np.full(10, _step._COPIED, np.int64))
    assert _step.use_threads(2000)
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    assert not _step.use_threads(10**6)


def test_the_helper_waits_for_the_normals_and_leaves_an_aborted_step():
    from lmplace.localization import _step

    n = 3 * _step.BLOCK_PARTICLES + 5
    head, outputs, serial = _block_inputs(n, seed=9)
    h = (np.empty((_step.BLOCK_PARTICLES, 3)), np.empty((_step.BLOCK_PARTICLES, 3)),
         np.empty(_step.BLOCK_PARTICLES), np.empty(_step.BLOCK_PARTICLES))
    out, tail = outputs()
    status = np.zeros(4, np.int64)
    state = np.array([0, 0, _step._ABORTED], np.int64)
    assert _step._helper_blocks(state, status, *h, *head, *tail)
    assert state[0] == 0 and (status == 0).all()  # claimed nothing
    state[2] = _step._READY
    assert _step._helper_blocks(state, status, *h, *head, *tail)
    assert (status == _step._COPIED).all()
    for a, b in zip(out, serial, strict=True):
        np.testing.assert_array_equal(a, b)


def test_compiled_mean_pose_equals_the_numpy_sums():
    from lmplace.localization import _step
    from lmplace.localization.mcl import _weighted_sum

    rng = np.random.default_rng(12)
    buffers = _step.StepBuffers()
    for n in (1, 7, 128, 129, 2000, 10_001):
        p = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n),
                             rng.uniform(-4, 4, n)])
        for w in (rng.dirichlet(np.ones(n)), np.exp(np.full(n, -math.log(n)))):
            want = np.array([_weighted_sum(w, p[:, 0]), _weighted_sum(w, p[:, 1]),
                             math.atan2(_weighted_sum(w, np.sin(p[:, 2])),
                                        _weighted_sum(w, np.cos(p[:, 2])))])
            np.testing.assert_array_equal(_step.mean_pose(p, w, buffers), want)
