"""The root command: --version, plugins listing, error handling."""

from __future__ import annotations

import subprocess
import sys

import lmplace
from lmplace.cli import main


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"lmplace {lmplace.__version__}"


def test_plugins_lists_kind_name_summary_distribution_version(capsys):
    assert main(["plugins", "--kind", "objective"]) == 0
    out = capsys.readouterr().out
    for word in ("kind", "name", "summary", "distribution", "version", "avg", "min",
                 "lmplace", lmplace.__version__):
        assert word in out


def test_plugins_unknown_kind_is_one_line_exit_2(capsys):
    assert main(["plugins", "--kind", "gadget"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown plugin kind 'gadget'" in err[0]


def test_console_script_exit_status_and_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "lmplace", "plugins", "--kind", "nope"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0


def test_plugins_lists_the_options_of_one_plugin(capsys):
    assert main(["plugins", "--kind", "sensor", "--name", "likelihood-field"]) == 0
    out = capsys.readouterr().out
    for word in ("fov_deg", "a number", "180.0", "Field of view", "n_beams", "a whole number"):
        assert word in out
    assert main(["plugins", "--kind", "engine"]) == 0
    out = capsys.readouterr().out
    assert "fast" in out and "reference" in out
    assert main(["plugins", "--name", "fast"]) == 2
    assert "--name needs --kind" in capsys.readouterr().err
