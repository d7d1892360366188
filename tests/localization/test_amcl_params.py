"""AMCL parameter files (nav2 and ROS 1) and KLD-sampling particle counts."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lmplace.errors import InputError
from lmplace.localization.amcl import (
    kld_resample_count,
    kld_sample_limit,
    read_amcl_params,
)

NAV2 = Path(__file__).resolve().parents[2] / "examples" / "nav2_params.yaml"


def test_stock_nav2_params_are_read():
    p = read_amcl_params(NAV2)
    assert p.weighting == "amcl"
    assert p.sensor_options() == {"sigma_range_m": 0.2, "sigma_landmark_m": 0.2,
                                  "max_dist_m": 2.0, "max_range_m": 100.0}
    f = p.filter_options()
    assert f["alphas"] == (0.2, 0.2, 0.2, 0.2)
    assert f["z_hit"] == 0.5 and f["z_rand"] == 0.5 and f["max_beams"] == 60
    assert f["kld"] == {"min_particles": 500, "max_particles": 2000, "pf_err": 0.05,
                        "pf_z": 0.99}
    assert f["combination"] == "amcl" and f["temperature"] == 1.0
    assert p.update_thresholds() == pytest.approx((0.25, math.degrees(0.2)))
    assert p.max_particles == 2000
    assert "do_beamskip" in p.unused_line()
    assert "min_range_m" not in f  # -1: none
    assert "base_frame_id" in p.unused and "do_beamskip" in p.unused
    assert "sigma_hit" not in p.unused
    assert "sigma_hit=0.2" in p.summary()


def test_ros1_flat_file_and_prob_model(tmp_path):
    path = tmp_path / "amcl.yaml"
    path.write_text("laser_model_type: likelihood_field_prob\nsigma_hit: 0.1\n"
                    "laser_min_range: 0.3\nmin_particles: 100\nmax_particles: 5000\n")
    p = read_amcl_params(path)
    assert p.weighting == "amcl-prob" and p.filter_options()["combination"] == "amcl-prob"
    assert p.filter_options()["beam_rule"] == "nav2-prob"
    assert p.sensor_options()["sigma_range_m"] == 0.1
    assert p.filter_options()["min_range_m"] == 0.3
    assert p.given == ("laser_model_type", "sigma_hit", "laser_min_range", "min_particles",
                       "max_particles")
    assert p.values["z_hit"] == 0.5  # nav2's default where the file is silent


@pytest.mark.parametrize("text, match", [
    ("laser_model_type: beam\n", "beam.*not installed"),
    ("laser_model_type: magic\n", "expected likelihood_field"),
    ("sigma_hit: -1\n", r"amcl\.sigma_hit"),
    ("sigma_hit: fast\n", r"amcl\.sigma_hit.*expected a number"),
    ("max_beams: 2.5\n", r"amcl\.max_beams.*whole"),
    ("min_particles: 900\nmax_particles: 100\n", "exceeds max_particles"),
    ("z_hit: 0\nz_rand: 0\n", "z_hit \\+ z_rand"),
    ("robot_model_type: nav2_amcl::Magic\n", "OmniMotionModel"),
    ("recovery_alpha_fast: 2\n", r"amcl\.recovery_alpha_fast"),
    ("amcl: [1, 2]\n", "ros__parameters"),
    ("a: [1\n", "not valid YAML"),
])
def test_bad_files_name_the_key(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        read_amcl_params(path)
    assert "bad.yaml" in str(err.value)


def _limit_by_hand(k, err, z):
    b = 2.0 / (9.0 * (k - 1))
    x = 1.0 - b + math.sqrt(b) * z
    return math.ceil((k - 1) / (2.0 * err) * x ** 3)


@pytest.mark.parametrize("k", [2, 3, 10, 101, 1000])
def test_kld_limit_follows_the_formula(k):
    assert kld_sample_limit(k, 0.05, 0.99, 1, 10**9) == _limit_by_hand(k, 0.05, 0.99)
    assert kld_sample_limit(k, 0.05, 0.99, 500, 2000) == min(
        2000, max(500, _limit_by_hand(k, 0.05, 0.99)))
    assert kld_sample_limit(1, 0.05, 0.99, 500, 2000) == 2000


def test_kld_count_shrinks_when_particles_agree():
    rng = np.random.default_rng(0)
    spread = np.column_stack([rng.uniform(0, 50, 5000), rng.uniform(0, 50, 5000),
                              rng.uniform(-np.pi, np.pi, 5000)])
    tight = np.column_stack([rng.normal(10, 0.05, 5000), rng.normal(10, 0.05, 5000),
                             rng.normal(0.0, 0.02, 5000)])
    order = rng.integers(0, 5000, 5000)
    n_spread = kld_resample_count(spread, order, 0.05, 0.99, 500, 5000)
    n_tight = kld_resample_count(tight, order, 0.05, 0.99, 500, 5000)
    assert n_tight == 501 < n_spread  # AMCL stops once the count exceeds the limit (500)
    # a count j is accepted once j exceeds the limit for the bins seen so far (AMCL's loop)
    keys = np.floor(spread[order] / np.array([0.5, 0.5, math.radians(10)])).astype(int)
    seen, j_ref = set(), None
    for j, key in enumerate(map(tuple, keys), start=1):
        seen.add(key)
        if j > kld_sample_limit(len(seen), 0.05, 0.99, 500, 5000):
            j_ref = j
            break
    assert n_spread == (j_ref if j_ref is not None else 5000)
