"""``lmplace uniqueness``: files, summary, and one-line errors with exit status 2."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from lmplace.cli import main

SMALL = ["--beams", "11", "--max-range", "3"]


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_writes_csv_png_and_summary(map_yaml, tmp_path, capsys, engine):
    out = tmp_path / engine
    assert main(["uniqueness", str(map_yaml), "--out", str(out), "--engine", engine,
                 *SMALL]) == 0
    text = capsys.readouterr().out
    assert "states M = " in text and "U_n average" in text and f"engine {engine}" in text
    with (out / "uniqueness.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["x", "y", "theta", "U", "U_n"]
    u_n = np.array([float(r["U_n"]) for r in rows])
    assert len(rows) % 4 == 0 and np.all((u_n > 0) & (u_n <= 1))
    assert (out / "uniqueness.png").stat().st_size > 1000


def test_landmarks_file_raises_average(map_yaml, tmp_path, capsys):
    assert main(["uniqueness", str(map_yaml), "--out", str(tmp_path / "a"), *SMALL]) == 0
    before = capsys.readouterr().out
    (tmp_path / "landmarks.yaml").write_text(
        "landmarks:\n  - {id: 0, x: 1.25, y: 0.25, order: 1, gain: 0.1}\n")
    assert main(["uniqueness", str(map_yaml), "--out", str(tmp_path / "b"), "--landmarks",
                 str(tmp_path / "landmarks.yaml"), *SMALL]) == 0
    after = capsys.readouterr().out
    assert "landmarks = 1" in after

    def avg(text):
        return float(text.split("U_n average = ")[1].split()[0])

    assert avg(after) > avg(before)


@pytest.mark.parametrize("args, message", [
    (["--beams", "0"], "n_beams"),
    (["--fov-deg", "400"], "fov_deg"),
    (["--fov-deg", "0"], "fov_deg"),
    (["--engine", "turbo"], "engine"),
    (["--normalization", "max"], "normalization"),
    (["--memory-limit-mb", "0.01"], "needs about"),
])
def test_bad_input_is_one_line_exit_2(map_yaml, tmp_path, capsys, args, message):
    code = main(["uniqueness", str(map_yaml), "--out", str(tmp_path / "o"), *SMALL, *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err and err.startswith("error:")


def test_landmark_not_a_candidate(map_yaml, tmp_path, capsys):
    # the map's corner cell is a site no ideal beam can hit
    (tmp_path / "l.csv").write_text("id,x,y,order,gain\n0,0.125,0.125,1,\n")
    code = main(["uniqueness", str(map_yaml), "--out", str(tmp_path / "o"), "--resolution",
                 "0.25", "--landmarks", str(tmp_path / "l.csv"), *SMALL])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "not candidates" in err and "l.csv" in err
    (tmp_path / "far.csv").write_text("id,x,y,order,gain\n0,1.0,1.0,1,\n")
    code = main(["uniqueness", str(map_yaml), "--out", str(tmp_path / "o"), "--landmarks",
                 str(tmp_path / "far.csv"), *SMALL])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "far.csv" in err and len(err.splitlines()) == 1
