"""``lmplace localize`` and ``lmplace maps from-log``."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np

from lmplace.cli import main
from lmplace.maps.ros import write_ros_map

_spec = importlib.util.spec_from_file_location(
    "localization_rooms", Path(__file__).resolve().parents[1] / "localization" / "rooms.py")
_rooms = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_rooms)
LEFT_WALL_SITE, make_room = _rooms.LEFT_WALL_SITE, _rooms.make_room


def _room_yaml(tmp_path) -> Path:
    return write_ros_map(make_room(True).grid, tmp_path / "room" / "map.yaml")


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_simulated_global_localization(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["localize", str(_room_yaml(tmp_path)), "--trajectories", "2", "--steps", "4",
            "--particles", "500", "--runs", "2", "--seed", "3", "--out", str(out)]
    assert main(args) == 0
    rows = _rows(out / "localization.csv")
    assert len(rows) == 2 * 2 * 4
    assert {"trajectory", "run", "step", "fraction_within", "error_m",
            "heading_error_deg", "n_eff", "landmark_beams"} <= set(rows[0])
    assert (out / "fraction.png").stat().st_size > 1000
    assert "fraction within 1.5 m" in capsys.readouterr().out
    # reproducible by seed
    assert main([*args[:-1], str(tmp_path / "again")]) == 0
    assert _rows(tmp_path / "again" / "localization.csv") == rows


def test_landmark_file(tmp_path):
    m = make_room(True)
    xy = m.working.raster.centres([LEFT_WALL_SITE])[0]
    lm = tmp_path / "landmarks.csv"
    lm.write_text(f"id,x,y\n{LEFT_WALL_SITE},{xy[0]},{xy[1]}\n")
    out = tmp_path / "out"
    assert main(["localize", str(_room_yaml(tmp_path)), "--landmarks", str(lm),
                 "--trajectories", "1", "--steps", "2", "--particles", "200",
                 "--out", str(out)]) == 0
    assert len(_rows(out / "localization.csv")) == 2


def test_landmark_off_the_map(tmp_path, capsys):
    lm = tmp_path / "landmarks.csv"
    lm.write_text("id,x,y\n0,100.0,100.0\n")
    code = main(["localize", str(_room_yaml(tmp_path)), "--landmarks", str(lm),
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "landmarks.csv" in err and "nearest site" in err


def test_particles_below_one(tmp_path, capsys):
    code = main(["localize", str(_room_yaml(tmp_path)), "--particles", "0", "--trajectories",
                 "1", "--steps", "2", "--out", str(tmp_path / "o")])
    assert code == 2 and "particles" in capsys.readouterr().err


def _synthetic_log(tmp_path) -> Path:
    """A log of the robot driving along the room (true poses, exact odometry)."""
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    m = make_room(True)
    sensor = LikelihoodFieldSensor(n_beams=91, max_range_m=30.0, range_noise_m=0.01,
                                   false_positive_rate=0.0, false_negative_rate=0.0)
    rng = np.random.default_rng(0)
    lines = []
    for k in range(15):
        pose = np.array([1.0 + 0.3 * k, 2.2 + 0.2 * np.sin(k / 3), 0.1 * np.cos(k / 2)])
        scan = sensor.simulate(m, np.zeros(0, int), pose, rng)
        r = np.where(np.isfinite(scan.ranges), scan.ranges, 81.83)
        rs = " ".join(f"{v:.3f}" for v in r)
        p = " ".join(f"{v:.5f}" for v in pose)
        lines.append(f"FLASER 91 {rs} {p} {p} {k}.0 h {k}.0")
    path = tmp_path / "room.log"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_tracking_on_a_log(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["localize", str(_room_yaml(tmp_path)), "--log", str(_synthetic_log(tmp_path)),
                 "--mode", "tracking", "--particles", "300", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RMSE" in text and "max error" in text
    assert "converged after" in text or "did not converge" in text
    assert "never updates" not in text
    rows = _rows(out / "localization.csv")
    # the robot drives 0.3 m per scan: the 0.5 m update rule integrates every other scan
    assert len(rows) == 8 and max(float(r["error_m"]) for r in rows) < 0.5
    assert {"time_s", "heading_error_deg", "x", "y", "theta"} <= set(rows[0])
    every = tmp_path / "every"
    assert main(["localize", str(_room_yaml(tmp_path)), "--log", str(_synthetic_log(tmp_path)),
                 "--particles", "300", "--update-min-m", "0", "--out", str(every)]) == 0
    assert len(_rows(every / "localization.csv")) == 15
    assert (out / "error.png").is_file()


def test_bad_mode_and_transform(tmp_path, capsys):
    log = str(_synthetic_log(tmp_path))
    assert main(["localize", str(_room_yaml(tmp_path)), "--log", log, "--mode", "lost",
                 "--out", str(tmp_path / "o")]) == 2
    assert main(["localize", str(_room_yaml(tmp_path)), "--log", log, "--map-transform", "1,2",
                 "--out", str(tmp_path / "o")]) == 2
    assert "map-transform" in capsys.readouterr().err


def test_maps_from_log(tmp_path, capsys):
    out = tmp_path / "built"
    assert main(["maps", "from-log", str(_synthetic_log(tmp_path)), "--resolution", "0.1",
                 "--out", str(out)]) == 0
    from lmplace.maps.ros import read_ros_map

    grid = read_ros_map(out / "map.yaml")
    assert grid.occupied.sum() > 50 and grid.free.sum() > 500
    assert "wrote" in capsys.readouterr().out


def test_tracking_on_the_intel_log_start(shared_data, tmp_path, capsys):
    """The first 60 scans of the Intel log: tracking stays within a few decimetres."""
    from lmplace.localization.runs import log_run
    from lmplace.maps.carmen import MapTransform, read_carmen_log
    from lmplace.maps.grid import OccupancyGridMap
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    m = OccupancyGridMap.from_yaml(shared_data / "maps" / "intel" / "intel_res0.05.yaml")
    log = read_carmen_log(shared_data / "logs" / "intel-corrected.log.gz").transformed(
        MapTransform(10.86, 23.16, -2.9)).slice(0, 60)
    trace = log_run(m, LikelihoodFieldSensor(n_beams=180, max_range_m=30.0), log,
                    n_particles=1000, seed=0, max_beams=60, z_hit=0.9, z_rand=0.1,
                    update_min_m=0.0)
    assert trace.rmse_m < 0.15 and trace.max_error_m < 0.5


def test_presets_change_the_filter(tmp_path):
    base = ["localize", str(_room_yaml(tmp_path)), "--trajectories", "1", "--steps", "3",
            "--particles", "300", "--seed", "1"]
    outs = {}
    for preset in ("paper", "plain", "amcl"):
        outs[preset] = tmp_path / preset
        assert main([*base, "--preset", preset, "--out", str(outs[preset])]) == 0
    fractions = {p: [r["fraction_within"] for r in _rows(o / "localization.csv")]
                 for p, o in outs.items()}
    assert fractions["paper"] != fractions["plain"] != fractions["amcl"]
    # explicit options override the preset: plain + the paper's options = paper
    assert main([*base, "--preset", "plain", "--temperature", "10", "--z-rand", "0.1",
                 "--out", str(tmp_path / "again")]) == 0
    assert [r["fraction_within"] for r in _rows(tmp_path / "again" / "localization.csv")] \
        == fractions["paper"]


def test_unknown_preset_and_sensor(tmp_path, capsys):
    base = ["localize", str(_room_yaml(tmp_path)), "--trajectories", "1", "--steps", "2",
            "--out", str(tmp_path / "o")]
    assert main([*base, "--preset", "fastest"]) == 2
    assert "preset" in capsys.readouterr().err
    assert main([*base, "--sensor", "sonar"]) == 2
    assert "sonar" in capsys.readouterr().err


class _OdometryOnly:
    """A runtime-registered localizer: MCL without the correction (particles follow the
    odometry only), recording what it was built with."""

    made: list = []

    @staticmethod
    def make(map, sensor, landmark_ids=(), *, temperature: float = 1.0):
        """Dead reckoning.

        Parameters
        ----------
        temperature : float
            Recorded (the correction is skipped).
        """
        from lmplace.localization.mcl import MonteCarloLocalizer

        class OdometryOnly(MonteCarloLocalizer):
            def correct(self, scan):
                self.last_n_eff = float("nan")

        _OdometryOnly.made.append({"temperature": temperature, "landmarks": tuple(landmark_ids)})
        return OdometryOnly(map, sensor, landmark_ids)

    @__import__("lmplace").hookimpl
    def lmplace_register_localizers(self, register):
        register("odometry-only", self.make, summary="dead reckoning (a test)")


def _fractions(out):
    return [r["fraction_within"] for r in _rows(out / "localization.csv")]


def test_localizer_plugin_builtin_and_runtime_registered(tmp_path, lmplace_registry):
    from typer.testing import CliRunner

    from lmplace.cli import get_app

    base = ["localize", str(_room_yaml(tmp_path)), "--trajectories", "2", "--steps", "4",
            "--particles", "300", "--seed", "2", "--preset", "plain", "--temperature", "3"]
    runner = CliRunner()
    default = runner.invoke(get_app(), [*base, "--out", str(tmp_path / "default")])
    named = runner.invoke(get_app(), [*base, "--localizer", "mcl", "--out",
                                      str(tmp_path / "mcl")])
    assert default.exit_code == 0 and named.exit_code == 0, (default.output, named.output)
    assert _fractions(tmp_path / "mcl") == _fractions(tmp_path / "default")

    lmplace_registry.add_plugin(_OdometryOnly(), name="odometry-only-plugin")
    _OdometryOnly.made.clear()
    probe = runner.invoke(get_app(), [*base, "--localizer", "odometry-only", "--out",
                                      str(tmp_path / "probe")])
    assert probe.exit_code == 0, probe.output
    # one filter per trajectory, built with the flag's option; its (uncorrected) particles
    # are what the CSV reports
    assert _OdometryOnly.made == [{"temperature": 3.0, "landmarks": ()}] * 2
    fractions = [float(f) for f in _fractions(tmp_path / "probe")]
    assert fractions != [float(f) for f in _fractions(tmp_path / "mcl")]
    assert max(fractions) < 0.5  # no correction: never converges on the room
    assert "nan" in {r["n_eff"] for r in _rows(tmp_path / "probe" / "localization.csv")}
    # and on a log
    _OdometryOnly.made.clear()
    on_log = runner.invoke(get_app(), ["localize", str(_room_yaml(tmp_path)), "--log",
                                       str(_synthetic_log(tmp_path)), "--particles", "100",
                                       "--preset", "plain", "--localizer", "odometry-only",
                                       "--out", str(tmp_path / "log")])
    assert on_log.exit_code == 0, on_log.output
    assert _OdometryOnly.made == [{"temperature": 1.0, "landmarks": ()}]


def test_localizer_options_and_unknown_names_are_one_line(tmp_path, capsys, lmplace_registry):
    lmplace_registry.add_plugin(_OdometryOnly(), name="odometry-only-plugin")
    room = str(_room_yaml(tmp_path))
    base = ["localize", room, "--trajectories", "1", "--steps", "2", "--particles", "100",
            "--out", str(tmp_path / "o")]
    assert main([*base, "--localizer", "mlc"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "unknown localizer 'mlc'; did you mean 'mcl'?" in err and "odometry-only" in err
    # the preset's options go to the plugin too: it does not take them
    assert main([*base, "--localizer", "odometry-only"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "localizer 'odometry-only' takes no option" in err
    assert "--preset paper" in err
    # a flag it does not take is named as typed, before the map is read
    assert main(["localize", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o"),
                 "--localizer", "odometry-only", "--preset", "plain", "--max-beams", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "takes no option '--max-beams'" in err and "missing.yaml" not in err
    assert not (tmp_path / "o" / "localization.csv").exists()
