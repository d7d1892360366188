"""The example sensor plugin (``ray-beam``): registered through the entry point, passing the
sensor contract, equal to a direct per-beam formula, and used end to end by ``lmplace uniqueness
--engine reference`` and ``lmplace localize`` without any change to lmplace."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from lmplace_example.beam_sensor import MIN_DETECTION_P, BeamModelSensor
from scipy.stats import norm

from lmplace.cli import main
from lmplace.errors import InputError
from lmplace.maps.ros import write_ros_map
from lmplace.registry import get_registry
from lmplace.testing import check_localizer, check_sensor_model, make_tiny_grid
from lmplace.types import Scan


def test_registered_through_the_entry_point():
    entry = get_registry().get("sensor", "ray-beam")
    assert entry.distribution == "lmplace-example"
    sensor = entry.factory(n_beams=7, sigma_hit_m=0.3)
    assert isinstance(sensor, BeamModelSensor) and sensor.gaussian_field() is None
    with pytest.raises(InputError, match="sigma_hit_m"):
        entry.factory(sigma_hit_m=0)


def test_passes_the_sensor_and_localizer_contracts(tiny_map):
    sensor = BeamModelSensor(n_beams=11, max_range_m=6.0)
    check_sensor_model(sensor, tiny_map)
    from lmplace.localization.mcl import MonteCarloLocalizer

    check_localizer(MonteCarloLocalizer(tiny_map, sensor, z_hit=0.9, z_rand=0.1), tiny_map,
                    sensor, n_particles=100)


def test_evaluator_equals_the_direct_formula(tiny_map):
    sensor = BeamModelSensor(n_beams=9, max_range_m=5.0, sigma_hit_m=0.25,
                             false_negative_rate=0.1, false_positive_rate=0.0)
    rng = np.random.default_rng(4)
    ids = tiny_map.candidates().ids[::7]
    scan = sensor.simulate(tiny_map, ids, np.array([2.3, 2.1, 0.4]), rng)
    free = np.asarray(tiny_map.free_space().positions)
    poses = np.column_stack([free[rng.choice(len(free), 12)], rng.uniform(-np.pi, np.pi, 12)])
    ev = sensor.evaluator(tiny_map, ids, z_hit=0.8, z_rand=0.2, temperature=2.0)
    expected = []
    for x, y, th in poses:
        total = 0.0
        for r, phi, flag in zip(scan.ranges, scan.bearings_rad, scan.landmark, strict=True):
            if not np.isfinite(r):
                continue
            rs, hs = tiny_map.raycast(np.array([[x, y]]), np.array([th + phi]), 5.0)
            p = 0.2 / 5.0 + (0.8 * norm.pdf(r, rs[0], 0.25) if hs[0] >= 0 else 0.0)
            on_lm = hs[0] >= 0 and hs[0] in set(ids.tolist())
            fp = MIN_DETECTION_P
            q = (0.9 if flag else 0.1) if on_lm else (fp if flag else 1 - fp)
            total += math.log(p) + math.log(q)
        expected.append(total / 2.0)
    np.testing.assert_allclose(ev(scan, poses), expected, rtol=1e-9)


def test_cannot_combine_as_amcl(tiny_map):
    with pytest.raises(InputError, match="combination"):
        BeamModelSensor().evaluator(tiny_map, (), combination="amcl")


@pytest.fixture
def map_yaml(tmp_path):
    return write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")


def test_uniqueness_with_the_reference_engine(map_yaml, tmp_path, capsys):
    args = ["uniqueness", str(map_yaml), "--sensor", "ray-beam", "--beams", "9",
            "--resolution", "1.0", "--headings", "2", "--max-range", "6"]
    out = tmp_path / "u"
    assert main([*args, "--engine", "reference", "--out", str(out)]) == 0
    with (out / "uniqueness.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) > 10 and "engine reference" in capsys.readouterr().out
    assert main([*args, "--engine", "fast", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert "ray-beam" in err and "--engine reference" in err and "\n" == err[-1]


def test_localize_with_the_plugin_sensor(map_yaml, tmp_path, capsys):
    out = tmp_path / "loc"
    assert main(["localize", str(map_yaml), "--sensor", "ray-beam", "--beams", "21",
                 "--trajectories", "1", "--steps", "3", "--particles", "150", "--seed", "2",
                 "--out", str(out)]) == 0
    with (out / "localization.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 and all(0.0 <= float(r["fraction_within"]) <= 1.0 for r in rows)
    # the amcl preset asks for a combination this sensor does not offer: one line, exit 2
    assert main(["localize", str(map_yaml), "--sensor", "ray-beam", "--preset", "amcl",
                 "--trajectories", "1", "--steps", "2", "--out", str(tmp_path / "a")]) == 2
    assert "combination" in capsys.readouterr().err


def test_scan_flags_match_landmark_hits(tiny_map):
    """A landmark flag on a ray that hits a landmark is likelier than on one that does not."""
    sensor = BeamModelSensor(n_beams=5, max_range_m=6.0, false_negative_rate=0.05,
                             false_positive_rate=0.01, range_noise_m=0.0)
    pose = np.array([[2.3, 2.1, 0.0]])
    r, h = sensor.cast(tiny_map, pose, working=False)
    ids = h[0][h[0] >= 0][:1]
    flags = np.isin(h[0], ids)
    scan = Scan(r[0], flags, sensor.bearings_rad)
    with_lm = sensor.evaluator(tiny_map, ids).log_likelihood(scan, pose)[0]
    without = sensor.evaluator(tiny_map, ()).log_likelihood(scan, pose)[0]
    assert with_lm > without
