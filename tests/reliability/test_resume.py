"""``place --resume`` trusts nothing it has not checked (docs/reliability.md, "Resume of a
place folder"): inputs go through their readers' checks before hashing (no hang on a device
or pipe), the folder is locked, every input file's content (mask images included) and every
option is fingerprinted, and checkpointed picks must be candidates."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from reliability_helpers import one_error_line, run_cli

from lmplace._io import FolderLock
from lmplace.maps.ros import read_ros_map, write_ros_map

ROOT = Path(__file__).resolve().parents[2]
FAST = ("--count", "2", "--resolution", "0.5", "--headings", "2", "--beams", "8")


@pytest.fixture
def placed(capsys, tmp_path, box_map):
    out = tmp_path / "out"
    status, _, err = run_cli(capsys, "place", box_map, "--out", out, *FAST)
    assert status == 0, err
    return box_map, out


def test_a_fifo_or_device_input_with_a_checkpoint_is_refused_not_hashed(tmp_path, placed):
    box_map, out = placed
    fifo = tmp_path / "existing.csv"
    os.mkfifo(fifo)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    # one child process runs the three refused commands in turn (``lmplace.cli.main``, what
    # ``python -m lmplace`` exits with), each followed by a marker line with its exit status:
    # a child, so that reading a pipe or device by mistake is a timeout here, not a hang
    argvs = [["place", str(box_map), "--out", str(out), "--resume", flag, str(value), *FAST]
             for flag, value in (("--existing", fifo), ("--mask-forbidden", "/dev/zero"),
                                 ("--traffic", fifo))]
    script = ("import sys\nfrom lmplace.cli import main\n"
              f"for argv in {argvs!r}:\n"
              "    status = main(argv)\n"
              "    print(f'@@ exit {status}', file=sys.stderr, flush=True)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    parts = re.split(r"^@@ exit (\S+)\n", proc.stderr, flags=re.M)
    assert len(parts) == 2 * len(argvs) + 1 and not parts[-1].strip(), proc.stderr
    for err, status in zip(parts[0:-1:2], parts[1::2], strict=True):
        assert status == "2", proc.stderr
        assert "regular file" in one_error_line(err)


def test_a_place_folder_in_use_is_refused(capsys, tmp_path, box_map):
    out = tmp_path / "busy"
    with FolderLock(out, kind="placement", command="lmplace place"):
        status, _, err = run_cli(capsys, "place", box_map, "--out", out, *FAST)
    assert status == 2
    assert f"in use by pid {os.getpid()}" in one_error_line(err)
    assert not (out / "checkpoint.json").exists()


def test_a_changed_mask_image_is_refused_on_resume(capsys, tmp_path, placed):
    box_map, out = placed
    mask = tmp_path / "mask" / "mask.yaml"
    grid = read_ros_map(box_map)
    cells = np.zeros_like(grid.cells)
    cells[1, 1] = 1
    write_ros_map(grid.__class__(cells, grid.raster), mask)
    status, _, err = run_cli(capsys, "place", box_map, "--out", out, "--mask-forbidden", mask,
                             *FAST)
    assert status == 0, err
    grid = read_ros_map(mask)
    cells = grid.cells.copy()
    cells[1, 2] = 1
    yaml_before = mask.read_bytes()
    write_ros_map(grid.__class__(cells, grid.raster), mask)
    assert mask.read_bytes() == yaml_before  # only the image changed
    status, _, err = run_cli(capsys, "place", box_map, "--out", out, "--mask-forbidden", mask,
                             "--resume", *FAST)
    assert status == 2 and "mask forbidden file content changed" in one_error_line(err)


def test_a_finished_folder_with_other_mount_options_is_redone_and_says_so(capsys, placed):
    box_map, out = placed
    before = (out / "landmarks.yaml").read_text()
    status, stdout, err = run_cli(capsys, "place", box_map, "--out", out, "--resume",
                                  "--mount-height", "1.2", *FAST)
    assert status == 0, err
    assert "other output options" in err and "mounting.height_m 0.3 -> 1.2" in err
    assert "finished earlier" not in stdout
    assert (out / "landmarks.yaml").read_text() != before
    status, stdout, err = run_cli(capsys, "place", box_map, "--out", out, "--resume",
                                  "--mount-height", "1.2", *FAST)
    assert status == 0 and "finished earlier" in stdout


def test_a_finished_folder_with_other_placement_options_is_refused(capsys, placed):
    box_map, out = placed
    status, _, err = run_cli(capsys, "place", box_map, "--out", out, "--resume",
                             "--count", "3", "--resolution", "0.5", "--headings", "2",
                             "--beams", "8")
    assert status == 2 and "cannot resume" in one_error_line(err)


@pytest.mark.parametrize("picks, match", [
    ([[1e30, 0.5]], "whole site ids"), ([[-1, 0.5]], "whole site ids"),
    ([[1.5, 0.5]], "whole site ids"), ([[7, float("nan")]], "not NaN"),
    ([[999_999, 0.5]], "not a candidate"), ("many", "pairs"),
])
def test_checkpoint_picks_are_validated(capsys, placed, picks, match):
    box_map, out = placed
    path = out / "checkpoint.json"
    doc = json.loads(path.read_text())
    doc.update(picks=picks, done=False, summary=None)
    path.write_text(json.dumps(doc))
    status, _, err = run_cli(capsys, "place", box_map, "--out", out, "--resume", *FAST)
    assert status == 2
    line = one_error_line(err)
    assert "checkpoint.json" in line
    assert re.search(match, line), line


def test_repeated_candidate_picks_are_refused(capsys, placed):
    box_map, out = placed
    path = out / "checkpoint.json"
    doc = json.loads(path.read_text())
    first = doc["picks"][0][0]
    doc.update(picks=[[first, 0.1], [first, 0.2]], done=False, summary=None)
    path.write_text(json.dumps(doc))
    status, _, err = run_cli(capsys, "place", box_map, "--out", out, "--resume", *FAST)
    assert status == 2 and "repeats site" in one_error_line(err)


def test_study_traffic_files_are_fingerprinted(tmp_path, box_map):
    from lmplace.study.runner import input_files
    from lmplace.study.spec import load_spec

    traffic = tmp_path / "traffic" / "busy.yaml"
    write_ros_map(read_ros_map(box_map), traffic)
    spec = tmp_path / "s.toml"
    spec.write_text(f'[[environments]]\nmap = "{box_map}"\ntraffic = "{traffic}"\n')
    files = {p.name for p in input_files(load_spec(spec))}
    assert {"busy.yaml", "busy.pgm", "map.yaml", "map.pgm"} <= files
