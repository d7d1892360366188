"""The feed of ``benchmarks/nav2_reference/replay.py`` (nav2_amcl's own filter code replaying a
log, docs/localization.md): the map as nav2_map_server gives it, the odometry frame of nav2's
update trigger, and the simulated variants that keep the log's odometry. The C++ replay itself
needs a navigation2 checkout and is run by hand (the docs give the command)."""

from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from lmplace.localization.trials import log_update_indices

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def replay():
    spec = importlib.util.spec_from_file_location(
        "nav2_replay", ROOT / "benchmarks" / "nav2_reference" / "replay.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _angle_diff(a: float, b: float) -> float:
    """nav2_amcl's angleutils::angle_diff, transcribed."""
    a = math.atan2(math.sin(a), math.cos(a))
    b = math.atan2(math.sin(b), math.cos(b))
    d1 = a - b
    d2 = 2 * math.pi - abs(d1)
    if d1 > 0:
        d2 *= -1.0
    return d1 if abs(d1) < abs(d2) else d2


def test_trinary_grid_is_map_servers(tmp_path, replay):
    # pixel 255 white (free), 0 black (occupied), 200 between the thresholds (unknown)
    from PIL import Image

    img = np.array([[0, 255, 200], [255, 255, 0]], dtype=np.uint8)  # row 0 = top of the image
    Image.fromarray(img).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.5\norigin: [1.0, -2.0, 0.0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    data, res, ox, oy = replay.trinary_grid(tmp_path / "m.yaml")
    # OccupancyGrid rows start at the bottom of the image
    np.testing.assert_array_equal(data, [[0, 0, 100], [100, 0, -1]])
    assert (res, ox, oy) == (0.5, 1.0, -2.0)
    (tmp_path / "n.yaml").write_text("image: m.pgm\nresolution: 0.5\norigin: [1.0, -2.0, 0.0]\n"
                                     "negate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    data, *_ = replay.trinary_grid(tmp_path / "n.yaml")
    np.testing.assert_array_equal(data, [[100, 100, 0], [0, 100, 100]])


@pytest.fixture(scope="module")
def intel_slice(shared_data, replay):
    return replay.load_log("intel", "300")


def test_replayed_odometry_triggers_lmplaces_nav2_updates(intel_slice, replay):
    """nav2's shouldUpdateFilter on the odom poses the replay feeds nav2 selects exactly the
    scans lmplace's nav2 rule integrates (same odometry frame, same increments)."""
    log, _ = intel_slice
    odom = replay.odom_chain(log)
    keep, last = [0], odom[0]
    for k in range(1, len(odom)):
        dx, dy = odom[k, 0] - last[0], odom[k, 1] - last[1]
        if abs(dx) > 0.25 or abs(dy) > 0.25 or abs(_angle_diff(odom[k, 2], last[2])) > 0.2:
            keep.append(k)
            last = odom[k]
    np.testing.assert_array_equal(keep, log_update_indices(log, 0.25, math.degrees(0.2), "nav2"))


def test_simulated_log_keeps_the_logs_odometry(intel_slice, replay):
    log, map_yaml = intel_slice
    short = log.slice(0, 40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = replay.simulated_log(short, map_yaml, None, 0.15)
    np.testing.assert_allclose(sim.poses, short.poses, atol=1e-12)
    d = sim.odometry - short.odometry
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(d, 0.0, atol=1e-9)
    assert sim.ranges.shape == short.ranges.shape
    # interpolated: no step longer than asked, and the same true poses at the recorded scans
    dense = replay.simulated_log(short, map_yaml, 0.1, 0.15)
    steps = np.hypot(*np.diff(dense.poses[:, :2], axis=0).T)
    assert steps.max() <= 0.1 + 1e-9
    for p in short.poses:
        assert np.min(np.hypot(*(dense.poses[:, :2] - p[:2]).T)) < 1e-9


# -- the warning on logs too sparse for nav2's motion noise --------------------------------------

def _steps(step_m: float, n: int = 30, turn_rad: float = 0.0) -> np.ndarray:
    odo = np.zeros((n, 3))
    odo[1:, 0] = step_m
    odo[1:, 2] = turn_rad
    return odo


def test_sparse_log_message_fires_on_metre_steps_only():
    from lmplace.localization.amcl import sparse_log_message

    msg = sparse_log_message(_steps(1.0), 0.25, (0.2,) * 4, source="x.log")
    assert msg is not None and msg.startswith("x.log: ") and "median 1.00 m" in msg
    assert "4.0x update_min_d (0.25 m)" in msg and "sigma 0.45 m and 26 deg" in msg
    assert "\n" not in msg
    assert sparse_log_message(_steps(0.11), 0.25, (0.2,) * 4) is None  # Freiburg's spacing
    assert sparse_log_message(_steps(0.5), 0.25, (0.2,) * 4) is None  # 2x: at the limit
    assert sparse_log_message(_steps(0.0, turn_rad=0.5), 0.25, (0.2,) * 4) is None  # turns
    # the spacing is judged against the file's own update_min_d
    assert sparse_log_message(_steps(1.0), 0.6, (0.2,) * 4) is None


def test_log_trial_warns_on_the_intel_slice_with_nav2s_model(intel_slice, shared_data):
    from lmplace.errors import LmplaceWarning
    from lmplace.localization.amcl import read_amcl_params
    from lmplace.localization.trials import log_trial
    from lmplace.maps import load_map
    from lmplace.registry import get_registry

    log, map_yaml = intel_slice
    short = log.slice(0, 20)
    m = load_map(map_yaml)
    p = read_amcl_params(ROOT / "examples" / "nav2_params.yaml")
    sensor = get_registry().create("sensor", "likelihood-field", n_beams=short.ranges.shape[1],
                                   fov_deg=180.0, max_range_m=30.0, sigma_range_m=0.2)
    opts = {**p.filter_options(), "kld": None}
    with pytest.warns(LmplaceWarning, match=r"median 1\.0\d m between scans, 4\.\dx update_min_d"):
        log_trial(m, sensor, short, particles=100, options=opts, update_min_m=0.25,
                  update_min_deg=math.degrees(0.2))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LmplaceWarning)  # Thrun's model: no nav2 warning
        log_trial(m, sensor, short, particles=100, options={}, update_min_m=0.5,
                  update_min_deg=30.0)
