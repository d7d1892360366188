"""One order for sensor and filter options: explicit > AMCL file > preset > default
(lmplace.localization.option_order), the same in place, uniqueness, localize and study specs."""

from __future__ import annotations

from pathlib import Path

import pytest

from lmplace.localization.amcl import read_amcl_params
from lmplace.localization.option_order import amcl_layers, resolve_options

NAV2 = Path(__file__).resolve().parents[2] / "examples" / "nav2_params.yaml"


def test_each_option_comes_from_the_first_layer_that_sets_it():
    r = resolve_options(explicit={"a": 1, "b": None}, amcl={"a": 2, "b": 2, "c": 2},
                        preset={"c": 3, "d": 3}, default={"a": 4, "d": 4, "e": 4})
    assert r.values == {"a": 1, "b": 2, "c": 2, "d": 3, "e": 4}
    assert r.sources == {"a": "explicit", "b": "amcl", "c": "amcl", "d": "preset",
                         "e": "default"}
    assert r.from_("explicit", "amcl") == {"a": 1, "b": 2, "c": 2}


def _amcl_file(tmp_path, laser_max_range: float) -> Path:
    path = tmp_path / "amcl.yaml"
    path.write_text("amcl:\n  ros__parameters:\n    sigma_hit: 0.3\n"
                    f"    laser_max_range: {laser_max_range}\n    max_particles: 700\n"
                    "    update_min_d: 0.1\n")
    return path


@pytest.mark.parametrize("amcl_range", [4.0, 25.0])  # shorter and longer than the default
def test_max_range_follows_the_order(tmp_path, amcl_range):
    layers = amcl_layers(read_amcl_params(_amcl_file(tmp_path, amcl_range)))
    default = {"max_range_m": 10.0}
    assert resolve_options(explicit={"max_range_m": 12.0}, amcl=layers.sensor,
                           default=default).values["max_range_m"] == 12.0
    assert resolve_options(amcl=layers.sensor, default=default).values["max_range_m"] \
        == amcl_range
    planning = amcl_layers(read_amcl_params(_amcl_file(tmp_path, amcl_range)), planning=True)
    assert "max_range_m" not in planning.sensor  # place/uniqueness plan with --max-range
    assert planning.sensor["sigma_range_m"] == 0.3


def test_a_negative_amcl_range_leaves_the_default(tmp_path):
    layers = amcl_layers(read_amcl_params(_amcl_file(tmp_path, -1.0)))
    assert resolve_options(amcl=layers.sensor, default={"max_range_m": 10.0}) \
        .values["max_range_m"] == 10.0


def test_the_cli_sensor_flags_given_win_over_amcl_and_amcl_over_their_defaults(tmp_path,
                                                                                monkeypatch):
    from lmplace.cli import _common

    amcl = amcl_layers(read_amcl_params(_amcl_file(tmp_path, 25.0)))
    flags = {"fov_deg": 180.0, "n_beams": 61, "max_range_m": 10.0}
    monkeypatch.setattr(_common, "given_flags", lambda: set())
    r = _common.resolve_sensor_options(flags, amcl)
    assert r.values["max_range_m"] == 25.0 and r.sources["max_range_m"] == "amcl"
    assert r.sources["fov_deg"] == "default" and r.values["sigma_range_m"] == 0.3
    monkeypatch.setattr(_common, "given_flags", lambda: {"max_range"})
    r = _common.resolve_sensor_options(flags, amcl)
    assert r.values["max_range_m"] == 10.0 and r.sources["max_range_m"] == "explicit"


def test_localize_flags_given_win_over_the_amcl_run_options(tmp_path, monkeypatch):
    from lmplace.cli import _common, localize

    amcl = amcl_layers(read_amcl_params(_amcl_file(tmp_path, 25.0)))
    flags = {"n_particles": 10000, "update_min_m": 0.5, "update_min_deg": 30.0}
    monkeypatch.setattr(_common, "given_flags", lambda: set())
    r = localize._run_options(flags, amcl)
    assert r.values["n_particles"] == 700 and r.values["update_min_m"] == 0.1
    monkeypatch.setattr(_common, "given_flags", lambda: {"particles", "update_min_m"})
    r = localize._run_options(flags, amcl)
    assert r.values["n_particles"] == 10000 and r.values["update_min_m"] == 0.5
    assert r.sources["update_min_deg"] == "amcl"


def test_place_plans_with_max_range_not_amcls(tmp_path, capsys, sensors_made):
    from lmplace.cli import main
    from lmplace.maps.ros import write_ros_map
    from lmplace.maps.synthetic import make_environment

    made = sensors_made
    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    amcl = _amcl_file(tmp_path, 4.0)
    assert main(["uniqueness", str(map_yaml), "--amcl-params", str(amcl), "-q", "-o",
                 str(tmp_path / "u")]) == 0
    assert made[-1]["max_range_m"] == 10.0 and made[-1]["sigma_range_m"] == 0.3
    assert main(["uniqueness", str(map_yaml), "--amcl-params", str(amcl), "--max-range", "6",
                 "-q", "-o", str(tmp_path / "u2")]) == 0
    assert made[-1]["max_range_m"] == 6.0


def test_a_study_spec_follows_the_same_order(tmp_path):
    from lmplace.study.spec import parse_spec

    amcl = _amcl_file(tmp_path, 25.0)
    base = {"environments": [{"synthetic": "office"}],
            "localization": {"amcl_params": str(amcl)}}
    spec = parse_spec(base, base=tmp_path)
    assert spec.sensor_options["max_range_m"] == 25.0 and spec.particles == 700
    spec = parse_spec({**base, "sensor": {"max_range_m": 8.0},
                       "localization": {"amcl_params": str(amcl), "particles": 50,
                                        "options": {"max_beams": 20}}}, base=tmp_path)
    assert spec.sensor_options["max_range_m"] == 8.0 and spec.particles == 50
    assert spec.localizer_options["max_beams"] == 20
    assert spec.localizer_options["combination"] == "amcl"
