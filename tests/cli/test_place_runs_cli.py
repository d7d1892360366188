"""``lmplace place`` runs: killed and resumed, refused resumes, several maps on every executor."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lmplace.cli import main
from lmplace.cli.place import pick_status
from lmplace.placement.place import PickProgress
from lmplace.testing import write_ascii_map

ROOT = Path(__file__).resolve().parents[2]

#: Three rows of look-alike rooms: 72 candidates, a greedy pick takes tens of milliseconds.
ROOMS = [
    "#########################",
    "#....#....#....#....#...#",
    "#.......................#",
    "#....#....#....#....#...#",
    "#.......................#",
    "#....#....#....#....#...#",
    "#########################",
]

TWIN = [
    "###########",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
]

FILES = ("landmarks.yaml", "landmarks.csv", "trace.csv")


def same_files(a: Path, b: Path) -> None:
    for name in FILES:
        assert (a / name).read_text() == (b / name).read_text(), name


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_killed_placement_resumes_to_the_uninterrupted_layout(tmp_path):
    map_yaml = write_ascii_map(ROOMS, tmp_path / "maps" / "rooms.yaml")
    args = [str(map_yaml), "--beams", "21", "--max-range", "6", "--count", "40"]
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "lmplace", "place", *args, "--out", str(out),
                             "--checkpoint-every", "0"], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint = out / "checkpoint.json"
    picks_at_kill = 0
    deadline = time.monotonic() + 900  # a hang guard
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if checkpoint.exists():
                picks_at_kill = len(json.loads(checkpoint.read_text())["picks"])
                if picks_at_kill >= 4:
                    proc.send_signal(signal.SIGKILL)
                    break
            time.sleep(0.005)
    finally:
        if proc.poll() is None and picks_at_kill < 4:
            proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    left = json.loads(checkpoint.read_text())
    assert not left["done"] and 4 <= len(left["picks"]) < 40
    assert not (out / "landmarks.yaml").exists()

    assert main(["place", *args, "--out", str(out), "--resume"]) == 0
    assert main(["place", *args, "--out", str(tmp_path / "whole")]) == 0
    same_files(out, tmp_path / "whole")
    final = json.loads(checkpoint.read_text())
    assert final["done"] and final["picks"][: len(left["picks"])] == left["picks"]
    assert final["summary"]["resumed_picks"] == len(left["picks"])


def test_resume_refuses_other_inputs_and_skips_a_finished_run(tmp_path, capsys):
    map_yaml = write_ascii_map(TWIN, tmp_path / "maps" / "twin.yaml")
    out = tmp_path / "o"
    base = ["place", str(map_yaml), "--beams", "21", "--out", str(out)]
    assert main([*base, "--count", "2"]) == 0
    capsys.readouterr()
    stamp = (out / "landmarks.yaml").stat().st_mtime_ns
    assert main([*base, "--count", "2", "--resume"]) == 0
    assert "finished earlier; nothing redone" in capsys.readouterr().out
    assert (out / "landmarks.yaml").stat().st_mtime_ns == stamp

    assert main([*base, "--count", "3", "--headings", "8", "--resume"]) == 2
    line = _one_error_line(capsys)
    assert "checkpoint.json: cannot resume" in line
    assert "count 2 -> 3" in line and "n_theta 4 -> 8" in line

    write_ascii_map(TWIN[:-2] + ["#.........#", "###########"], map_yaml)  # the map was edited
    assert main([*base, "--count", "2", "--resume"]) == 2
    assert "map file content changed" in _one_error_line(capsys)
    assert main([*base, "--count", "2"]) == 0  # without --resume: start over


def test_pick_status_says_where_the_placement_is():
    auto = PickProgress(picks=7, site_id=3, objective=0.61, gain_times_n=2.5, epsilon=1.0,
                        count=None, mean_u_n=0.61234, n_candidates=40)
    assert pick_status(auto) == "pick 7: gain×N 2.5 >= ε 1, avg U_n 0.6123"
    low = PickProgress(8, 4, 0.62, 0.5, 1.0, None, 0.62, 40)
    assert "gain×N 0.5 < ε 1" in pick_status(low)
    counted = PickProgress(2, 3, 0.5, 0.1, 1.0, 5, 0.5, 40)
    assert pick_status(counted) == "avg U_n 0.5000"


@pytest.fixture
def dask_address():
    """A LocalCluster's scheduler address (function scope: one test uses it, and a module
    fixture would put the whole file on one xdist worker)."""
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    yield cluster.scheduler_address
    cluster.close()


def test_several_maps_same_layouts_on_every_executor(tmp_path, dask_address, capsys):
    maps = [write_ascii_map(TWIN, tmp_path / "a" / "floor.yaml"),
            write_ascii_map(TWIN, tmp_path / "b" / "floor.yaml"),
            write_ascii_map(ROOMS[:4] + ROOMS[:1], tmp_path / "lab.yaml")]
    # random placer: the layouts depend on each map's seed, (seed, map index)
    common = [*map(str, maps), "--beams", "21", "--placer", "random", "--count", "3",
              "--seed", "5"]
    runs = {"serial": ["--executor", "serial"],
            "process": ["--executor", "process", "--workers", "2"],
            "dask": ["--executor", "dask", "--address", dask_address]}
    for name, extra in runs.items():
        assert main(["place", *common, "--out", str(tmp_path / name), *extra]) == 0, name
    assert "3 maps; wrote" in capsys.readouterr().out
    for name in runs:
        folders = sorted(p.name for p in (tmp_path / name).iterdir() if p.is_dir())
        assert folders == ["a-floor", "b-floor", "lab"]
        for folder in folders:
            assert (tmp_path / name / folder / "placement.png").stat().st_size > 0
            same_files(tmp_path / "serial" / folder, tmp_path / name / folder)
        with (tmp_path / name / "summary.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        assert [r["folder"] for r in rows] == ["a-floor", "b-floor", "lab"]
        assert all(r["landmarks"] == "3" for r in rows)

    # finished maps are not redone on --resume; a lost one is placed again, identically
    serial = tmp_path / "serial"
    stamp = (serial / "a-floor" / "landmarks.yaml").stat().st_mtime_ns
    kept = {name: (serial / "lab" / name).read_text() for name in FILES}
    for name in FILES:
        (serial / "lab" / name).unlink()
    assert main(["place", *common, "--out", str(serial), "--executor", "serial",
                 "--resume"]) == 0
    assert "2 finished earlier, not redone" in capsys.readouterr().out
    assert (serial / "a-floor" / "landmarks.yaml").stat().st_mtime_ns == stamp
    assert {name: (serial / "lab" / name).read_text() for name in FILES} == kept


def test_several_maps_bad_input_is_one_line(tmp_path, capsys):
    good = write_ascii_map(TWIN, tmp_path / "twin.yaml")
    # -q: on a busy machine the first map's placement may outlast the progress interval, and
    # its plain progress line is not the error line this test is about
    assert main(["place", str(good), str(tmp_path / "missing.yaml"), "--beams", "21",
                 "--count", "1", "-q", "--out", str(tmp_path / "o")]) == 2
    assert "missing.yaml" in _one_error_line(capsys)
    assert main(["place", str(good), "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert "executor" in _one_error_line(capsys)
