"""nav2_amcl parity: each part of ``--amcl-params`` / ``--preset amcl`` against a direct
transcription of nav2's formula (nav2_amcl: motion_model/differential_motion_model.cpp,
omni_motion_model.cpp, sensors/laser/likelihood_field_model*.cpp, amcl_node.cpp's
shouldUpdateFilter, pf/pf.c and pf/pf_kdtree.c), on recorded increments and scans of the shared
CARMEN logs (skipped when absent) and on synthetic ones that reverse and turn in place.

The transcriptions below are written in nav2's terms (odometry-frame deltas, per-sample loops,
``angle_diff``), deliberately plain; the noise-free parts are compared exactly (to rounding),
the sampled poses with the very same standard normal draws.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from lmplace.geometry import compose_pose
from lmplace.localization.amcl import (
    cluster_estimate,
    nav2_filter_semantics,
    nav2_update_indices,
    particle_clusters,
)
from lmplace.localization.mcl import MonteCarloLocalizer
from lmplace.localization.motion import (
    nav2_differential_parts,
    sample_nav2_differential,
    sample_nav2_omni,
    standard_normal,
)
from lmplace.localization.presets import preset_options
from lmplace.localization.trials import update_indices
from lmplace.types import Scan

# -- nav2, transcribed ---------------------------------------------------------------------------


def nav2_normalize(z):
    return math.atan2(math.sin(z), math.cos(z))


def nav2_angle_diff(a, b):
    a, b = nav2_normalize(a), nav2_normalize(b)
    d1 = a - b
    d2 = 2 * math.pi - abs(d1)
    if d1 > 0:
        d2 *= -1.0
    return d1 if abs(d1) < abs(d2) else d2


def nav2_diff_odometry_update(samples, pose, delta, alphas, gauss):
    """DifferentialMotionModel::odometryUpdate; ``gauss[j][i]`` is the i-th sample's j-th
    ``pf_ran_gaussian`` draw divided by its sigma. Returns the new samples and the parts."""
    a1, a2, a3, a4 = alphas
    old_pose = (pose[0] - delta[0], pose[1] - delta[1], pose[2] - delta[2])
    if math.sqrt(delta[1] * delta[1] + delta[0] * delta[0]) < 0.01:
        rot1 = 0.0
    else:
        rot1 = nav2_angle_diff(math.atan2(delta[1], delta[0]), old_pose[2])
    trans = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1])
    rot2 = nav2_angle_diff(delta[2], rot1)
    rot1_noise = min(abs(nav2_angle_diff(rot1, 0.0)), abs(nav2_angle_diff(rot1, math.pi)))
    rot2_noise = min(abs(nav2_angle_diff(rot2, 0.0)), abs(nav2_angle_diff(rot2, math.pi)))
    s1 = math.sqrt(a1 * rot1_noise * rot1_noise + a2 * trans * trans)
    st = math.sqrt(a3 * trans * trans + a4 * rot1_noise * rot1_noise
                   + a4 * rot2_noise * rot2_noise)
    s2 = math.sqrt(a1 * rot2_noise * rot2_noise + a2 * trans * trans)
    out = []
    for i, (x, y, th) in enumerate(samples):
        rot1_hat = nav2_angle_diff(rot1, s1 * gauss[0][i])
        trans_hat = trans - st * gauss[1][i]
        rot2_hat = nav2_angle_diff(rot2, s2 * gauss[2][i])
        out.append((x + trans_hat * math.cos(th + rot1_hat),
                    y + trans_hat * math.sin(th + rot1_hat), th + rot1_hat + rot2_hat))
    return np.array(out), (rot1, trans, rot2, s1, st, s2)


def nav2_omni_odometry_update(samples, pose, delta, alphas, alpha5, gauss):
    """OmniMotionModel::odometryUpdate (same convention for ``gauss``)."""
    a1, a2, a3, a4 = alphas
    old_pose = (pose[0] - delta[0], pose[1] - delta[1], pose[2] - delta[2])
    trans = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1])
    rot = delta[2]
    st = math.sqrt(a3 * trans * trans + a4 * rot * rot)
    sr = math.sqrt(a1 * rot * rot + a2 * trans * trans)
    ss = math.sqrt(a4 * rot * rot + alpha5 * trans * trans)
    out = []
    for i, (x, y, th) in enumerate(samples):
        bearing = nav2_angle_diff(math.atan2(delta[1], delta[0]), old_pose[2]) + th
        cs, sn = math.cos(bearing), math.sin(bearing)
        trans_hat = trans + st * gauss[0][i]
        rot_hat = rot + sr * gauss[1][i]
        strafe_hat = 0 + ss * gauss[2][i]
        out.append((x + (trans_hat * cs + strafe_hat * sn),
                    y + (trans_hat * sn - strafe_hat * cs), th + rot_hat))
    return np.array(out)


def nav2_delta(prev_odom, odom):
    """amcl_node's delta: the odometry-frame difference, heading by angle_diff."""
    return (odom[0] - prev_odom[0], odom[1] - prev_odom[1],
            nav2_angle_diff(odom[2], prev_odom[2]))


