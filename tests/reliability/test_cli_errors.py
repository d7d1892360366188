"""Usage errors, output paths, absurd numbers, wrong values, misleading messages: one line each.

Kinds 1, 3, 4, 10 and 11 of docs/reliability.md ("Inputs").
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from reliability_helpers import one_error_line, run_cli

BIG = "1" + "0" * 400


@pytest.mark.parametrize("argv", [
    ["place"], ["place", "m.yaml", "--bogus", "x"], ["nosuchcmd"],
    ["place", "m.yaml", "--out", "o", "--count", "abc"], ["--install-completion"],
])
def test_usage_errors_print_clicks_message_and_exit_2(capsys, argv):
    status, _, err = run_cli(capsys, *argv)
    assert status == 2
    assert "Traceback" not in err
    assert "Error:" in err and "Usage:" in err


def test_usage_error_from_the_console_script():
    proc = subprocess.run([sys.executable, "-m", "lmplace", "place", "--bogus"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "No such option" in proc.stderr


def test_out_that_is_an_existing_file_is_refused_by_every_command(capsys, tmp_path, box_map):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    spec = tmp_path / "s.toml"
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n')
    for argv in (["maps", "make", "office", "--out", afile],
                 ["maps", "show", box_map, "--out", afile / "x.png"],
                 ["uniqueness", box_map, "--out", afile],
                 ["place", box_map, "--out", afile],
                 ["localize", box_map, "--out", afile],
                 ["study", "run", spec, "--out", afile]):
        status, _, err = run_cli(capsys, *argv)
        assert status == 2, argv
        line = one_error_line(err)
        assert str(afile) in line, line
    assert afile.read_text() == "keep me"


@pytest.mark.parametrize("argv, field", [
    (["place", "{map}", "--out", "o", "--seed", "-1"], "--seed"),
    (["localize", "{map}", "--out", "o", "--seed", "-1"], "--seed"),
    (["place", "{map}", "--out", "o", "--seed", BIG], "--seed"),
    (["place", "{map}", "--out", "o", "--count", BIG], "--count"),
    (["uniqueness", "{map}", "--out", "o", "--headings", BIG], "--headings"),
    (["localize", "{map}", "--out", "o", "--particles", BIG], "--particles"),
    (["localize", "{map}", "--out", "o", "--radius", "-1"], "--radius"),
    (["localize", "{map}", "--out", "o", "--converged", "-1"], "--converged"),
    (["localize", "{map}", "--out", "o", "--mode", "global"], "--mode"),
    (["localize", "{map}", "--out", "o", "--map-transform", "1,2,3"], "--map-transform"),
    (["place", "{map}", "--out", "o", "--count", "5", "--max-count", "2"], "--count"),
    (["uniqueness", "{map}", "--out", "o", "--resolution", "-0.5"], "working_resolution_m"),
    (["uniqueness", "{map}", "--out", "o", "--beams", BIG], "--beams"),
    (["place", "{map}", "--out", "o", "--radius", "-2"], "--radius"),
])
def test_absurd_and_wrong_values_are_refused_in_one_line(capsys, tmp_path, box_map, argv,
                                                         field, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, _, err = run_cli(capsys, *[a.replace("{map}", str(box_map)) for a in argv])
    assert status == 2
    line = one_error_line(err)
    assert field in line
    assert len(line) < 300  # a 400-digit number is quoted as an excerpt


def test_study_run_refuses_workers_0_and_address_without_dask(capsys, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n[executor]\nplugin = "serial"\n')
    status, _, err = run_cli(capsys, "study", "run", spec, "--out", tmp_path / "o",
                             "--executor", "process", "--workers", "0")
    assert status == 2 and "--workers" in one_error_line(err)
    status, _, err = run_cli(capsys, "study", "run", spec, "--out", tmp_path / "o",
                             "--address", "tcp://127.0.0.1:1")
    assert status == 2 and "--address" in one_error_line(err)


def test_folder_and_device_are_not_reported_as_not_found(capsys, tmp_path, box_map):
    for bad in (tmp_path, "/dev/zero"):
        status, _, err = run_cli(capsys, "maps", "show", bad, "--out", tmp_path / "x.png",
                                 "--map-kind", "occupancy-grid")
        line = one_error_line(err)
        assert status == 2 and "not found" not in line
        assert "folder" in line or "regular file" in line
        status, _, err = run_cli(capsys, "uniqueness", box_map, "--out", tmp_path / "u",
                                 "--landmarks", bad)
        line = one_error_line(err)
        assert status == 2 and "not found" not in line and str(bad) in line


def test_maps_show_names_the_file_it_wrote(capsys, tmp_path, box_map):
    status, out, _ = run_cli(capsys, "maps", "show", box_map, "--out", tmp_path / "base")
    assert status == 0
    assert (tmp_path / "base.png").is_file()
    assert out.strip().splitlines()[-1] == f"wrote {tmp_path / 'base.png'}"


def test_messages_quote_only_a_short_excerpt(capsys, tmp_path):
    doc = tmp_path / "m.yaml"
    doc.write_text("image: x.pgm\nresolution: 0.1\norigin: [" + "7" * 100_000 + ", 0, 0]\n")
    status, _, err = run_cli(capsys, "maps", "show", doc, "--out", tmp_path / "x.png")
    assert status == 2
    assert len(one_error_line(err)) < 500
