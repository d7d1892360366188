"""The reflector scanner's flags (--incidence-limit-deg, --min-separation-deg) on place, check,
uniqueness and localize: they reach the sensor, and bad values or a sensor without them get one
line naming the flag."""

from __future__ import annotations

import csv

import pytest
import yaml

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map
from lmplace.testing import make_tiny_grid


@pytest.fixture
def reflector_layout(tmp_path):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    out = tmp_path / "layout"
    assert main(["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
                 "-o", str(out), "-q"]) == 0
    return grid, out


def _reason_sums(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: sum(int(r[k]) for r in rows) for k in ("incidence", "unresolved", "outside_fov")}


def test_check_applies_the_incidence_and_separation_flags(reflector_layout, tmp_path, capsys):
    grid, layout = reflector_layout
    runs = {"default": [], "narrow": ["--incidence-limit-deg", "20"],
            "blobs": ["--min-separation-deg", "40"], "fov": ["--fov-deg", "90"]}
    sums = {}
    for name, flags in runs.items():
        assert main(["check", str(layout / "landmarks.csv"), "--map", str(grid), *flags,
                     "-o", str(tmp_path / name)]) == 0
        sums[name] = _reason_sums(tmp_path / name / "coverage.csv")
    capsys.readouterr()
    assert sums["narrow"]["incidence"] > sums["default"]["incidence"]
    assert sums["blobs"]["unresolved"] > sums["default"]["unresolved"]
    assert sums["fov"]["outside_fov"] > sums["default"]["outside_fov"] == 0


def test_place_coverage_needs_more_reflectors_with_a_narrow_incidence(reflector_layout, tmp_path,
                                                                      capsys):
    grid, layout = reflector_layout
    out = tmp_path / "narrow"
    assert main(["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
                 "--incidence-limit-deg", "25", "--min-separation-deg", "2", "-o", str(out),
                 "-q"]) == 0
    wide = yaml.safe_load((layout / "landmarks.yaml").read_text())["landmarks"]
    narrow = yaml.safe_load((out / "landmarks.yaml").read_text())["landmarks"]
    assert len(narrow) > len(wide)


@pytest.mark.parametrize("flags, words", [
    (["--incidence-limit-deg", "95"], ["--incidence-limit-deg", "<= 90", "95"]),
    (["--incidence-limit-deg", "0"], ["--incidence-limit-deg", "> 0"]),
    (["--incidence-limit-deg", "nan"], ["--incidence-limit-deg", "finite"]),
    (["--min-separation-deg", "-1"], ["--min-separation-deg", ">= 0"]),
    (["--min-separation-deg", "180"], ["--min-separation-deg", "< 180"]),
])
@pytest.mark.parametrize("command", ["place", "check", "uniqueness", "localize"])
def test_bad_values_get_one_line(tmp_path, capsys, flags, words, command):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    layout = tmp_path / "l.csv"
    layout.write_text("x,y\n0.1,0.1\n")
    args = {"place": ["place", str(grid), "--sensor", "reflector", "--objective", "coverage"],
            "check": ["check", str(layout), "--map", str(grid)],
            "uniqueness": ["uniqueness", str(grid), "--sensor", "reflector", "--engine",
                           "landmark-fast"],
            "localize": ["localize", str(grid), "--sensor", "reflector", "--localizer",
                         "reflector"]}[command]
    out = [] if command == "check" else ["-o", str(tmp_path / "o")]
    assert main([*args, *flags, *out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for w in words:
        assert w in err[0]


def test_a_sensor_without_the_flag_refuses_it(tmp_path, capsys):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    assert main(["uniqueness", str(grid), "--incidence-limit-deg", "30",
                 "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "likelihood-field" in err[0] and "--incidence-limit-deg" in err[0]


def test_uniqueness_with_the_reflector_keeps_its_own_defaults(reflector_layout, tmp_path,
                                                               capsys):
    grid, layout = reflector_layout
    assert main(["uniqueness", str(grid), "--sensor", "reflector", "--engine", "landmark-fast",
                 "--landmarks", str(layout / "landmarks.yaml"), "--incidence-limit-deg", "45",
                 "-o", str(tmp_path / "u")]) == 0
    text = capsys.readouterr().out
    assert "engine landmark-fast" in text and "U_n average" in text
    assert (tmp_path / "u" / "uniqueness.csv").is_file()


def test_place_coverage_ties_by_the_lasers_uniqueness(tmp_path, capsys):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    assert main(["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
                 "--tie-sensor", "likelihood-field", "--tie-share", "0.3",
                 "-o", str(tmp_path / "o")]) == 0
    text = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert "ties by uniqueness (fast, likelihood-field), gains within 30 % tied" in text
    assert "coverage: 100.00 %" in text


@pytest.mark.parametrize("flags, words", [
    (["--objective", "coverage", "--tie-share", "1.5"], ["--tie-share", "< 1"]),
    (["--objective", "coverage", "--tie-share", "-0.1"], ["--tie-share", ">= 0"]),
    (["--objective", "coverage", "--tie-sensor", "sonar"], ["unknown sensor 'sonar'"]),
    (["--objective", "avg", "--tie-share", "0.2"], ["--tie-share", "only to --objective "
                                                    "coverage"]),
    (["--objective", "coverage", "--tie-sensor", "likelihood-field", "--swap-rounds", "-1"],
     ["--swap-rounds", "expected a whole number"]),
    (["--objective", "coverage", "--tie-sensor", "none", "--swap-rounds", "2"],
     ["--swap-rounds", "--tie-sensor likelihood-field"]),
    (["--objective", "avg", "--swap-rounds", "2"], ["--swap-rounds", "only to --objective "
                                                    "coverage"]),
    (["--objective", "coverage", "--tie-sensor", "likelihood-field", "--swap-rounds", "1",
      "--swap-shortlist", "0"], ["--swap-shortlist", "expected a whole number"]),
    (["--objective", "coverage", "--swap-rounds", "0", "--swap-shortlist", "8"],
     ["--swap-shortlist", "give --swap-rounds"]),
    (["--objective", "coverage", "--tie-sensor", "none", "--swap-pairs", "2"],
     ["--swap-pairs", "give --swap-rounds"]),
    (["--objective", "coverage", "--swap-pairs", "-1"], ["--swap-pairs",
                                                         "expected a whole number"]),
    (["--objective", "avg", "--swap-pairs", "2"], ["--swap-pairs",
                                                   "only to --objective coverage"]),
    (["--objective", "avg", "--swap-shortlist", "8"], ["--swap-shortlist",
                                                       "only to --objective coverage"]),
])
def test_bad_tie_flags_get_one_line(tmp_path, capsys, flags, words):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    assert main(["place", str(grid), "--sensor", "reflector", *flags,
                 "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for w in words:
        assert w in err[0]
