"""Stripe size from the laser the robot really has (docs/installing.md, "Mount points")."""

from __future__ import annotations

import math

import pytest
import yaml

from lmplace.cli import main
from lmplace.placement.mounts import (
    DEFAULT_LASER_RESOLUTION_DEG,
    MountOptions,
    laser_resolution_deg_of_log,
    stripe_width_m,
)


def _widths(path):
    doc = yaml.safe_load(path.read_text())
    return {round(e["mount"]["width_m"], 4) for e in doc["landmarks"] if e.get("mount")}


def test_the_default_stripe_is_installable_on_an_office_wall():
    """At the default laser, 3 hits at the default 10 m range: at most 0.4 m of tape."""
    width = MountOptions().stripe_width_m(10.0)
    assert width <= 0.4
    assert width == pytest.approx(stripe_width_m(3, 10.0, math.radians(
        DEFAULT_LASER_RESOLUTION_DEG)))


def test_place_sizes_stripes_for_the_given_laser_and_sheet_resizes(tmp_path, two_rooms_yaml,
                                                                  capsys):
    out = tmp_path / "p"
    assert main(["place", str(two_rooms_yaml), "--beams", "21", "--count", "2", "--out",
                 str(out)]) == 0
    assert "beams 0.5° apart" in capsys.readouterr().out
    assert _widths(out / "landmarks.yaml") == {round(MountOptions().stripe_width_m(10.0), 4)}
    out1 = tmp_path / "p1"
    assert main(["place", str(two_rooms_yaml), "--beams", "21", "--count", "2",
                 "--laser-resolution-deg", "1", "--out", str(out1)]) == 0
    one_deg = round(MountOptions(angular_resolution_deg=1.0).stripe_width_m(10.0), 4)
    assert _widths(out1 / "landmarks.yaml") == {one_deg}
    capsys.readouterr()
    # the sheet asked for another laser resizes the layout's stripes, and says so
    sheet = tmp_path / "s"
    assert main(["sheet", str(out1 / "landmarks.yaml"), "--map", str(two_rooms_yaml),
                 "--laser-resolution-deg", "0.25", "--out", str(sheet)]) == 0
    said = " ".join(capsys.readouterr().out.split())
    quarter = MountOptions(angular_resolution_deg=0.25).stripe_width_m(10.0)
    assert f"stripes resized for beams 0.25° apart: {quarter:.2f} m" in said
    geo = yaml.safe_load((sheet / "landmarks.geojson").read_text())
    widths = {round(f["properties"]["width_m"], 4) for f in geo["features"]
              if f["properties"].get("part") == "mount"}
    assert widths == {round(quarter, 4)}


def test_the_laser_of_a_log_sizes_the_stripe(tmp_path):
    """A CARMEN log with 181 beams over 180°: 1° apart."""
    n = 181
    line = f"FLASER {n} " + " ".join(["2.0"] * n) + " 1 1 0 1 1 0 0.0 host 0.0"
    (tmp_path / "run.log").write_text(line + "\n" + line.replace(" 0.0 host 0.0",
                                                                 " 1.0 host 1.0") + "\n")
    assert laser_resolution_deg_of_log(tmp_path / "run.log") == pytest.approx(1.0)


def test_bad_laser_resolution_is_one_line(tmp_path, two_rooms_yaml, capsys):
    assert main(["place", str(two_rooms_yaml), "--laser-resolution-deg", "0",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--laser-resolution-deg" in err[0], err
