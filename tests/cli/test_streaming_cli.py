"""``--engine streaming``: the uniqueness map of the fast engine, kept rows, and a clear refusal
in ``place`` (no incremental sessions)."""

from __future__ import annotations

import csv

import numpy as np

from lmplace.cli import main
from lmplace.cli.uniqueness import CHECKPOINT_FILE

SMALL = ["--beams", "11", "--max-range", "3"]


def _csv(path):
    with path.open() as fh:
        return [[float(v) for v in r.values()] for r in csv.DictReader(fh)]


def test_uniqueness_streaming_equals_fast_and_keeps_its_rows(map_yaml, tmp_path, capsys):
    (tmp_path / "landmarks.yaml").write_text(
        "landmarks:\n  - {id: 0, x: 1.25, y: 0.25, order: 1, gain: 0.1}\n")
    lm = ["--landmarks", str(tmp_path / "landmarks.yaml")]
    assert main(["uniqueness", str(map_yaml), "--out", str(tmp_path / "f"), *SMALL, *lm]) == 0
    fast = " ".join(capsys.readouterr().out.split())  # (rich wraps long lines)
    out = tmp_path / "s"
    assert main(["uniqueness", str(map_yaml), "--out", str(out), "--engine", "streaming",
                 *SMALL, *lm]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "engine streaming" in text
    pairs = fast.split(" pairs kept")[0].rsplit(", ", 1)[1]
    assert f"{pairs} pairs kept" in text  # the very same pairs
    np.testing.assert_array_equal(_csv(out / "uniqueness.csv"),
                                  _csv(tmp_path / "f" / "uniqueness.csv"))
    assert (out / CHECKPOINT_FILE).stat().st_size > 0
    # a rerun into the folder takes every row from the checkpoint, same file
    first = (out / "uniqueness.csv").read_bytes()
    assert main(["uniqueness", str(map_yaml), "--out", str(out), "--engine", "streaming",
                 *SMALL, *lm]) == 0
    assert (out / "uniqueness.csv").read_bytes() == first


def test_place_with_the_streaming_engine_is_one_line_exit_2(map_yaml, tmp_path, capsys):
    code = main(["place", str(map_yaml), "--out", str(tmp_path / "p"), "--engine",
                 "streaming", *SMALL])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("error:")
    assert "uniqueness maps only" in err and "--engine fast" in err
