"""``lmplace check LAYOUT --map MAP --sensor reflector`` end to end on a layout ``place``
exported, on its map and on a yawed copy of the map (the layout moved into the yawed frame by
the same rigid motion): the same coverage, GDOP and ambiguity, place by place."""

from __future__ import annotations

import csv
import math

import numpy as np
import yaml

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map
from lmplace.testing import make_tiny_grid

YAW = 0.6
ORIGIN = (3.0, -2.0)


def _moved(x, y, origin):
    c, s = math.cos(YAW), math.sin(YAW)
    dx, dy = x - origin[0], y - origin[1]
    return ORIGIN[0] + c * dx - s * dy, ORIGIN[1] + s * dx + c * dy


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_check_on_a_yawed_copy_of_the_map_gives_the_same_report(tmp_path, capsys):
    grid = write_ros_map(make_tiny_grid(), tmp_path / "map" / "map.yaml")
    out = tmp_path / "layout"
    assert main(["place", str(grid), "--sensor", "reflector", "--objective", "coverage",
                 "--min-visible", "2", "-o", str(out), "-q"]) == 0
    doc = yaml.safe_load(grid.read_text())
    origin = doc["origin"][:2]
    yawed = tmp_path / "yawed" / "map.yaml"
    yawed.parent.mkdir()
    yawed.write_text(yaml.safe_dump({**doc, "image": str(grid.parent / doc["image"]),
                                     "origin": [*ORIGIN, YAW]}))
    rows = _rows(out / "landmarks.csv")
    assert rows and {"mount_x", "normal_x"} <= set(rows[0])
    c, s = math.cos(YAW), math.sin(YAW)
    for r in rows:  # the layout in the yawed map's frame
        r["x"], r["y"] = (f"{v:.9f}" for v in _moved(float(r["x"]), float(r["y"]), origin))
        r["mount_x"], r["mount_y"] = (f"{v:.9f}" for v in _moved(
            float(r["mount_x"]), float(r["mount_y"]), origin))
        nx, ny = float(r["normal_x"]), float(r["normal_y"])
        r["normal_x"], r["normal_y"] = f"{c * nx - s * ny:.9f}", f"{s * nx + c * ny:.9f}"
    moved = tmp_path / "yawed_layout.csv"
    with moved.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    capsys.readouterr()
    assert main(["check", str(out / "landmarks.csv"), "--map", str(grid), "--sensor",
                 "reflector", "--min-visible", "2", "-o", str(tmp_path / "c0")]) == 0
    plain = capsys.readouterr().out
    assert main(["check", str(moved), "--map", str(yawed), "--sensor", "reflector",
                 "--min-visible", "2", "-o", str(tmp_path / "c1")]) == 0
    turned = capsys.readouterr().out
    assert "coverage: 100.00 %" in plain and "ambiguous places:" in plain
    # the same summary (coverage, GDOP, ambiguous places); only the written path differs
    assert plain.replace(str(tmp_path / "c0"), "") == turned.replace(str(tmp_path / "c1"), "")
    a, b = _rows(tmp_path / "c0" / "coverage.csv"), _rows(tmp_path / "c1" / "coverage.csv")
    assert len(a) == len(b) > 0
    keys = [k for k in a[0] if k not in ("x", "y", "gdop")]
    assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b]
    # GDOP up to rounding (876.8135 against 876.8137 at a place seeing two nearly in line)
    assert np.allclose([float(r["gdop"]) for r in a], [float(r["gdop"]) for r in b],
                       rtol=1e-5, atol=1e-9)
    xy = np.array([_moved(float(r["x"]), float(r["y"]), origin) for r in a])
    assert np.allclose(xy, [[float(r["x"]), float(r["y"])] for r in b], atol=1e-3)
