"""Option groups declared once (lmplace/cli/_groups.py): a command names a group by one
parameter and typer still sees, parses and panels every flag of it."""

from __future__ import annotations

import dataclasses

import typer
from typer.testing import CliRunner

from lmplace.cli._groups import MapFlags, MountFlags, SensorFlags, with_groups


def test_a_group_parameter_becomes_its_flags_and_comes_back_as_one_value():
    app = typer.Typer()
    seen = {}

    @app.command()
    @with_groups
    def show(name: str = typer.Argument(...), *, grid: MapFlags, sensing: SensorFlags,
             last: int = typer.Option(1, "--last")) -> None:
        seen.update(name=name, grid=grid, sensing=sensing, last=last)

    result = CliRunner().invoke(app, ["m.yaml", "--resolution", "0.25", "--free-thresh", "0.2",
                                      "--beams", "31", "--last", "3"])
    assert result.exit_code == 0, result.output
    assert seen["name"] == "m.yaml" and seen["last"] == 3
    assert seen["grid"] == MapFlags(map_kind=None, resolution=0.25, headings=4,
                                    occupied_thresh=None, free_thresh=0.2)
    assert seen["sensing"].beams == 31 and seen["sensing"].sensor == "likelihood-field"
    assert seen["grid"].thresholds() == {"free_thresh": 0.2}


def test_the_commands_list_each_group_flag_once_in_its_panel():
    from lmplace.cli import get_app

    flags = {g: [f.metadata["option"].param_decls[0] for f in dataclasses.fields(g)]
             for g in (MapFlags, SensorFlags, MountFlags)}
    panels = {MapFlags: "Map", SensorFlags: "Sensor", MountFlags: "Installer"}
    takes = {"place": (MapFlags, SensorFlags, MountFlags), "uniqueness": (MapFlags, SensorFlags),
             "explore": (MapFlags, MountFlags), "sheet": (MountFlags,)}
    root = typer.main.get_command(get_app())
    for name, groups in takes.items():
        command = root.commands[name]
        opts = [o for p in command.params for o in p.opts]
        for group in groups:
            for flag in flags[group]:
                assert opts.count(flag) == 1, (name, flag)
                param = next(p for p in command.params if flag in getattr(p, "opts", ()))
                assert param.rich_help_panel == panels[group], (name, flag)


def test_mount_flags_make_the_mount_options_with_a_laser_from_elsewhere():
    flags = MountFlags(mount_height=0.4, stripe_hits=2, detection_range=None,
                       laser_resolution_deg=None, stripe_height=0.1)
    assert flags.options().height_m == 0.4
    assert flags.options(0.25).angular_resolution_deg == 0.25


def test_explore_takes_the_map_thresholds(tmp_path, capsys):
    from lmplace.cli import main
    from lmplace.maps.ros import write_ros_map
    from lmplace.maps.synthetic import make_environment

    map_yaml = write_ros_map(make_environment("office"), tmp_path / "office" / "map.yaml")
    status = main(["explore", str(map_yaml), "--port", "0", "--occupied-thresh", "0.1",
                   "--free-thresh", "0.3", "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "--free-thresh" in err
