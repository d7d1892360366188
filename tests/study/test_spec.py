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


# -- plugin tables: every key and type against the chosen plugin's declared options ----------
@pytest.mark.parametrize("old, new, key, words", [
    ("n_beams = 21", "fov_degg = 90.0\nn_beams = 21", "sensor.fov_degg",
     ["sensor 'likelihood-field' takes no option 'fov_degg'", "did you mean 'fov_deg'?"]),
    ("n_beams = 21", 'n_beams = "21"', "sensor.n_beams",
     ["expected a whole number", "option 'n_beams' of sensor 'likelihood-field'"]),
    ("report_steps = [2, 3]", "report_steps = [2, 3]\n[localization.options]\ntemperatur = 2.0",
     "localization.options.temperatur", ["localizer 'mcl' takes no option", "temperature"]),
    ("report_steps = [2, 3]", 'report_steps = [2, 3]\n[localization.options]\nz_rand = "x"',
     "localization.options.z_rand", ["expected a number"]),
    ("report_steps = [2, 3]",
     "report_steps = [2, 3]\n[localization.trajectory]\nmax_turn_degs = 30.0",
     "localization.trajectory.max_turn_degs", ["did you mean 'max_turn_deg'?"]),
    ("report_steps = [2, 3]",
     "report_steps = [2, 3]\n[localization.trajectory]\nclearance_m = \"wide\"",
     "localization.trajectory.clearance_m", ["expected a number"]),
    ('name = "rooms"', 'name = "rooms"\noptions = { working_resolutoin_m = 0.5 }',
     "environments[0].options.working_resolutoin_m", ["map 'occupancy-grid' takes no option"]),
    ("counts = [2]", "counts = [2]\n[placement.options.greedy]\nepsilom = 2.0",
     "placement.options.greedy.epsilom", ["placer 'greedy' takes no option",
                                          "did you mean 'epsilon'?"]),
    ("counts = [2]", "counts = [2]\n[placement.options.random]\nregion_m = 2.0",
     "placement.options.random.region_m", ["placer 'random' takes no option",
                                           "known: count, radius_m"]),
    ("counts = [2]", "counts = [2]\n[placement.options.random]\nradius_m = \"far\"",
     "placement.options.random.radius_m", ["expected a number or none"]),
    ('plugin = "serial"', 'plugin = "serial"\nworkers = 2', "executor.workers",
     ["executor 'serial' takes no option 'workers'"]),
    ('plugin = "serial"', 'plugin = "process"\nworker = 2', "executor.worker",
     ["did you mean 'workers'?"]),
    ("max_range_m = 6.0", "max_range_m = 6.0\n[uniqueness]\nengine = \"quick\"",
     "uniqueness.engine", ["unknown engine 'quick'", "known: fast", "reference"]),
])
def test_plugin_tables_are_checked_against_declared_options(tiny_spec, old, new, key, words):
    text = tiny_spec.read_text()
    assert old in text
    tiny_spec.write_text(text.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_spec(tiny_spec)
    message = str(info.value)
    assert f"{tiny_spec}: {key}: " in message, message
    assert all(w in message for w in words), message
    assert "\n" not in message


def test_log_environment_filter_options_are_checked(tmp_path):
    from lmplace.study.spec import parse_spec

    log = tmp_path / "run.log"
    log.write_text("")
    doc = {"environments": [{"log": "run.log", "tracking_options": {"z_randd": 0.1}}]}
    with pytest.raises(InputError, match=r"environments\[0\]\.tracking_options\.z_randd: "
                                         r"localizer 'mcl' takes no option 'z_randd'"):
        parse_spec(doc, source="s.toml", base=tmp_path)


def test_valid_plugin_tables_pass(tiny_spec):
    text = tiny_spec.read_text().replace("report_steps = [2, 3]", (
        "report_steps = [2, 3]\n[localization.options]\ntemperature = 2\nz_hit = 0.9\n"
        "z_rand = 0.1\n[localization.trajectory]\nstep_range_m = [0.4, 0.8]\n"
        "clearance_m = 0.2"))
    tiny_spec.write_text(text.replace("counts = [2]", "counts = [2]\n[placement.options.random]"
                                      "\nradius_m = 1.0"))
    spec = load_spec(tiny_spec)
    assert spec.localizer_options == {"temperature": 2, "z_hit": 0.9, "z_rand": 0.1}
    assert spec.trajectory_options == {"step_range_m": [0.4, 0.8], "clearance_m": 0.2}
    assert spec.placer_options == {"random": {"radius_m": 1.0}}


def test_amcl_params_set_the_filter_under_the_specs_own_keys(tiny_spec):
    import shutil
    from pathlib import Path

    nav2 = Path(__file__).resolve().parents[2] / "examples" / "nav2_params.yaml"
    shutil.copy(nav2, tiny_spec.parent / "nav2_params.yaml")
    text = tiny_spec.read_text().replace(
        "particles = 300\n", 'amcl_params = "nav2_params.yaml"\n'
        "[localization.options]\nz_rand = 0.2\n")
    text = text.replace("[localization]\n", "[localization]\n", 1)
    # the options table must come after the scalar keys of [localization]
    head, rest = text.split('amcl_params = "nav2_params.yaml"\n')
    opts, tail = rest.split("z_rand = 0.2\n")
    tiny_spec.write_text(head + 'amcl_params = "nav2_params.yaml"\n' + tail.lstrip("\n")
                         + "\n" + opts + "z_rand = 0.2\n")
    spec = load_spec(tiny_spec)
    assert spec.particles == 2000  # AMCL starts at max_particles
    opts = spec.localizer_options
    assert opts["combination"] == "amcl" and opts["z_hit"] == 0.5 and opts["max_beams"] == 60
    assert opts["z_rand"] == 0.2  # the spec's own key wins
    assert opts["kld"]["min_particles"] == 500
    assert spec.sensor_options["sigma_range_m"] == 0.2
    assert spec.sensor_options["max_range_m"] == 6.0  # the spec's [sensor] wins
