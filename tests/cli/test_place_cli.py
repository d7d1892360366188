"""``lmplace place`` end to end on a small map, and its bad-input messages."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import yaml

from lmplace.cli import main
from lmplace.maps.grid import OccupancyGrid
from lmplace.maps.ros import write_ros_map
from lmplace.types import Raster


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_place_writes_layout_figures_and_trace(tmp_path, two_rooms_yaml, capsys):
    out = tmp_path / "out"
    assert main(["place", str(two_rooms_yaml), "--beams", "21", "--extend-to", "6",
                 "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "greedy:" in summary and "avg U_n" in summary
    for name in ("landmarks.yaml", "landmarks.csv", "placement.png", "trace.csv", "trace.png"):
        assert (out / name).stat().st_size > 0
    doc = yaml.safe_load((out / "landmarks.yaml").read_text())
    kept = doc["landmarks"]
    assert [e["order"] for e in kept] == list(range(1, len(kept) + 1))
    with (out / "trace.csv").open() as fh:
        trace = list(csv.DictReader(fh))
    assert len(trace) == 7 and sum(int(r["kept"]) for r in trace) == len(kept) + 1
    assert doc["objective_after"] > doc["objective_before"]

    # The layout reads back as existing landmarks: kept, and new ones added after them.
    out2 = tmp_path / "out2"
    assert main(["place", str(two_rooms_yaml), "--beams", "21", "--count", "2",
                 "--existing", str(out / "landmarks.yaml"), "--out", str(out2)]) == 0
    doc2 = yaml.safe_load((out2 / "landmarks.yaml").read_text())
    existing = [e for e in doc2["landmarks"] if e["order"] == 0]
    assert [(e["x"], e["y"]) for e in existing] == [(e["x"], e["y"]) for e in kept]
    assert len(doc2["landmarks"]) == len(kept) + 2


def test_place_baseline_at_count(tmp_path, two_rooms_yaml):
    assert main(["place", str(two_rooms_yaml), "--beams", "21", "--placer", "space", "--count", "3",
                 "--out", str(tmp_path / "o")]) == 0
    doc = yaml.safe_load((tmp_path / "o" / "landmarks.yaml").read_text())
    assert len(doc["landmarks"]) == 3


@pytest.mark.parametrize("args, expected", [
    (["--epsilon", "-1"], "epsilon: expected a number >= 0"),
    (["--count", "100000"], "count: count 100000 is larger than the number of candidates"),
    (["--placer", "nope"], "unknown placer 'nope'"),
    (["--objective", "median"], "unknown objective 'median'"),
])
def test_place_bad_input(tmp_path, two_rooms_yaml, capsys, args, expected):
    assert main(["place", str(two_rooms_yaml), "--beams", "21", *args,
                 "--out", str(tmp_path / "o")]) == 2
    assert expected in _one_error_line(capsys)


def test_place_unknown_landmark_position(tmp_path, two_rooms_yaml, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("landmarks:\n  - {x: 2.75, y: 0.25}\n  - {x: 40.0, y: 40.0}\n")
    assert main(["place", str(two_rooms_yaml), "--existing", str(bad), "--out",
                 str(tmp_path / "o")]) == 2
    line = _one_error_line(capsys)
    assert "bad.yaml: landmarks[1]: position (40.000, 40.000)" in line


def test_place_mask_mismatch(tmp_path, two_rooms_yaml, capsys):
    cells = np.zeros((10, 10), dtype=np.int8)
    mask = write_ros_map(OccupancyGrid(cells, Raster(0.0, 0.0, 0.0, 0.1, 10, 10)),
                         tmp_path / "mask" / "mask.yaml")
    assert main(["place", str(two_rooms_yaml), "--mask-forbidden", str(mask), "--out",
                 str(tmp_path / "o")]) == 2
    assert "mask.yaml: image: mask size 10x10 px" in _one_error_line(capsys)


def test_placement_figure_keeps_its_axis_labels(tmp_path, two_rooms_yaml, monkeypatch):
    """Every axis label and title of placement.png lies inside the saved image (the y label
    was clipped at the left edge): checked on the region ``savefig`` writes, in inches."""
    import lmplace.placement.figures as figures

    real_save = figures.save_figure
    checked = []

    def save_and_check(fig, path, **kwargs):
        renderer = fig.canvas.get_renderer()
        if kwargs.get("bbox_inches") == "tight":
            saved = fig.get_tightbbox(renderer).padded(kwargs.get("pad_inches", 0.1))
        else:
            saved = fig.bbox_inches
        for ax in fig.axes:
            for text in (ax.yaxis.label, ax.xaxis.label, ax.title):
                if not text.get_text():
                    continue
                box = text.get_window_extent(renderer).transformed(fig.dpi_scale_trans.inverted())
                assert saved.x0 - 1e-6 <= box.x0 and box.x1 <= saved.x1 + 1e-6, text.get_text()
                assert saved.y0 - 1e-6 <= box.y0 and box.y1 <= saved.y1 + 1e-6, text.get_text()
                checked.append(text.get_text())
        return real_save(fig, path, **kwargs)

    monkeypatch.setattr(figures, "save_figure", save_and_check)
    assert main(["place", str(two_rooms_yaml), "--beams", "21", "--count", "2",
                 "--out", str(tmp_path / "out")]) == 0
    assert any("y" in t for t in checked) and len(checked) >= 4
