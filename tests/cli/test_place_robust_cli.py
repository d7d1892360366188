"""``lmplace place`` with the robust objectives and ``--tolerance``."""

from __future__ import annotations

import csv

import pytest
import yaml

from lmplace.cli import main


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("args, expected", [
    (["--objective", "robust-avg", "--miss-rate", "1.5"],
     "--miss-rate: expected a probability 0 < P < 1, got 1.5"),
    (["--objective", "robust-avg", "--miss-rate", "0"], "expected a probability 0 < P < 1"),
    (["--miss-rate", "0.1"], "--miss-rate applies only to --objective robust-avg"),
    (["--objective", "worst-one", "--miss-rate", "0.1", "--count", "2"],
     "--miss-rate applies only to --objective robust-avg"),
    (["--objective", "robust-avg"], "--objective robust-avg needs --miss-rate"),
    (["--objective", "robust-avg", "--miss-rate", "0.1", "--miss-samples", "0"],
     "--miss-samples: expected a whole number"),
    (["--objective", "worst-one"], "--objective worst-one needs --count N"),
])
def test_bad_robust_options(tmp_path, map_yaml, capsys, args, expected):
    assert main(["place", str(map_yaml), "--beams", "9", *args,
                 "--out", str(tmp_path / "o")]) == 2
    assert expected in _one_error_line(capsys)
    assert not (tmp_path / "o" / "landmarks.yaml").exists()


@pytest.mark.parametrize("args", [
    ["--objective", "robust-avg", "--miss-rate", "0.2"],
    ["--objective", "robust-avg", "--miss-rate", "0.2", "--miss-samples", "4"],
    ["--objective", "worst-one"],
])
def test_robust_place_writes_tolerances(tmp_path, map_yaml, args):
    out = tmp_path / "o"
    assert main(["place", str(map_yaml), "--beams", "9", "--resolution", "0.5", *args,
                 "--count", "2", "--tolerance", "--out", str(out)]) == 0
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    assert doc["objective"] == args[1] and doc["tolerance_drop"] == 0.01
    assert len(doc["landmarks"]) == 2
    for entry in doc["landmarks"]:
        assert entry["tolerance_m"] == min(entry["tolerance_left_m"], entry["tolerance_right_m"])
        assert entry["tolerance_m"] % 0.5 == 0
    with (out / "landmarks.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["tolerance_m"]) for r in rows] == [e["tolerance_m"]
                                                       for e in doc["landmarks"]]
