"""Study specs: defaults, and one clear line naming the key for each kind of mistake."""

from __future__ import annotations

import pytest

from lmplace.cli import main
from lmplace.errors import InputError
from lmplace.study.spec import load_spec


def test_tiny_spec_loads(tiny_spec, tiny_map):
    spec = load_spec(tiny_spec)
    assert spec.name == "tiny" and spec.seed == 3
    assert spec.environments[0].map == str(tiny_map.resolve())
    assert spec.placers == ("none", "greedy", "random")
    assert spec.counts == (2,)
    assert spec.sensor_options == {"n_beams": 21, "max_range_m": 6.0}
    assert spec.report_steps == (2, 3)


@pytest.mark.parametrize("old, new, key", [
    ('placers = ["none", "greedy", "random"]', 'placers = ["greedy", "nope"]',
     "placement.placers: unknown placer 'nope'"),
    ('plugin = "serial"', 'plugin = "cluster9"', "executor.plugin: unknown executor"),
    ("particles = 300", 'particles = "many"', "localization.particles: expected a whole"),
    ("trajectories = 3", "trajectories = 0", "localization.trajectories: expected a whole"),
    ('name = "rooms"', 'name = "rooms"\nkind = "voxels"',
     "environments[0].kind: unknown map 'voxels'"),
    ("counts = [2]", 'counts = "some"', "placement.counts: expected a non-empty list"),
    ("steps = 3", "steps = 3\nstepz = 4", "localization.stepz: unknown key"),
    ("report_steps = [2, 3]", "report_steps = [2, 30]", "localization.report_steps"),
])
def test_bad_spec_names_the_key(tiny_spec, old, new, key):
    text = tiny_spec.read_text()
    assert old in text
    tiny_spec.write_text(text.replace(old, new))
    with pytest.raises(InputError) as info:
        load_spec(tiny_spec)
    message = str(info.value)
    assert str(tiny_spec) in message and key in message
    assert "\n" not in message


def test_missing_map(tiny_spec, capsys):
    tiny_spec.write_text(tiny_spec.read_text().replace("rooms.yaml", "gone.yaml"))
    assert main(["study", "run", str(tiny_spec), "--out", str(tiny_spec.parent / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "environments[0].map: expected an existing map file" in err[0]


def test_not_toml(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("name = [unclosed\n")
    assert main(["study", "run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "bad.toml: not valid TOML" in capsys.readouterr().err
