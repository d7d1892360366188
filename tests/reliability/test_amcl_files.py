"""AMCL parameter files through the bounded reader (docs/reliability.md, "Inputs").

Devices and FIFOs are refused before reading (a FIFO would block forever), large files by
size, alias bombs and duplicate keys by the loader; non-finite and wrong-typed values name the
key; a message never quotes an expanded value. The same holds through a study's
``amcl_params``.
"""

from __future__ import annotations

import os
import threading

import pytest
from reliability_helpers import one_error_line, run_cli

from lmplace.errors import InputError
from lmplace.localization.amcl import MAX_AMCL_BYTES, read_amcl_params

NESTED_BOMB = "\n".join([
    'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
    *(f"{c}: &{c} [{','.join(['*' + p] * 9)}]" for p, c in zip("abcd", "bcde", strict=True)),
    "amcl:", "  ros__parameters:", "    laser_model_type: *e", ""])


def _write(tmp_path, text, name="amcl.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_devices_and_fifos_are_refused_without_reading(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    result = {}

    def read():
        try:
            read_amcl_params(fifo)
        except InputError as exc:
            result["error"] = str(exc)

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    thread.join(30)  # a reader that opens the FIFO blocks for ever
    assert "regular file" in result["error"]
    with pytest.raises(InputError, match="regular file"):
        read_amcl_params("/dev/zero")
    with pytest.raises(InputError, match="folder"):
        read_amcl_params(tmp_path)


def test_large_files_alias_bombs_and_duplicate_keys_are_refused(tmp_path):
    big = tmp_path / "big.yaml"
    with big.open("w") as fh:
        fh.write("# " + "x" * (MAX_AMCL_BYTES + 10) + "\n")
    with pytest.raises(InputError, match="more than"):
        read_amcl_params(big)
    with pytest.raises(InputError, match="aliases") as info:
        read_amcl_params(_write(tmp_path, NESTED_BOMB))
    assert "lol" not in str(info.value)
    forty = "x: &x 1\n" + "".join(f"k{i}: *x\n" for i in range(40)) + "sigma_hit: 0.2\n"
    with pytest.raises(InputError, match="more than 32 YAML aliases"):
        read_amcl_params(_write(tmp_path, forty))
    with pytest.raises(InputError, match=r"sigma_hit: duplicate key"):
        read_amcl_params(_write(tmp_path, "sigma_hit: 0.2\nsigma_hit: 0.3\n"))


@pytest.mark.parametrize("text, match", [
    ("max_beams: .nan\n", r"amcl\.max_beams: expected a finite number"),
    ("max_particles: .inf\n", r"amcl\.max_particles: expected a finite number"),
    ("sigma_hit: -.inf\n", r"amcl\.sigma_hit: expected a finite number"),
    ("max_particles: " + "9" * 400 + "\n", r"amcl\.max_particles"),
    ("max_beams: 1.0e+300\n", r"amcl\.max_beams: expected a whole number up to"),
    ("laser_model_type: [likelihood_field]\n", r"amcl\.laser_model_type: expected a string"),
    ("laser_model_type: {a: 1}\n", r"amcl\.laser_model_type: expected a string"),
    ("robot_model_type: [1]\n", r"amcl\.robot_model_type: expected a string"),
    ("z_hit: [1, 2]\n", r"amcl\.z_hit: expected a number"),
    ("\x00\x01", "not valid YAML|not a UTF-8"),
])
def test_bad_values_are_one_line_naming_the_key(tmp_path, text, match):
    with pytest.raises(InputError, match=match) as info:
        read_amcl_params(_write(tmp_path, text))
    assert "\n" not in str(info.value) and len(str(info.value)) <= 400


def test_an_expanded_value_is_never_quoted(tmp_path):
    # 30 aliases (within the limit) that expand to 3**10 strings: the message keeps a few
    shallow = "\n".join([
        'a: &a ["lol","lol","lol"]',
        *(f"{c}: &{c} [{','.join(['*' + p] * 3)}]" for p, c in zip("abcdefghi", "bcdefghij",
                                                                      strict=True)),
        "z_hit: *j", ""])
    with pytest.raises(InputError, match=r"amcl\.z_hit") as info:
        read_amcl_params(_write(tmp_path, shallow))
    assert str(info.value).count("lol") < 10 and len(str(info.value)) < 200


def test_the_cli_and_a_study_refuse_dev_zero_in_one_line(capsys, tmp_path, box_map):
    status, _, err = run_cli(capsys, "place", box_map, "--out", tmp_path / "p",
                             "--amcl-params", "/dev/zero")
    assert status == 2 and "regular file" in one_error_line(err)
    spec = tmp_path / "s.toml"
    spec.write_text(f'[[environments]]\nmap = "{box_map}"\n[localization]\n'
                    'amcl_params = "/dev/zero"\n')
    status, _, err = run_cli(capsys, "study", "run", spec, "--out", tmp_path / "st")
    assert status == 2 and "/dev/zero" in one_error_line(err)
