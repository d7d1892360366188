"""ROS 1 amcl parameter files and ROS 1's own motion models.

ROS 1 amcl (ros-planning/navigation, ``amcl_node.cpp``) names its keys differently from nav2
(``laser_z_hit``, ``odom_alpha1``, ``kld_err``, ``odom_model_type``, ...) and has other
defaults; its ``odom_model_type`` ``diff`` (the default) and ``omni`` are older models than
nav2's: ``AMCLOdom::UpdateAction`` passes the variance expression to ``pf_ran_gaussian`` as its
standard deviation. The transcriptions below are written in ROS 1's terms (odometry-frame
deltas, per-sample loops, ``angle_diff``), deliberately plain, and the sampled poses are compared
with the very same standard normal draws.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_nav2_parity import nav2_angle_diff, odometry_frame, same_heading

from lmplace.errors import InputError
from lmplace.localization.amcl import ROS1_DEFAULTS, read_amcl_params
from lmplace.localization.mcl import MonteCarloLocalizer
from lmplace.localization.motion import (
    nav2_differential_parts,
    ros1_diff_parts,
    sample_ros1_diff,
    sample_ros1_omni,
    standard_normal,
)
from lmplace.localization.trials import update_indices

ROS1 = Path(__file__).resolve().parents[2] / "examples" / "amcl_ros1_params.yaml"
ALPHAS = (0.2, 0.1, 0.3, 0.05)

# -- ROS 1 amcl, transcribed ---------------------------------------------------------------------


# ROS 1's angle_diff (amcl's pf_vector.c / amcl_odom.cpp) is the one nav2 ported unchanged
ros1_angle_diff = nav2_angle_diff


def ros1_update_action(model, samples, pose, delta, alphas, alpha5, gauss):
    """AMCLOdom::UpdateAction for ODOM_MODEL_DIFF / ODOM_MODEL_OMNI; ``gauss[j][i]`` is the
    i-th sample's j-th ``pf_ran_gaussian`` draw divided by the sigma it was given."""
    a1, a2, a3, a4 = alphas
    old_pose = (pose[0] - delta[0], pose[1] - delta[1], pose[2] - delta[2])
    out = []
    if model == "omni":
        trans = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1])
        rot = delta[2]
        trans_sd = a3 * (trans * trans) + a1 * (rot * rot)
        rot_sd = a4 * (rot * rot) + a2 * (trans * trans)
        strafe_sd = a1 * (rot * rot) + alpha5 * (trans * trans)
        for i, (x, y, th) in enumerate(samples):
            bearing = ros1_angle_diff(math.atan2(delta[1], delta[0]), old_pose[2]) + th
            cs, sn = math.cos(bearing), math.sin(bearing)
            trans_hat = trans + trans_sd * gauss[0][i]
            rot_hat = rot + rot_sd * gauss[1][i]
            strafe_hat = 0 + strafe_sd * gauss[2][i]
            out.append((x + (trans_hat * cs + strafe_hat * sn),
                        y + (trans_hat * sn - strafe_hat * cs), th + rot_hat))
        return np.array(out), (trans_sd, rot_sd, strafe_sd)
    if math.sqrt(delta[1] * delta[1] + delta[0] * delta[0]) < 0.01:
        rot1 = 0.0
    else:
        rot1 = ros1_angle_diff(math.atan2(delta[1], delta[0]), old_pose[2])
    trans = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1])
    rot2 = ros1_angle_diff(delta[2], rot1)
    rot1_noise = min(abs(ros1_angle_diff(rot1, 0.0)), abs(ros1_angle_diff(rot1, math.pi)))
    rot2_noise = min(abs(ros1_angle_diff(rot2, 0.0)), abs(ros1_angle_diff(rot2, math.pi)))
    s1 = a1 * rot1_noise * rot1_noise + a2 * trans * trans
    st = a3 * trans * trans + a4 * rot1_noise * rot1_noise + a4 * rot2_noise * rot2_noise
    s2 = a1 * rot2_noise * rot2_noise + a2 * trans * trans
    for i, (x, y, th) in enumerate(samples):
        rot1_hat = ros1_angle_diff(rot1, s1 * gauss[0][i])
        trans_hat = trans - st * gauss[1][i]
        rot2_hat = ros1_angle_diff(rot2, s2 * gauss[2][i])
        out.append((x + trans_hat * math.cos(th + rot1_hat),
                    y + trans_hat * math.sin(th + rot1_hat), th + rot1_hat + rot2_hat))
    return np.array(out), (s1, st, s2)


