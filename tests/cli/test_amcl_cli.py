"""lmplace localize --amcl-params: a nav2 params file drives the filter."""

from __future__ import annotations

import csv
from pathlib import Path

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map
from lmplace.maps.synthetic import make_environment

NAV2 = Path(__file__).resolve().parents[2] / "examples" / "nav2_params.yaml"


def test_nav2_params_drive_localize(tmp_path, capsys):
    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    status = main(["localize", str(map_yaml), "--amcl-params", str(NAV2), "--trajectories",
                   "1", "--steps", "3", "-o", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert status == 0, err
    assert "amcl: laser_model_type=likelihood_field, sigma_hit=0.2" in out
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "do_beamskip" in warnings[0]
    with (tmp_path / "out" / "localization.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3


def test_a_beam_model_is_refused_in_one_line(tmp_path, capsys):
    params = tmp_path / "amcl.yaml"
    params.write_text("amcl:\n  ros__parameters:\n    laser_model_type: beam\n")
    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    status = main(["localize", str(map_yaml), "--amcl-params", str(params), "-o",
                   str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1
    assert "amcl.yaml" in err and "laser_model_type" in err


def test_nav2_params_set_the_sensor_of_uniqueness_and_place(tmp_path, capsys, sensors_made):
    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    made = sensors_made
    assert main(["uniqueness", str(map_yaml), "--amcl-params", str(NAV2), "-o",
                 str(tmp_path / "u")]) == 0
    out = capsys.readouterr().out
    assert "amcl (sensor model): sigma_hit=0.2, laser_likelihood_max_dist=2.0" in out
    assert "particles" not in out  # uniqueness and place use only the sensor model
    assert made[-1]["sigma_range_m"] == 0.2 and made[-1]["max_dist_m"] == 2.0
    assert made[-1]["max_range_m"] == 10.0  # the planning range stays (AMCL's is 100 m)
    assert (tmp_path / "u" / "uniqueness.csv").exists()
    assert main(["place", str(map_yaml), "--amcl-params", str(NAV2), "--count", "2", "-o",
                 str(tmp_path / "p")]) == 0
    assert "particles" not in capsys.readouterr().out
    assert made[-1]["sigma_range_m"] == 0.2
    assert (tmp_path / "p" / "landmarks.yaml").exists()


def test_place_takes_a_sensor_plugin(tmp_path, capsys):
    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    assert main(["place", str(map_yaml), "--sensor", "nope", "-o", str(tmp_path / "x")]) == 2
    assert "unknown sensor 'nope'" in capsys.readouterr().err
    assert main(["place", str(map_yaml), "--sensor", "likelihood-field", "--count", "1",
                 "-o", str(tmp_path / "p")]) == 0
    import yaml

    meta = yaml.safe_load((tmp_path / "p" / "checkpoint.json").read_text())
    assert meta["inputs"]["options"]["sensor"] == "likelihood-field"


def test_ros1_amcl_params_drive_localize(tmp_path, capsys):
    """A ROS 1 amcl file: its key names are read, its unused keys listed in one warning."""
    ros1 = NAV2.parent / "amcl_ros1_params.yaml"
    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    status = main(["localize", str(map_yaml), "--amcl-params", str(ros1), "--trajectories",
                   "1", "--steps", "3", "--particles", "300", "-o", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert status == 0, err
    assert "amcl (ROS 1 file, in nav2's names): laser_model_type=likelihood_field" in out
    assert "z_hit=0.95" in out and "robot_model_type=diff" in out
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "laser_lambda_short" in warnings[0]
    assert "odom_alpha1" not in warnings[0]
    with (tmp_path / "out" / "localization.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 3
