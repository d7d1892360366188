"""Help text: on/off flags show no value type (``--resume``, not ``--resume <bool>``)."""

from __future__ import annotations

import pytest

from lmplace.cli import main


@pytest.mark.parametrize("command", [["place"], ["uniqueness"], []])
def test_flags_show_no_bool_type(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "140")
    assert main([*command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "--help" in text and "<bool>" not in text
    if command == ["place"]:
        line = next(x for x in text.splitlines() if "--allow-clutter" in x)
        assert "<" not in line.split("--allow-clutter")[1].split("Keep")[0]
        assert "<float>" in next(x for x in text.splitlines() if "--occupied-thresh" in x)


def test_a_cold_kernel_cache_is_announced(tmp_path, capsys, monkeypatch):
    """Without the compiled kernels on disk the first pick says it compiles them, once."""
    import numba

    from lmplace.cli import place as place_cli
    from lmplace.maps.ros import write_ros_map
    from lmplace.maps.synthetic import make_environment

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "empty"))
    (tmp_path / "empty").mkdir()
    assert not place_cli.kernels_cached()
    (tmp_path / "empty" / "x").mkdir()
    (tmp_path / "empty" / "x" / "_kernels.screen-12.py311.nbi").write_bytes(b"")
    assert place_cli.kernels_cached()
    monkeypatch.undo()
    monkeypatch.setattr(place_cli, "kernels_cached", lambda: False)
    map_yaml = write_ros_map(make_environment("symmetric"), tmp_path / "m" / "map.yaml")
    assert main(["place", str(map_yaml), "--count", "1", "--beams", "21",
                 "-o", str(tmp_path / "o")]) == 0
    assert "compiling kernels, once" in capsys.readouterr().err


def test_place_help_groups_its_options_in_panels(capsys, monkeypatch):
    """`lmplace place -h` shows its options in panels, in the order map, sensor, placement,
    installer, execution; each shared flag sits in its group's panel."""
    monkeypatch.setenv("COLUMNS", "140")
    assert main(["place", "-h"]) == 0
    text = capsys.readouterr().out
    titles = [line.split("─ ")[1].split(" ─")[0] for line in text.splitlines()
              if line.startswith("╭─ ")]
    assert titles == ["Arguments", "Options", "Map", "Sensor", "Placement", "Installer",
                      "Execution"]
    panels, current = {}, None
    for line in text.splitlines():
        if line.startswith("╭─ "):
            current = line.split("─ ")[1].split(" ─")[0]
        elif "--" in line:
            panels.setdefault(current, []).append(line)
    where = {flag: title for title, lines in panels.items() for line in lines
             for flag in line.replace("│", " ").split() if flag.startswith("--")}
    for flag, title in {"--resolution": "Map", "--occupied-thresh": "Map", "--fov-deg": "Sensor",
                        "--max-range": "Sensor", "--amcl-params": "Sensor",
                        "--count": "Placement", "--objective": "Placement",
                        "--mount-height": "Installer", "--stripe-hits": "Installer",
                        "--executor": "Execution", "--resume": "Execution"}.items():
        assert where.get(flag) == title, (flag, where.get(flag))
    assert len(panels["Options"]) <= 4  # --out, --help (and their wrapped lines)


@pytest.mark.parametrize("command", ["uniqueness", "localize"])
def test_the_map_and_sensor_flags_share_their_panels(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "140")
    assert main([command, "-h"]) == 0
    text = capsys.readouterr().out
    for title in ("Map", "Sensor", "Execution"):
        assert f"╭─ {title} " in text