# -- increments ----------------------------------------------------------------------------------

#: Reversing, in-place, near-in-place, diagonal and long steps (robot frame: dx, dy, dtheta).
SYNTHETIC = np.array([
    [-0.3, 0.0, 0.0], [-0.25, 0.02, 0.1], [-0.2, -0.05, -0.3], [0.0, 0.0, 0.8],
    [0.004, 0.003, -1.2], [0.009, -0.002, 0.4], [0.0101, 0.0, 0.2], [0.3, 0.3, 0.0],
    [0.5, -0.1, 3.0], [0.2, 0.0, -3.1], [1.2, 0.05, 0.05], [0.7, -0.4, 0.6],
])


@pytest.fixture(scope="module")
def recorded_increments(shared_data):
    """Intel's increments composed between ROS 1's default updates (0.2 m, pi/6)."""
    from lmplace.localization.trials import composed_odometry
    from lmplace.maps.carmen import read_carmen_log

    log = read_carmen_log(shared_data / "logs" / "intel-corrected.log.gz")
    idx = update_indices(log.odometry, 0.2, 30.0)
    return np.vstack([log.odometry[1:400:5], composed_odometry(log.odometry, idx)[1:400:3]])


def _check(model, increments, n=40, seed=7, alpha5=0.25):
    odom = odometry_frame(increments)
    rng = np.random.default_rng(seed)
    samples = np.column_stack([rng.normal(0, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    checked = 0
    for k in range(1, len(odom)):
        u = increments[k - 1]
        if model == "omni" and np.hypot(u[0], u[1]) == 0.0:
            continue  # the bearing of no translation only orients zero-size noise (nav2 test)
        delta = (odom[k][0] - odom[k - 1][0], odom[k][1] - odom[k - 1][1],
                 ros1_angle_diff(odom[k][2], odom[k - 1][2]))
        gauss = standard_normal(np.random.default_rng([seed, k]), (3, n))
        want, _ = ros1_update_action(model, samples, odom[k], delta, ALPHAS, alpha5, gauss)
        if model == "diff":
            got = sample_ros1_diff(samples, u, np.random.default_rng([seed, k]), ALPHAS)
        else:
            got = sample_ros1_omni(samples, u, np.random.default_rng([seed, k]), ALPHAS, alpha5)
        np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=1e-9)
        assert same_heading(got[:, 2], want[:, 2]).max() < 1e-9
        checked += 1
    assert checked >= 0.9 * len(increments)


@pytest.mark.parametrize("model", ["diff", "omni"])
def test_ros1_models_equal_ros1_on_synthetic_steps(model):
    _check(model, SYNTHETIC)


@pytest.mark.parametrize("model", ["diff", "omni"])
def test_ros1_models_equal_ros1_on_recorded_increments(model, recorded_increments):
    _check(model, recorded_increments)


def test_ros1_diff_is_the_uncorrected_model():
    """``diff``'s spread is the variance expression: sigma_trans of a 1 m step at alpha3 0.2 is
    0.2 m (``diff-corrected``, nav2's: 0.447 m), of a 0.2 m step 0.008 m (0.089 m)."""
    a = (0.2, 0.2, 0.2, 0.2)
    for step, want, corrected in ((1.0, 0.2, math.sqrt(0.2)), (0.2, 0.008, math.sqrt(0.008))):
        old = ros1_diff_parts(np.array([step, 0.0, 0.0]), a)
        new = nav2_differential_parts(np.array([step, 0.0, 0.0]), a)
        assert old[:3] == new[:3]
        assert old[4] == pytest.approx(want) and new[4] == pytest.approx(corrected)


def test_filter_runs_the_ros1_model(unique_room, sensor):
    """``motion_model = "ros1-diff"`` moves the particles as :func:`sample_ros1_diff`."""
    loc = MonteCarloLocalizer(unique_room, sensor, motion_model="ros1-diff",
                              alphas=(0.2, 0.2, 0.2, 0.2))
    loc.init_tracking(np.array([2.0, 2.0, 0.3]), np.array([0.1, 0.1, 0.05]), 30,
                      np.random.default_rng(4))
    before = loc.particles.copy()
    rng = np.random.default_rng(4)
    rng.standard_normal((30, 3))  # the draws of init_tracking
    loc.predict(np.array([0.6, 0.1, 0.2]))
    want = sample_ros1_diff(before, np.array([0.6, 0.1, 0.2]), rng, (0.2, 0.2, 0.2, 0.2))
    np.testing.assert_array_equal(loc.particles, want)


# -- the parameter file --------------------------------------------------------------------------

def test_ros1_example_file_maps_every_key():
    p = read_amcl_params(ROS1)
    assert p.dialect == "ros1"
    f = p.filter_options()
    assert f["motion_model"] == "ros1-diff" and f["beam_rule"] == "nav2"
    assert f["estimate"] == "cluster" and f["combination"] == "amcl"
    assert f["z_hit"] == 0.95 and f["z_rand"] == 0.05 and f["max_beams"] == 30
    assert f["alphas"] == (0.2, 0.2, 0.2, 0.2) and f["alpha5"] == 0.2
    assert f["kld"] == {"min_particles": 100, "max_particles": 5000, "pf_err": 0.01,
                        "pf_z": 0.99}
    assert f["resample_interval"] == 2
    assert (f["recovery_alpha_slow"], f["recovery_alpha_fast"]) == (0.001, 0.1)
    assert p.update_thresholds() == pytest.approx((0.2, 30.0))
    assert p.sensor_options() == {"sigma_range_m": 0.2, "sigma_landmark_m": 0.2,
                                  "max_dist_m": 2.0}  # laser_max_range -1: the scan's own
    assert "laser_lambda_short" in p.unused and "laser_z_hit" not in p.unused
    assert "ROS 1" in p.summary()
    # every key of the file that ROS 1's defaults hold is at its default
    for key, value in ROS1_DEFAULTS.items():
        assert p.values[key] == pytest.approx(value) if isinstance(value, float) \
            else p.values[key] == value


@pytest.mark.parametrize("name, model", [("diff", "ros1-diff"), ("omni", "ros1-omni"),
                                         ("diff-corrected", "nav2-differential"),
                                         ("omni-corrected", "nav2-omni")])
def test_ros1_model_names(tmp_path, name, model):
    path = tmp_path / "amcl.yaml"
    path.write_text(f"odom_model_type: {name}\nodom_alpha5: 0.4\n")
    f = read_amcl_params(path).filter_options()
    assert f["motion_model"] == model and f["alpha5"] == 0.4


def test_ros1_defaults_fill_a_partial_ros1_file(tmp_path):
    path = tmp_path / "amcl.yaml"
    path.write_text("amcl:\n  laser_z_hit: 0.8\n  laser_z_rand: 0.2\n  update_min_d: 0.1\n")
    p = read_amcl_params(path)
    assert p.dialect == "ros1" and p.given == ("z_hit", "z_rand", "update_min_d")
    f = p.filter_options()
    assert (f["z_hit"], f["z_rand"], f["max_beams"]) == (0.8, 0.2, 30)
    assert f["motion_model"] == "ros1-diff" and f["kld"]["max_particles"] == 5000
    assert p.update_thresholds() == pytest.approx((0.1, 30.0))


@pytest.mark.parametrize("text, match", [
    ("laser_z_hit: 0.9\nz_rand: 0.1\n", r"amcl\.laser_z_hit: .*mixes ROS 1.*'z_rand'"),
    ("amcl:\n  ros__parameters:\n    odom_alpha1: 0.2\n", r"ros__parameters"),
    ("odom_model_type: tank\n", r"amcl\.odom_model_type: .*diff-corrected"),
    ("odom_alpha3: -0.1\n", r"amcl\.odom_alpha3: expected a number >= 0"),
    ("laser_max_beams: 1.5\n", r"amcl\.laser_max_beams: expected a whole number"),
    ("kld_err: 0\n", r"amcl\.kld_err: expected a number in"),
    ("laser_z_hit: 0\nlaser_z_rand: 0\n", r"amcl\.laser_z_hit: z_hit \+ z_rand"),
    ("laser_sigma_hit: [1]\n", r"amcl\.laser_sigma_hit: expected a number"),
    ("odom_model_type: [diff]\n", r"amcl\.odom_model_type: expected a string"),
])
def test_bad_ros1_files_name_the_ros1_key(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        read_amcl_params(path)
    assert "bad.yaml" in str(err.value)
