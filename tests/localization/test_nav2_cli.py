"""The CLI of the nav2 parts: `--preset amcl -h` says what is nav2's, the odometry correction
is explicit and refused without a log."""

from __future__ import annotations

import re

from lmplace.cli import main


def test_preset_help_names_nav2s_parts(capsys):
    try:
        main(["localize", "-h"])
    except SystemExit:
        pass
    text = re.sub(r"[\s│]+", " ", capsys.readouterr().out)
    for part in ("nav2's differential motion model", "nav2's beam rule",
                 "mean of the heaviest cluster", "nav2's update trigger", "lmplace's"):
        assert part in text
    assert "--odometry-sign-from-truth" in text and "CORRECTION" in text


def test_odometry_correction_needs_a_log(tmp_path, capsys):
    from lmplace.maps.ros import write_ros_map
    from lmplace.testing import make_tiny_grid

    grid = write_ros_map(make_tiny_grid(), tmp_path / "m" / "map.yaml")
    assert main(["localize", str(grid), "--odometry-sign-from-truth", "-o",
                 str(tmp_path / "o")]) == 2
    assert "--odometry-sign-from-truth" in capsys.readouterr().err


def test_localize_restores_the_sign_on_request(shared_data, tmp_path, capsys):
    status = main(["localize", str(shared_data / "maps" / "intel" / "intel_res0.05.yaml"),
                   "--log", str(shared_data / "logs" / "intel-corrected.log.gz"),
                   "--map-transform", "10.86,23.16,-2.9", "--particles", "300",
                   "--update-min-m", "4", "--update-min-deg", "360", "--preset", "amcl",
                   "--odometry-sign-from-truth", "-o", str(tmp_path / "o")])
    assert status == 0
    out = capsys.readouterr().out
    assert re.search(r"correction: the sign of \d+ odometry translations taken from the truth",
                     out)