def nav2_should_update(odom_poses, d_thresh, a_thresh):
    """amcl_node's laserReceived / shouldUpdateFilter over a sequence of odometry poses."""
    keep = [0]
    pf_odom_pose = odom_poses[0]
    for k in range(1, len(odom_poses)):
        delta = nav2_delta(pf_odom_pose, odom_poses[k])
        if abs(delta[0]) > d_thresh or abs(delta[1]) > d_thresh or abs(delta[2]) > a_thresh:
            keep.append(k)
            pf_odom_pose = odom_poses[k]
    return keep


def nav2_beams(ranges, max_beams, range_min, range_max, prob):
    """The beams nav2's sensorFunction integrates (likelihood_field or _prob, no beam skip):
    readings <= range_min become range_max; readings >= range_max and NaN are skipped."""
    n = len(ranges)
    step = math.ceil(n / float(max_beams)) if prob else (n - 1) // (max_beams - 1)
    step = max(step, 1)
    used = []
    for i in range(0, n, step):
        r = ranges[i]
        if r <= range_min:
            r = range_max
        if r >= range_max or r != r:
            continue
        used.append(i)
    return used


def nav2_sensor_function(ranges, bearings, pose, occ_dist, cell_of, z_hit, z_rand, sigma_hit,
                         max_occ_dist, range_max, beams, prob):
    """log of the weight factor of one sample: LikelihoodFieldModel (``1 + Σ pz³``) or
    LikelihoodFieldModelProb (``Π pz``), with lmplace's cell lookup ``cell_of``."""
    z_hit_denom = 2 * sigma_hit * sigma_hit
    z_rand_mult = 1.0 / range_max
    p, log_p = 1.0, 0.0
    for i in beams:
        r, b = ranges[i], bearings[i]
        hx = pose[0] + r * math.cos(pose[2] + b)
        hy = pose[1] + r * math.sin(pose[2] + b)
        cell = cell_of(hx, hy)
        z = max_occ_dist if cell is None else min(occ_dist[cell], max_occ_dist)
        pz = z_hit * math.exp(-(z * z) / z_hit_denom) + z_rand * z_rand_mult
        p += pz * pz * pz
        log_p += math.log(pz)
    return log_p if prob else math.log(p)


def nav2_cluster_estimate(samples, weights, size=(0.5, 0.5, 10 * math.pi / 180)):
    """pf_kdtree_cluster (connected occupied bins, 26-neighbourhood) + pf_cluster_stats +
    getMaxWeightHyp: the mean of the heaviest cluster."""
    keys = [tuple(int(math.floor(s[j] / size[j])) for j in range(3)) for s in samples]
    label = dict.fromkeys(keys, -1)
    n_clusters = 0
    for key in list(label):
        if label[key] >= 0:
            continue
        label[key] = n_clusters
        queue = deque([key])
        while queue:
            k = queue.popleft()
            for i in range(27):
                nk = (k[0] + i // 9 - 1, k[1] + (i % 9) // 3 - 1, k[2] + (i % 9) % 3 - 1)
                if nk in label and label[nk] < 0:
                    label[nk] = n_clusters
                    queue.append(nk)
        n_clusters += 1
    w = [0.0] * n_clusters
    m = [[0.0] * 4 for _ in range(n_clusters)]
    for s, wt, k in zip(samples, weights, keys, strict=True):
        c = label[k]
        w[c] += wt
        m[c][0] += wt * s[0]
        m[c][1] += wt * s[1]
        m[c][2] += wt * math.cos(s[2])
        m[c][3] += wt * math.sin(s[2])
    best, max_weight = -1, 0.0
    for c in range(n_clusters):
        if w[c] > max_weight:
            best, max_weight = c, w[c]
    c = best
    return np.array([m[c][0] / w[c], m[c][1] / w[c], math.atan2(m[c][3], m[c][2])]), n_clusters


# -- recorded and synthetic increments -----------------------------------------------------------

ALPHAS = (0.2, 0.2, 0.2, 0.2)

#: Reversing, in-place and near-in-place steps, diagonals (robot frame: dx, dy, dtheta).
SYNTHETIC = np.array([
    [-0.3, 0.0, 0.0], [-0.25, 0.02, 0.1], [-0.2, -0.05, -0.3], [0.0, 0.0, 0.8],
    [0.004, 0.003, -1.2], [0.009, -0.002, 0.4], [0.0101, 0.0, 0.2], [0.3, 0.3, 0.0],
    [0.5, -0.1, 3.0], [0.2, 0.0, -3.1], [-0.001, 0.0, math.pi / 2], [0.7, 0.05, 0.05],
])


@pytest.fixture(scope="module")
def intel_log(shared_data):
    from lmplace.maps.carmen import read_carmen_log

    return read_carmen_log(shared_data / "logs" / "intel-corrected.log.gz")


@pytest.fixture(scope="module")
def recorded_increments(intel_log):
    """Intel's per-scan increments and those composed between AMCL's updates (reversals,
    in-place turns and long steps)."""
    idx = update_indices(intel_log.odometry, 0.25, math.degrees(0.2))
    from lmplace.localization.trials import composed_odometry

    return np.vstack([intel_log.odometry[1:], composed_odometry(intel_log.odometry, idx)[1:]])


def odometry_frame(increments, start=(1.5, -2.0, 0.7)):
    """Odometry-frame poses chained from robot-frame increments (what a bag's /odom gives)."""
    poses = [np.asarray(start, dtype=np.float64)]
    for u in increments:
        poses.append(compose_pose(poses[-1], u))
    return np.array(poses)


def same_heading(a, b):
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


# -- 1, 2: the differential motion model ---------------------------------------------------------

def _check_differential(increments, n=64, seed=3):
    odom = odometry_frame(increments)
    rng = np.random.default_rng(seed)
    samples = np.column_stack([rng.normal(0, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    for k in range(1, len(odom)):
        delta = nav2_delta(odom[k - 1], odom[k])
        gauss = standard_normal(np.random.default_rng([seed, k]), (3, n))
        want, parts = nav2_diff_odometry_update(samples, odom[k], delta, ALPHAS, gauss)
        got_parts = nav2_differential_parts(increments[k - 1], ALPHAS)
        # rot1 and rot2 are angles: nav2's angle_diff may return +pi where lmplace has -pi
        assert same_heading(got_parts[0], parts[0]) < 1e-9
        assert same_heading(got_parts[2], parts[2]) < 1e-9
        np.testing.assert_allclose(got_parts[1], parts[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got_parts[3:], parts[3:], rtol=1e-9, atol=1e-12)
        got = sample_nav2_differential(samples, increments[k - 1],
                                       np.random.default_rng([seed, k]), ALPHAS)
        np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=1e-9)
        assert same_heading(got[:, 2], want[:, 2]).max() < 1e-9


def test_differential_model_equals_nav2_on_synthetic_steps():
    _check_differential(SYNTHETIC)


def test_differential_model_equals_nav2_on_recorded_increments(recorded_increments):
    _check_differential(recorded_increments[::7])


def test_backward_step_gets_the_forward_noise():
    """Issue item 1: a 0.3 m backward step at alpha 0.2 gets sigma 0.134 (rot1) and 0.134
    (trans), as a forward one, not lmplace's 1.41 rad / 1.99 m of Thrun's model."""
    back = nav2_differential_parts(np.array([-0.3, 0.0, 0.0]), ALPHAS)
    fwd = nav2_differential_parts(np.array([0.3, 0.0, 0.0]), ALPHAS)
    assert back[3:] == pytest.approx(fwd[3:])
    assert back[3] == pytest.approx(math.sqrt(0.2) * 0.3)
    assert back[4] == pytest.approx(math.sqrt(0.2) * 0.3)
    from lmplace.localization.motion import decompose, motion_std

    s1, st, _ = motion_std(*decompose(np.array([-0.3, 0.0, 0.0])), ALPHAS)
    assert float(s1) > 1.4 and float(st) > 1.9  # Thrun's model, kept for the other presets


def test_in_place_turns_have_no_first_rotation(recorded_increments):
    """Issue item 2: below 1 cm of translation nav2 takes rot1 = 0."""
    u = np.vstack([SYNTHETIC, recorded_increments])
    small = np.hypot(u[:, 0], u[:, 1]) < 0.01
    assert small.sum() >= 4
    for inc in u[small]:
        rot1, trans, rot2, *_ = nav2_differential_parts(inc, ALPHAS)
        assert rot1 == 0.0 and rot2 == pytest.approx(float(nav2_normalize(inc[2])), abs=1e-12)


def test_omni_model_equals_nav2():
    increments = SYNTHETIC
    odom = odometry_frame(increments)
    n, seed = 48, 5
    rng = np.random.default_rng(seed)
    samples = np.column_stack([rng.normal(0, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    for k in range(1, len(odom)):
        if np.hypot(*increments[k - 1, :2]) == 0.0:
            # nav2's bearing of a zero translation is atan2(0, 0) minus the odometry heading:
            # it only orients the noise, and lmplace (robot-frame increments) takes 0
            continue
        delta = nav2_delta(odom[k - 1], odom[k])
        gauss = standard_normal(np.random.default_rng([seed, k]), (3, n))
        want = nav2_omni_odometry_update(samples, odom[k], delta, ALPHAS, 0.3, gauss)
        got = sample_nav2_omni(samples, increments[k - 1], np.random.default_rng([seed, k]),
                               ALPHAS, 0.3)
        np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=1e-9)
        assert same_heading(got[:, 2], want[:, 2]).max() < 1e-9


def test_noise_free_models_follow_the_odometry():
    poses = np.array([[0.5, -1.0, 0.3], [2.0, 2.0, -2.9]])
    for u in SYNTHETIC:
        want = compose_pose(poses, np.broadcast_to(u, poses.shape))
        trans = math.hypot(u[0], u[1])
        # below 1 cm nav2's differential model drives along the heading (rot1 = 0)
        near = 2.0 * trans if trans < 0.01 else 1e-12
        for got, atol in (
                (sample_nav2_differential(poses, u, np.random.default_rng(0), (0,) * 4), near),
                (sample_nav2_omni(poses, u, np.random.default_rng(0), (0,) * 4, 0.0), 1e-12)):
            np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=atol)
            assert same_heading(got[:, 2], want[:, 2]).max() < 1e-12


# -- 3, 4: beams and the likelihood-field models -------------------------------------------------

def _scans(log, every):
    for k in range(0, len(log), every):
        yield k, np.asarray(log.ranges[k], dtype=np.float64)


@pytest.mark.parametrize("prob", [False, True], ids=["likelihood_field", "prob"])
@pytest.mark.parametrize("max_beams, min_range", [(60, 0.0), (30, 0.5), (2, 0.0), (500, 0.0)])
def test_beam_rule_equals_nav2_on_real_scans(shared_data, intel_log, unique_room, sensor, prob,
                                             max_beams, min_range):
    from lmplace.maps.carmen import read_carmen_log

    mcl = MonteCarloLocalizer(unique_room, sensor, max_beams=max_beams, max_range_m=10.0,
                              min_range_m=min_range or None,
                              beam_rule="nav2-prob" if prob else "nav2")
    logs = [intel_log]
    if max_beams == 60:
        logs.append(read_carmen_log(shared_data / "logs" / "freiburg-079-corrected.log.gz"))
    for log in logs:
        for _, r in _scans(log, 37):
            scan = Scan(r, np.zeros(len(r), bool), log.bearings_rad)
            want = nav2_beams(list(r), max_beams, min_range, 10.0, prob)
            assert mcl.select_beams(scan).tolist() == want


def test_beam_rule_keeps_the_stride_where_returns_are_missing(unique_room, sensor):
    """Issue item 3: with many no-return beams nav2 keeps fewer beams than max_beams (its stride
    is fixed by the scan's size); the spread rule picks max_beams among the valid ones."""
    r = np.full(181, np.inf)
    r[:60] = 3.0
    scan = Scan(r, np.zeros(181, bool), np.linspace(-np.pi / 2, np.pi / 2, 181))
    nav2 = MonteCarloLocalizer(unique_room, sensor, max_beams=60, beam_rule="nav2")
    spread = MonteCarloLocalizer(unique_room, sensor, max_beams=60)
    assert len(nav2.select_beams(scan)) == 20 and len(spread.select_beams(scan)) == 60


@pytest.fixture(scope="module")
def intel_map(shared_data):
    from lmplace.maps import load_map

    return load_map(shared_data / "maps" / "intel" / "intel_res0.05.yaml")


@pytest.mark.parametrize("laser_model", ["likelihood_field", "likelihood_field_prob"])
def test_likelihood_models_equal_nav2_on_real_scans(intel_map, intel_log, laser_model):
    """Issue item 4: likelihood_field_prob is Σ log(z_hit·exp(−d²/2σ²) + z_rand/range_max),
    the hit term without the Gaussian's normalizer, on nav2's ⌈n/max_beams⌉ beams;
    likelihood_field is log(1 + Σ p³) on the ⌊(n−1)/(max_beams−1)⌋ beams."""
    from lmplace.maps.carmen import MapTransform
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    log = intel_log.transformed(MapTransform(10.86, 23.16, -2.9))
    sigma, max_dist, range_max, z_hit, z_rand = 0.2, 2.0, 30.0, 0.5, 0.5
    sensor = LikelihoodFieldSensor(n_beams=log.n_beams, fov_deg=180.0, max_range_m=range_max,
                                   sigma_range_m=sigma, sigma_landmark_m=sigma,
                                   max_dist_m=max_dist)
    opts = {**nav2_filter_semantics(laser_model), "z_hit": z_hit, "z_rand": z_rand,
            "max_beams": 60, "max_range_m": range_max}
    opts.pop("motion_model"), opts.pop("estimate")
    mcl = MonteCarloLocalizer(intel_map, sensor, **opts)
    grid = intel_map.distance_grid(working=False)
    raster, occ = grid.raster, grid.obstacle_m

    def cell_of(x, y):
        lx, ly = raster.to_local(np.array([x, y])) / raster.resolution_m
        col, row = int(math.floor(lx)), int(math.floor(ly))
        if 0 <= row < raster.rows and 0 <= col < raster.cols:
            return row, col
        return None

    prob = laser_model == "likelihood_field_prob"
    rng = np.random.default_rng(11)
    for k in range(0, len(log), 113):
        poses = log.poses[k] + rng.normal(0, [0.3, 0.3, 0.1], (12, 3))
        r = np.asarray(log.ranges[k], dtype=np.float64)
        scan = Scan(r, np.zeros(len(r), bool), log.bearings_rad)
        beams = nav2_beams(list(r), 60, 0.0, range_max, prob)
        want = [nav2_sensor_function(r, log.bearings_rad, p, occ, cell_of, z_hit, z_rand, sigma,
                                     max_dist, range_max, beams, prob) for p in poses]
        np.testing.assert_allclose(mcl.scan_log_likelihood(scan, poses), want, rtol=1e-12,
                                   atol=1e-12)


def test_prob_model_weighs_z_rand_as_nav2(unique_room):
    """The old mapping (``product`` with the Gaussian's normalizer) halves z_rand's relative
    weight at sigma 0.2; ``amcl-prob`` does not: a beam far from every wall scores
    log(z_hit·e^(−d_max²/2σ²) + z_rand/r_max) exactly."""
    from lmplace.sensing._kernels import beam_value

    v = beam_value(5.0, 0.2, 2.0, z_hit=0.5, z_rand=0.5, max_range_m=10.0,
                   combination="amcl-prob")
    assert float(v) == pytest.approx(math.log(0.5 * math.exp(-4.0 / 0.08) + 0.05), rel=1e-12)
    hit = beam_value(0.0, 0.2, 2.0, z_hit=0.5, z_rand=0.5, max_range_m=10.0,
                     combination="amcl-prob")
    assert float(hit) == pytest.approx(math.log(0.55), rel=1e-12)


# -- 5: the update trigger -----------------------------------------------------------------------

def test_update_trigger_equals_nav2(intel_log):
    """Issue item 5: |Δx| or |Δy| > d on the odometry frame's axes, or |Δθ| > a."""
    cases = [(intel_log.odometry, 0.25, 0.2), (intel_log.odometry, 0.5, 0.5)]
    diag = np.tile([0.05, 0.0, 0.0], (80, 1))  # straight along 45 deg in the odometry frame
    cases += [(np.vstack([np.zeros(3), diag]), 0.25, 0.2),
              (np.vstack([np.zeros(3), SYNTHETIC, SYNTHETIC[::-1]]), 0.2, 0.3)]
    for increments, d, a in cases:
        start = (0.0, 0.0, math.pi / 4)
        odom = odometry_frame(increments[1:], start)
        got = nav2_update_indices(increments, d, a, start_heading_rad=start[2])
        assert got.tolist() == nav2_should_update(odom, d, a)
    # on the diagonal nav2 waits until x or y alone passes d: 0.25/cos 45° ≈ 0.354 m
    got = nav2_update_indices(np.vstack([np.zeros(3), diag]), 0.25, 0.2, math.pi / 4)
    euclid = update_indices(np.vstack([np.zeros(3), diag]), 0.25, math.degrees(0.2))
    assert len(got) < len(euclid)


def test_amcl_trials_use_the_nav2_trigger(intel_log, unique_room, sensor):
    from lmplace.localization.trials import log_update_indices

    assert preset_options("amcl", "tracking")["motion_model"] == "nav2-differential"
    log = intel_log.slice(0, 200)
    got = log_update_indices(log, 0.25, math.degrees(0.2), "nav2")
    want = nav2_should_update(odometry_frame(log.odometry[1:], (0, 0, log.odom_poses[0, 2])),
                              0.25, 0.2)
    assert got.tolist() == want


# -- 6: the estimate -----------------------------------------------------------------------------

def _clouds():
    rng = np.random.default_rng(2)
    blobs = [((0.0, 0.0, 0.3), 300), ((4.0, 1.0, -1.0), 600), ((0.7, 0.2, 0.35), 200),
             ((9.0, 9.0, 2.0), 50)]
    p = np.vstack([rng.normal(c, (0.15, 0.15, 0.05), (n, 3)) for c, n in blobs])
    yield p, np.full(len(p), 1.0 / len(p))
    w = rng.uniform(0.1, 1.0, len(p))
    w[:300] *= 4.0  # the first cluster (blobs 1 and 3) heaviest by weight, blob 2 by count
    yield p, w / w.sum()
    q = np.column_stack([rng.uniform(0, 20, 3000), rng.uniform(0, 10, 3000),
                         rng.uniform(-3.0, 3.0, 3000)])  # a global-localization cloud
    yield q, np.full(len(q), 1.0 / len(q))


def test_cluster_estimate_equals_nav2():
    for p, w in _clouds():
        want, n_clusters = nav2_cluster_estimate(p, w)
        assert len(np.unique(particle_clusters(p, cyclic_heading=False))) == n_clusters
        labels = particle_clusters(p, cyclic_heading=False)
        best = np.argmax(np.bincount(labels, weights=w))
        m = labels == best
        got = np.array([w[m] @ p[m, 0] / w[m].sum(), w[m] @ p[m, 1] / w[m].sum(),
                        math.atan2(w[m] @ np.sin(p[m, 2]), w[m] @ np.cos(p[m, 2]))])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        if np.all(np.abs(p[:, 2]) < 3.0):  # away from ±pi the cyclic bins change nothing
            np.testing.assert_allclose(cluster_estimate(p, w), want, rtol=1e-12, atol=1e-12)


def test_cluster_estimate_is_not_the_mean_of_a_bimodal_cloud():
    p, w = next(_clouds())
    mean = np.array([w @ p[:, 0], w @ p[:, 1]])
    est = cluster_estimate(p, w)
    assert np.hypot(*(est[:2] - (4.0, 1.0))) < 0.05 and np.hypot(*(mean - (4.0, 1.0))) > 1.0


def test_cluster_across_the_heading_wrap_stays_one():
    """nav2 does not wrap headings, so a cloud around ±pi is one cluster; lmplace wraps them and
    joins the first and last heading bins."""
    rng = np.random.default_rng(4)
    p = rng.normal((1.0, 1.0, math.pi), (0.1, 0.1, 0.05), (400, 3))
    p[:, 2] = (p[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert len(np.unique(particle_clusters(p))) == 1
    est = cluster_estimate(p, np.full(len(p), 1 / len(p)))
    assert np.hypot(est[0] - 1.0, est[1] - 1.0) < 0.03 and abs(abs(est[2]) - math.pi) < 0.02


# -- recovery ------------------------------------------------------------------------------------

def test_recovery_averages_equal_nav2(unique_room, sensor):
    """pf_update_sensor's w_slow / w_fast (w_avg = Σ weight·likelihood / N) and w_diff."""
    alpha_slow, alpha_fast = 0.05, 0.5
    mcl = MonteCarloLocalizer(unique_room, sensor, **preset_options("amcl", "tracking"),
                              recovery_alpha_slow=alpha_slow, recovery_alpha_fast=alpha_fast,
                              resample_interval=1000)
    rng = np.random.default_rng(8)
    pose = np.array([2.0, 2.0, 0.0])
    mcl.init_tracking(pose, np.array([0.3, 0.3, 0.2]), 400, rng)
    w_slow = w_fast = 0.0
    for t in range(6):
        true = pose if t < 3 else pose + (1.5, 0.5, 1.0)  # then a kidnapping: weights drop
        scan = sensor.simulate(unique_room, (), true, rng)
        like = np.exp(mcl.scan_log_likelihood(scan))
        w_avg = float(np.sum(mcl.weights * like)) / len(like)
        w_slow = w_avg if w_slow == 0.0 else w_slow + alpha_slow * (w_avg - w_slow)
        w_fast = w_avg if w_fast == 0.0 else w_fast + alpha_fast * (w_avg - w_fast)
        mcl.step(None, scan)
        assert mcl.recovery_probability == pytest.approx(max(0.0, 1.0 - w_fast / w_slow),
                                                         rel=1e-9, abs=1e-12)
    assert mcl.recovery_probability > 0.05


def test_recovery_draws_random_particles_and_resets(unique_room, sensor):
    mcl = MonteCarloLocalizer(unique_room, sensor, **preset_options("amcl", "tracking"),
                              recovery_alpha_slow=0.01, recovery_alpha_fast=0.9)
    rng = np.random.default_rng(9)
    mcl.init_tracking(np.array([2.0, 2.0, 0.0]), np.array([0.05, 0.05, 0.02]), 1000, rng)
    mcl._log_w_slow, mcl._log_w_fast = 0.0, math.log(0.7)  # w_diff = 0.3
    before = mcl.particles.copy()
    mcl.resample()
    fresh = ~np.isin(mcl.particles[:, 0], before[:, 0])
    assert 0.25 < fresh.mean() < 0.35  # about w_diff of them are uniform free-space poses
    assert np.all(unique_room.is_free(mcl.particles[fresh, :2]))
    assert mcl.recovery_probability == 0.0  # nav2 resets w_slow and w_fast
